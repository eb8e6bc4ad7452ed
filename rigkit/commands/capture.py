"""`rigkit capture`: synchronised mono + RealSense colour + aligned depth, to files."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Record frames from a mono camera (OpenCV VideoCapture: a device index or a URL) and a RealSense
at once, pairing each RealSense frame with the mono frame nearest in time (both stamped with the
host clock on arrival), and write them as files that 'rigkit fit' and 'rigkit calibrate' read:
  OUT/mono/NNNNNN.png           mono frames (OUT/mono/timestamps.csv: their times, ms)
  OUT/color/NNNNNN.png          RealSense colour
  OUT/depth/NNNNNN.png          RealSense depth aligned to colour (rs.align), 16-bit mm
  OUT/pairs.csv                 per frame: both times, the pairing skew, RealSense frame numbers
  OUT/realsense.yaml            the RealSense's factory calibration (as 'rigkit realsense-info')
It prints the pairing skew (median and largest). Pairs farther apart than --max-skew are skipped.

example:
  rigkit capture --out captures --mono-device 0 --frames 50
  rigkit fit --method reproject --rig rig.yaml --image captures/mono --depth captures/depth \\
             --out captures/fit
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--serial", metavar="S", help="RealSense serial number (default: the only one)")
    p.add_argument(
        "--mono-device",
        default="0",
        metavar="0|URL",
        help="mono camera: a VideoCapture index or a stream URL / file (default 0)",
    )
    p.add_argument(
        "--frames", type=int, default=30, metavar="N", help="pairs to record (default 30)"
    )
    p.add_argument(
        "--size", default="640x480", metavar="WxH", help="RealSense resolution (default 640x480)"
    )
    p.add_argument("--fps", type=int, default=30, help="RealSense frame rate (default 30)")
    p.add_argument(
        "--max-skew",
        type=float,
        default=20.0,
        metavar="MS",
        help="skip pairs whose mono and RealSense times differ by more (default 20 ms)",
    )
    p.add_argument(
        "--every",
        type=int,
        default=1,
        metavar="K",
        help="keep every K-th RealSense frame (for calibration views; default 1)",
    )


def run(args) -> int:
    from ..errors import RigkitError
    from ..io import realsense_live
    from ._common import progress

    if args.frames < 1:
        raise RigkitError(f"--frames must be at least 1, got {args.frames}")
    if args.every < 1:
        raise RigkitError(f"--every must be at least 1, got {args.every}")
    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        raise RigkitError(f"--size must look like 640x480, got {args.size!r}") from None
    src = int(args.mono_device) if args.mono_device.isdigit() else args.mono_device
    with realsense_live.LiveRealSense(args.serial, (w, h), args.fps) as rs_cam:
        with realsense_live.MonoCamera(src) as mono:
            session = realsense_live.capture(
                rs_cam,
                mono,
                args.out,
                frames=args.frames,
                max_skew_ms=args.max_skew,
                every=args.every,
                bar=lambda it: progress(it, desc="capture", total=args.frames),
            )
    print(session.summary())
    return 0
