"""The arguments of `rigkit fit --bag` (mono images paired by timestamp with a recording's
frames; the stage is ``rigkit.pipeline.fit_recording``).

Two time windows govern the pairing, each with its own flag, and a message that names the
nearest miss:
  --max-skew    mono frame <-> the recorded frame it gets (its colour frame; default 50 ms).
  --depth-skew  recorded colour frame <-> the depth frame paired with it (default: one frame
                period of the recording, so 166.7 ms at 6 fps).
The straight route (reproject from the depth camera, no colour played) pairs a mono frame with
a depth frame directly, within the sum of the two: the same budget as through a colour frame.
"""

from __future__ import annotations

import argparse

from ._common import Registry  # stdlib only: keeps --help fast


def _align_modes():
    from ..io.realsense import ALIGN_MODES

    return ALIGN_MODES


ALIGN_MODES = Registry(_align_modes, "rigkit.io.realsense.ALIGN_MODES")


def add_bag_arguments(p: argparse.ArgumentParser) -> None:
    """The --bag options of ``rigkit fit``."""
    p.add_argument(
        "--bag",
        metavar="REC",
        help="RealSense recording instead of --color/--depth: librealsense .db3/.bag, or a ROS "
        "bag (.bag, .db3, .mcap or a rosbag2 folder) of the realsense2_camera node; mono frames "
        "pair with its frames by timestamp",
    )
    add_topic_argument(p)
    p.add_argument(
        "--bag-align",
        choices=ALIGN_MODES,
        metavar="MODE",
        default="auto",
        help="how --bag depth reaches the mono camera (%(choices)s). auto: reproject takes it "
        "straight from "
        "the depth camera (factory or rig pose); other methods get it aligned to colour by "
        "rigkit when the rig has 'realsense_depth', else by rs.align (none when registered)",
    )
    p.add_argument(
        "--max-skew",
        type=float,
        default=50.0,
        metavar="MS",
        help="with --bag: the largest time between a mono frame and the recorded colour frame "
        "it gets; mono frames farther from every one are skipped (default 50 ms)",
    )
    p.add_argument(
        "--depth-skew",
        type=float,
        default=None,
        metavar="MS",
        help="with --bag: the largest time between a recorded colour frame and the depth frame "
        "paired with it; colour frames farther from every depth frame are skipped (default: "
        "one frame period of the recording, e.g. 33.3 ms at 30 fps, 166.7 ms at 6 fps)",
    )
    p.add_argument(
        "--time-offset",
        type=float,
        default=0.0,
        metavar="MS",
        help="with --bag: added to the mono timestamps to bring them onto the recording's clock",
    )


def add_topic_argument(p: argparse.ArgumentParser) -> None:
    """--topic KIND=TOPIC, shared with ``rigkit realsense-info``."""
    p.add_argument(
        "--topic",
        action="append",
        metavar="KIND=TOPIC",
        help="ROS bags: the topic of a stream, kind one of color, depth, color_info, "
        "depth_info (repeatable; default: found from the topic names and message types)",
    )


def parse_topics(items) -> dict:
    """``--topic KIND=TOPIC`` flags as {kind: topic}."""
    from ..errors import RigkitError

    kinds = ("color", "depth", "color_info", "depth_info")
    out = {}
    for item in items or []:
        kind, sep, topic = item.partition("=")
        if not sep or kind not in kinds or not topic:
            raise RigkitError(
                f"--topic expects KIND=TOPIC with KIND one of {', '.join(kinds)}, got {item!r}"
            )
        out[kind] = topic
    return out
