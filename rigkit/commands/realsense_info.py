"""`rigkit realsense-info`: a RealSense's factory calibration, from a recording or a device."""

from __future__ import annotations

import argparse

from .fit_bag import add_topic_argument

DESCRIPTION = """\
Write the factory intrinsics and extrinsics of a RealSense as a rig file, read from a recording
(--bag: librealsense's .db3/.bag, or a ROS bag of the realsense2_camera node, .bag, .db3, .mcap
or a rosbag2 folder, from its CameraInfo and /tf_static) or from a connected device (--serial,
or the only one connected). The cameras are named for the streams the source has (a stream
without extrinsics to the reference is left out, and a note says so):
  realsense        colour camera (the reference: identity pose)
  realsense_depth  depth camera
  realsense_ir1    left infrared imager
  realsense_ir2    right infrared imager
Poses follow the rig convention X_cam = R @ X_realsense + t (metres). Lens models librealsense
calls inverse_brown_conrady or modified_brown_conrady are fitted with OpenCV's model; the
original model, its coefficients and the fit's largest error in pixels stay beside each camera.
Use the file with 'rigkit calibrate --fix-intrinsics', with 'rigkit stereo' on the IR pair, or
merge its realsense_depth camera into your rig so 'rigkit fit --bag' aligns depth with rigkit's
own reprojection.

examples:
  rigkit realsense-info --bag rec.db3 --out d435.yaml
  rigkit realsense-info --serial 123456789012 --out d435.yaml --size 1280x720
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--bag",
        metavar="REC",
        help="recording: librealsense .db3/.bag, or a ROS bag (.bag, .db3, .mcap, rosbag2 folder)",
    )
    src.add_argument("--serial", metavar="S", help="serial number of a connected device")
    add_topic_argument(p)
    p.add_argument("--out", required=True, metavar="RIG.yaml", help="rig file to write")
    p.add_argument(
        "--no-verify",
        action="store_true",
        help="recording: skip playing every frame to check that the file is whole (by default "
        "a damaged recording is refused; the check reads the whole file, minutes for hours)",
    )
    p.add_argument(
        "--size",
        metavar="WxH",
        help="live device: the stream resolution to describe (default: each stream's default)",
    )


def run(args) -> int:
    from ..errors import RigkitError, given_by
    from ..io import realsense

    if args.bag:
        if args.size:
            raise RigkitError("--size applies to a live device; a recording has one resolution")
        from .fit_bag import parse_topics

        with given_by("--bag"):
            opened = realsense.open_recording(args.bag, parse_topics(args.topic))
        with opened as rec:
            rig = rec.rig()
            lacks = list(rec.lacks)
            # a file whose frames do not decode may hold a damaged calibration too
            played = None if args.no_verify else rec.verify()
        if played:
            raise RigkitError(
                f"--bag {args.bag} played {played}: the recording is damaged, so its "
                f"calibration is not trusted either; {args.out} was not written"
            )
    else:
        lacks = []
        sizes = None
        if args.size:
            try:
                w, h = (int(v) for v in args.size.lower().split("x"))
            except ValueError:
                raise RigkitError(f"--size must look like 1280x720, got {args.size!r}") from None
            sizes = {
                n: (w, h)
                for n in ("realsense", "realsense_depth", "realsense_ir1", "realsense_ir2")
            }
        rig = realsense.device_rig(args.serial, sizes)
    path = rig.save(args.out)
    print(f"wrote {path}: {describe(rig)}")
    if lacks:
        print(f"note: {args.bag}: " + "; ".join(lacks))
    return 0


def describe(rig) -> str:
    """One line per camera: name, size, focal length and distance from the reference."""
    parts = []
    for name, cam in rig.cameras.items():
        part = f"{name} {cam.width}x{cam.height} fx {cam.fx:.1f}"
        if name != rig.reference:
            part += f" at {1000 * rig.baseline(rig.reference, name):.1f} mm"
        parts.append(part)
    return "; ".join(parts)
