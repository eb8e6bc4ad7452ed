"""`rigkit fit --bag`: mono images paired by timestamp with a recording's frames.

Split from ``fit.py`` (which keeps the file route) to keep both modules short. Two time windows
govern the pairing, each with its own flag, and a message that names the nearest miss:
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


def run_bag(args, fitter, rig, full_rig) -> int:
    """``rigkit fit --bag``; returns the exit code (0), or raises RigkitError in one sentence."""
    import logging
    from collections import deque
    from concurrent.futures import ThreadPoolExecutor
    from pathlib import Path

    import numpy as np

    from .. import io
    from ..errors import RigkitError
    from ..io.realsense import open_recording
    from ..io.realsense_frames import assign_nearest, read_timestamps
    from ._common import progress
    from .fit import _fit_one, _plain, _rig_source, _write_record, check_frame

    log = logging.getLogger("rigkit.fit")
    monos = io.list_files(args.image, io.images.IMAGE_EXTS)
    times = read_timestamps(monos, args.image)
    if times is None and len(monos) > 1:
        raise RigkitError(
            f"the mono images in {args.image} carry no timestamps: add timestamps.csv "
            "(columns file,timestamp_ms, as 'rigkit capture' writes) or name them by their "
            "time in milliseconds (at least 4 digits, no leading zero)"
        )
    order = sorted(range(len(monos)), key=lambda i: times[i]) if times else [0]
    many = len(monos) > 1
    written, skews = [], []
    nearest: dict = {}  # the mono frame skipped nearest to a recorded frame

    def on_skip(k, fr, skew):
        if not nearest or abs(skew) < abs(nearest["skew"]):
            nearest.update(skew=skew, mono=monos[order[k]].name, frame=fr.frame_number)

    with open_recording(args.bag, topics=parse_topics(getattr(args, "topic", None))) as rec:
        align, fit_rig = bag_route(args, fitter, rig, full_rig, rec)
        direct = fit_rig is not rig  # depth camera straight into the mono camera
        depth_skew = args.depth_skew if args.depth_skew is not None else rec.frame_period_ms()
        mono_skew = args.max_skew + depth_skew if direct else args.max_skew
        # the straight route needs no colour: play the depth stream alone, paired by its time
        frames = rec.frames(
            align=align,
            rig=full_rig,
            color=not direct,
            max_skew_ms=depth_skew,
            max_depth=args.max_depth,
        )
        if times is None:  # one image without a time: it takes the first recorded frame
            first = next(frames, None)
            pairs = [] if first is None else [(0, first, 0.0)]
        else:
            sorted_t = [times[i] + args.time_offset for i in order]
            pairs = assign_nearest(sorted_t, frames, lambda f: f.timestamp, mono_skew, on_skip)
        # Reading mono PNGs and writing outputs (cv2 releases the GIL) overlap with fitting.
        pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="rigkit-fit-io")
        reads: dict = {}
        pending: deque = deque()

        def submit(fn, *a):
            pending.append(pool.submit(fn, *a))
            while len(pending) > 8:  # bound the memory held by queued writes
                pending.popleft().result()

        try:
            for k, fr, skew in progress(pairs, desc=f"fit {args.method} --bag", total=len(monos)):
                for j in range(k, min(k + 3, len(order))):
                    if j not in reads:
                        reads[j] = pool.submit(io.read_image, monos[order[j]])
                path = monos[order[k]]
                mono = reads.pop(k).result()
                for j in [j for j in reads if j < k]:  # mono frames skipped by the pairing
                    reads.pop(j)
                if not fr.aligned and not direct:
                    raise RigkitError(
                        "--bag-align none leaves depth unaligned; fitting needs it aligned"
                    )
                where = Path(f"{rec.path.name} frame {fr.frame_number}")
                color = None if direct else fr.color
                names = {"image": path, "depth": where, "color": where}
                if not np.isfinite(fr.depth).any():  # a RealSense's first frames can be empty
                    log.warning("%s holds no valid depth; skipped", where)
                    continue
                check_frame(mono, color, fr.depth, fit_rig, names)
                written.append(
                    _fit_one(args, fitter, fit_rig, path.stem, many, mono, color, fr.depth, submit)
                )
                skews.append(skew)
            while pending:
                pending.popleft().result()
        finally:
            frames.close()  # stop the playback now if the mono frames ran out first
            pool.shutdown(wait=True, cancel_futures=True)
        stats = dict(rec.stats)
        name = rec.path.name
    unpaired = _unpaired_colour(stats, name, direct)
    unmatched = _unmatched_mono(nearest, len(monos) - len(written), len(monos), mono_skew, direct)
    if not written:
        raise RigkitError(unpaired if stats.get("pairs", 0) == 0 and unpaired else unmatched)
    for msg in (unpaired, unmatched if len(written) < len(monos) else None):
        if msg:
            log.warning("%s", msg)
    abs_skew = np.abs(np.asarray(skews, dtype=np.float64))
    record = {
        "method": args.method,
        "conf": _plain(fitter.conf),
        "rig": args.rig,
        "bag": str(args.bag),
        "bag_align": "direct (depth camera reprojected into mono)"
        if direct
        else stats.get("align"),
        "max_depth_m": args.max_depth,
        "frames": len(written),
        **_rig_source(fitter),
        "pairing_skew_ms": {
            "median": float(np.median(abs_skew)) if abs_skew.size else None,
            "max": float(abs_skew.max()) if abs_skew.size else None,
            "window_mono": float(mono_skew),
            "color_depth_max": None if direct else float(stats.get("max_skew_ms", 0.0)),
            "window_color_depth": None if direct else float(depth_skew),
        },
    }
    conf_path = _write_record(written, many, record)
    print(
        f"wrote {len(written)} depth map(s) ({written[0] if not many else written[0].parent}) "
        f"from {len(written)} of {len(monos)} mono frames paired with {args.bag} "
        f"(|skew| median {record['pairing_skew_ms']['median']:.1f} ms, max "
        f"{record['pairing_skew_ms']['max']:.1f} ms); configuration in {conf_path}"
    )
    return 0


def _unpaired_colour(stats: dict, name: str, direct: bool) -> str | None:
    """The sentence for recorded colour frames that found no depth frame, or None."""
    dropped = stats.get("color", 0) - stats.get("pairs", 0)
    if direct or dropped <= 0:
        return None
    msg = (
        f"{dropped} of {stats['color']} colour frames of {name} had no depth frame within "
        f"{stats.get('window_ms', 0):.1f} ms"
    )
    near = stats.get("nearest_unpaired")
    if near:
        msg += (
            f": the nearest was {abs(near['skew_ms']):.1f} ms, between colour frame "
            f"{near['color_frame']} and depth frame {near['depth_frame']}"
        )
    return msg + "; widen the colour-depth window with --depth-skew MS"


def _unmatched_mono(nearest: dict, skipped: int, total: int, window: float, direct: bool) -> str:
    """The sentence for mono frames that found no recorded frame."""
    what = "depth frame (reproject takes depth straight)" if direct else "colour frame"
    msg = f"{skipped} of {total} mono frames had no recorded {what} within {window:.1f} ms"
    if nearest:
        msg += (
            f": the nearest was {abs(nearest['skew']):.1f} ms, between mono image "
            f"{nearest['mono']} and recorded frame {nearest['frame']}"
        )
    elif skipped == total:
        msg += ": the recording gave no frame to pair with"
    flags = "--max-skew MS or --depth-skew MS" if direct else "--max-skew MS"
    return msg + f"; widen the window with {flags}, or shift the mono clock with --time-offset"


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


def bag_route(args, fitter, rig, full_rig, rec):
    """(align mode for the recording, rig for the fitter) of ``rigkit fit --bag``.

    A calibrated fitter that needs no colour (reproject) takes unregistered depth straight from
    the depth camera into the mono camera: one resampling instead of two, and no rs.align. The
    depth camera's pose comes from the rig when it has a ``realsense_depth`` camera, else from
    the recording's factory extrinsics chained to the rig's mono -> realsense pose.
    """
    from ..errors import RigkitError
    from ..rig import Rig

    mode = args.bag_align
    has_color = "realsense" in rec.streams
    if "realsense_depth" not in rec.streams:
        raise RigkitError(
            f"{rec.path.name} has no depth stream (it has: {', '.join(rec.streams) or 'none'}); "
            "rigkit fit needs depth"
        )
    if not has_color and getattr(fitter, "needs_color", False):
        raise RigkitError(
            f"{rec.path.name} has no colour stream (it has: {', '.join(rec.streams)}), which "
            f"method '{args.method}' needs; method 'reproject' with a rig that has a "
            "'realsense_depth' camera takes depth alone"
        )
    straight = (
        mode in ("auto", "rigkit")
        and rig is not None
        and getattr(fitter, "needs_rig", False)
        and not getattr(fitter, "needs_color", False)
        and (not rec.depth_registered() or not has_color)
    )
    if straight:
        if "realsense_depth" in full_rig.cameras:
            depth_cam = full_rig["realsense_depth"]
            T = full_rig.transform(args.mono, "realsense_depth")
        else:
            factory = rec.rig()
            if not {"realsense", "realsense_depth"} <= set(factory.cameras):
                lacks = "; ".join(rec.lacks) or "it holds no depth-to-colour extrinsics"
                raise RigkitError(
                    f"{rec.path.name} gives no pose of the depth camera ({lacks}); add a "
                    "'realsense_depth' camera to the rig"
                )
            depth_cam = factory["realsense_depth"]
            T = factory.transform("realsense", "realsense_depth") @ full_rig.transform(
                args.mono, args.realsense
            )
        pair = Rig(
            {"mono": full_rig[args.mono], "realsense": depth_cam},
            {"realsense": (T[:3, :3], T[:3, 3])},
            reference="mono",
        )
        return "none", pair
    if not has_color:
        raise RigkitError(
            f"{rec.path.name} has no colour stream, so its depth cannot be aligned to colour; "
            "use method 'reproject' with a rig that has a 'realsense_depth' camera"
        )
    if mode == "auto" and full_rig is not None and "realsense_depth" in full_rig.cameras:
        mode = "rigkit"
    return mode, rig
