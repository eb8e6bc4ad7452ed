"""`rigkit calibrate`: intrinsics and extrinsics of a rig from board views; writes a rig file."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Calibrate every camera of a rig from views of a ChArUco board or a chessboard, and the pose of
each camera relative to the reference, then write the rig file that 'rigkit fit --method
reproject' and 'rigkit stereo' read (X_cam = R @ X_ref + t, metres).

Each --camera NAME=SOURCE takes a folder of images, a glob ('left*.jpg') or a video file
(every --every-th frame). Views pair across cameras by file-name stem (or the number it ends
with: left01.jpg with right01.jpg), by frame index for videos, or by a caliscope-style
timestamps CSV (--timestamps; cam_id from the number the video name ends with).

Per camera: calibrateCamera over the views with enough corners, dropping outlier views and
corners while the RMS falls (each rejection is printed). Per camera pair: stereoCalibrate with
the intrinsics fixed, then refined jointly. The report (--report r.json, plus r.png) holds the
RMS per view, rejected views and why, standard deviations, coverage, baseline and rotation,
and a cross-validation: two calibrations from the two halves of the views, compared over the
whole image (in pixels).

examples:
  rigkit calibrate --board calib/boards/opencv_chessboard_9x6.yaml \\
      --camera left='data/left*.jpg' --camera right='data/right*.jpg' --out rig.yaml \\
      --report report.json
  rigkit calibrate --board calib/boards/charuco_a4.yaml --camera mono=captures/mono \\
      --camera realsense=captures/color --fix-intrinsics realsense=captures/realsense.yaml \\
      --out rig.yaml --report report.json
"""

MODELS = ("k1", "k2", "k2p", "k3", "rational")  # static copy: --help must not import cv2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--board", required=True, help="board YAML file (calib/boards/*.yaml)")
    p.add_argument(
        "--camera",
        action="append",
        required=True,
        metavar="NAME=SOURCE",
        help="a camera and its images (folder, glob) or video; repeat for each camera",
    )
    p.add_argument("--reference", metavar="NAME", help="reference camera (default: the first)")
    p.add_argument(
        "--fix-intrinsics",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="keep this camera's intrinsics from a rig file or an OpenCV FileStorage yml",
    )
    p.add_argument("--out", required=True, help="output rig file (YAML)")
    p.add_argument("--report", metavar="JSON", help="write the report here (and a .png beside)")
    p.add_argument(
        "--model",
        choices=MODELS,
        default="k2p",
        help="distortion coefficients solved: k1 | k2 (k1,k2) | k2p (k1,k2,p1,p2; default) | "
        "k3 (k1,k2,p1,p2,k3) | rational (8)",
    )
    p.add_argument("--every", type=int, default=1, metavar="N", help="use every Nth video frame")
    p.add_argument("--timestamps", metavar="CSV", help="pair video frames by this CSV's sync_index")
    p.add_argument(
        "--min-corners", type=int, default=6, help="fewest corners a view needs (default 6)"
    )
    p.add_argument(
        "--min-views", type=int, default=4, help="fewest views a camera needs (default 4)"
    )
    p.add_argument("--no-reject", action="store_true", help="keep every view and corner")
    p.add_argument(
        "--no-joint", action="store_true", help="skip the joint refinement of the intrinsics"
    )


def _pairs(items, what: str) -> dict[str, str]:
    from ..errors import RigkitError

    out = {}
    for item in items:
        if "=" not in item:
            raise RigkitError(f"{what} expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        if not k or not v:
            raise RigkitError(f"{what} expects NAME=VALUE, got {item!r}")
        if k in out:
            raise RigkitError(f"{what} names the camera {k!r} twice")
        out[k] = v
    return out


def _fixed_camera(name: str, path: str):
    from ..errors import RigkitError
    from ..rig import Rig

    rig = Rig.load(path)
    if name in rig.cameras:
        return rig[name]
    if len(rig.cameras) == 1:
        return next(iter(rig.cameras.values()))
    raise RigkitError(
        f"--fix-intrinsics {name}: {path} has cameras {', '.join(rig.cameras)}, "
        f"but none named {name}"
    )


def run(args) -> int:
    from ..calib.board import load_board
    from ..calib.pipeline import calibrate_sources
    from ..calib.report import report_dict, summary_text, write_report
    from ._common import progress

    board = load_board(args.board)
    sources = _pairs(args.camera, "--camera")
    fixed = {
        n: _fixed_camera(n, f) for n, f in _pairs(args.fix_intrinsics, "--fix-intrinsics").items()
    }
    cal = calibrate_sources(
        board,
        sources,
        reference=args.reference,
        fixed=fixed,
        model=args.model,
        every=args.every,
        timestamps=args.timestamps,
        progress=progress,
        min_corners=args.min_corners,
        min_views=args.min_views,
        reject=not args.no_reject,
        refine=not args.no_joint,
    )
    cal.rig.save(args.out)
    if args.report:
        jpath, png, rep = write_report(cal, args.report)
    else:
        rep = report_dict(cal)
    print(summary_text(rep))
    print(f"wrote {args.out}" + (f", {jpath} and {png}" if args.report else ""))
    return 0
