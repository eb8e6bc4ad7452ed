"""`rigkit calibrate`: intrinsics and extrinsics of a rig from board views; writes a rig file."""

from __future__ import annotations

import argparse
import re

from ._common import Registry  # stdlib only: keeps --help fast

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
  rigkit calibrate --board calib/boards/caliscope_4x5_inverted.yaml \
      --camera cam0=extrinsic/cam_0.mp4 ... --camera cam3=extrinsic/cam_3.mp4 \
      --timestamps extrinsic/timestamps.csv --intrinsics-from intrinsic \
      --out rig.yaml --report report.json --caliscope-out camera_array.toml
"""


def _models():
    from ..calib.solve import MODELS

    return list(MODELS)


MODELS = Registry(_models, "rigkit.calib.solve.MODELS")  # read when argparse needs it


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
        metavar="[NAME=]FILE",
        help="keep a camera's intrinsics from a rig file, an OpenCV FileStorage yml or "
        "caliscope's camera_array.toml; FILE alone fixes every camera it names (by name, or "
        "by the number the name ends with: cam2 is caliscope's cam_id 2)",
    )
    p.add_argument(
        "--intrinsics-from",
        action="append",
        default=[],
        metavar="NAME=SOURCE | FOLDER",
        help="solve a camera's intrinsics from a separate capture (video, folder, glob), then "
        "hold them fixed for the rig, as caliscope does; a FOLDER alone holds one capture per "
        "camera, named after it or its cam_id (caliscope's calibration/intrinsic/cam_2.mp4)",
    )
    p.add_argument(
        "--caliscope-out",
        metavar="TOML",
        help="also write the rig as caliscope's camera_array.toml (world frame = reference)",
    )
    p.add_argument("--out", required=True, help="output rig file (YAML)")
    p.add_argument("--report", metavar="JSON", help="write the report here (and a .png beside)")
    p.add_argument(
        "--model",
        choices=MODELS,
        metavar="MODEL",
        default="k2p",
        help="distortion coefficients solved: k1 | k2 (k1,k2) | k2p (k1,k2,p1,p2; default) | "
        "k3 (k1,k2,p1,p2,k3) | rational (8)",
    )
    p.add_argument("--every", type=int, default=1, metavar="N", help="use every Nth video frame")
    p.add_argument(
        "--timestamps",
        metavar="CSV",
        help="pair video frames by this caliscope CSV's sync_index (sync_index, cam_id, "
        "frame_index; or the older frame_time instead of frame_index)",
    )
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


def _match(name: str, rig):
    """The camera of ``rig`` named ``name``, or the one whose name ends with the same number
    (cam2 and caliscope's cam_id 2), or None."""
    if name in rig.cameras:
        return rig[name]
    num = re.search(r"(\d+)$", name)
    same = [n for n in rig.cameras if num and re.search(rf"(^|\D){num.group(1)}$", n)]
    return rig[same[0]] if len(same) == 1 else None


def _fixed_cameras(items, cameras: list[str]) -> dict:
    """--fix-intrinsics NAME=FILE (a one-camera file fits any name), or FILE alone: every
    camera the file names."""
    from ..calib.caliscope import load_any_rig
    from ..errors import RigkitError

    out = {}
    for name, path in _pairs([i for i in items if "=" in i], "--fix-intrinsics").items():
        rig = load_any_rig(path)
        cam = next(iter(rig.cameras.values())) if len(rig.cameras) == 1 else _match(name, rig)
        if cam is None:
            raise RigkitError(
                f"--fix-intrinsics {name}: {path} has cameras {', '.join(rig.cameras)}, "
                f"but none named {name}"
            )
        out[name] = cam
    for path in (i for i in items if "=" not in i):
        rig = load_any_rig(path)
        found = {n: c for n in cameras if n not in out and (c := _match(n, rig)) is not None}
        if not found:
            raise RigkitError(
                f"--fix-intrinsics {path}: it has cameras {', '.join(rig.cameras)}, none of "
                f"which is one of {', '.join(cameras)}; write NAME={path}"
            )
        out.update(found)
    return out


def run(args) -> int:
    from ..calib.board import load_board
    from ..calib.caliscope import write_caliscope_array
    from ..calib.pipeline import calibrate_sources, intrinsic_sources
    from ..calib.report import report_dict, summary_text, write_report
    from ..errors import given_by
    from ..pipeline.outputs import check_single_outputs
    from ._common import progress

    with given_by("--board"):
        board = load_board(args.board)
    # found now, not after the calibration
    check_single_outputs(
        {"--out": args.out, "--report": args.report, "--caliscope-out": args.caliscope_out},
        {"--board": [args.board], "--timestamps": [args.timestamps]},
    )
    sources = _pairs(args.camera, "--camera")
    fixed = _fixed_cameras(args.fix_intrinsics, list(sources))
    intrinsics_from = _pairs([i for i in args.intrinsics_from if "=" in i], "--intrinsics-from")
    for folder in (i for i in args.intrinsics_from if "=" not in i):
        found = intrinsic_sources(folder, [n for n in sources if n not in fixed])
        intrinsics_from.update({n: s for n, s in found.items() if n not in intrinsics_from})
    cal = calibrate_sources(
        board,
        sources,
        reference=args.reference,
        fixed=fixed,
        model=args.model,
        every=args.every,
        timestamps=args.timestamps,
        progress=progress,
        intrinsics_from=intrinsics_from,
        min_corners=args.min_corners,
        min_views=args.min_views,
        reject=not args.no_reject,
        refine=not args.no_joint,
    )
    cal.rig.save(args.out)
    if args.caliscope_out:
        write_caliscope_array(
            cal.rig, args.caliscope_out, {n: it.rms for n, it in cal.intrinsics.items()}
        )
    if args.report:
        jpath, png, rep = write_report(cal, args.report)
    else:
        rep = report_dict(cal)
    print(summary_text(rep))
    extra = ([f"{jpath}", f"{png}"] if args.report else []) + (
        [args.caliscope_out] if args.caliscope_out else []
    )
    print(f"wrote {args.out}" + (f", {', '.join(extra)}" if extra else ""))
    return 0
