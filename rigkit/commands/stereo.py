"""`rigkit stereo`: depth from two cameras of a rig (rectify, SGBM, LR check, fill / WLS)."""

from __future__ import annotations

import argparse

from ._common import (  # stdlib only: keeps --help fast
    BATCH_EPILOG,
    ListOptions,
    Registry,
    add_batch_arguments,
    add_max_pixels,
    add_out_depth_scale,
    add_scheduler_arguments,
    add_skip_missing,
)

DESCRIPTION = """\
Depth for the left camera from a stereo pair of any two rig cameras (two mono cameras, the mono
camera with the RealSense colour camera, or the RealSense's two IR imagers).

The pair is rectified with the rig's calibration (maps computed once per run), matched with
StereoSGBM (3-way), checked left-right and filtered. Depth and the preview lie on the left
camera's own pixels (so they line up with 'rigkit fit' and ground truth for that camera);
--rectified-grid keeps them on the rectified grid instead, which has another K. Each depth file
gets its camera beside it (depth.png -> depth.rig.yaml, a rig file; docs/formats.md), which
'rigkit eval' checks. Disparity only exists on the rectified grid (its K and Q go into the
.conf.yaml written beside the outputs). The point cloud is in the left camera's frame.
With --rectified (Middlebury, RealSense IR) rectification is skipped: disparity is
x_left - x_right on the input grid and depth uses the rig's K, baseline and cx difference.

Presets: fast (half resolution), balanced (default), quality (right matcher, full-res fill).
The disparity range comes from --near/--far and the rig (or --set num_disparities=N
--set min_disparity=M in pixels). --left and --right may name folders; frames pair by file stem.

example:
  rigkit stereo --rig rig.yaml --left left.png --right right.png --near 0.5 --far 8 \\
                --out-depth depth.png --out-cloud cloud.ply --preview preview.png
"""


EPILOG = BATCH_EPILOG


def _presets():
    from ..stereo import PRESETS

    return list(PRESETS)


PRESETS = Registry(_presets, "rigkit.stereo.PRESETS")  # read when argparse needs it


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--rig", required=True, help="rig file (YAML) holding both cameras")
    p.add_argument("--left", required=True, help="left image, or a folder of them")
    p.add_argument("--right", required=True, help="right image, or a folder of them")
    p.add_argument(
        "--left-camera",
        metavar="NAME",
        help="left camera in the rig, the one that gets depth (default: 'left' if the rig has "
        "it, else its reference)",
    )
    p.add_argument(
        "--right-camera",
        metavar="NAME",
        help="right camera in the rig (default: 'right', else the rig's only other camera)",
    )
    p.add_argument("--rectified", action="store_true", help="the input is already rectified")
    p.add_argument(
        "--rectified-grid",
        action="store_true",
        help="write depth and preview on the rectified left grid (another K: its camera goes "
        "into DEPTH.rig.yaml) instead of the left camera's own pixels",
    )
    # the default since the rectified grid stopped being it; kept so old command lines run
    p.add_argument("--left-grid", action="store_true", help=argparse.SUPPRESS)
    p.add_argument(
        "--preset",
        default="balanced",
        choices=PRESETS,
        metavar="NAME",
        help="named configuration: %(choices)s (default: balanced)",
    )
    p.add_argument("--near", type=float, metavar="M", help="nearest depth searched (default 0.3)")
    p.add_argument("--far", type=float, metavar="M", help="farthest depth searched (default 10)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one option (repeatable); --list-options shows the keys",
    )
    p.add_argument("--list-options", action=ListOptions, nargs=0, lister=_list_options)
    p.add_argument("--out-disparity", metavar="D", help="disparity .npy or .pfm (or a folder)")
    p.add_argument("--out-depth", metavar="Z", help="depth .png (16-bit) or .npy (or a folder)")
    p.add_argument("--out-cloud", metavar="C", help="coloured point cloud .ply (or a folder)")
    p.add_argument(
        "--preview",
        metavar="P",
        help="picture of image + depth with its colour bar (m), .png (or a folder)",
    )
    add_out_depth_scale(p)
    add_skip_missing(p)
    add_batch_arguments(p)
    add_scheduler_arguments(p)
    add_max_pixels(p)
    # --depth-scale is the scale of depth read everywhere; stereo reads none, so it refuses it
    # (it meant the output's scale before --out-depth-scale existed)
    p.add_argument("--depth-scale", type=float, default=None, help=argparse.SUPPRESS)


# what a local cluster's workers import as they start, while the client plans (docs/scale.md)
PRELOAD = ("rigkit.pipeline.stereo", "rigkit.stereo")


def run(args) -> int:
    from ._common import executor

    with executor(args, PRELOAD) as ex:  # a --scheduler starts connecting now
        return _run(args, ex)


def _run(args, ex) -> int:
    from ..errors import RigkitError
    from ..pipeline import stereo_frames
    from ._common import max_pixels, parse_sets, progress, report_batch, report_skipped

    if args.depth_scale is not None:
        raise RigkitError(
            "--depth-scale is the scale of depth PNGs read, and stereo reads none; give the "
            "scale of the depth PNGs it writes with --out-depth-scale"
        )
    options = parse_sets(args.set)
    for key in ("near", "far"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.left_grid and args.rectified_grid:
        raise RigkitError("--left-grid (the default) and --rectified-grid exclude each other")
    run = stereo_frames(
        args.rig,
        args.left,
        args.right,
        left_camera=args.left_camera,
        right_camera=args.right_camera,
        rectified=args.rectified,
        rectified_grid=args.rectified_grid,
        preset=args.preset,
        options=options,
        out_disparity=args.out_disparity,
        out_depth=args.out_depth,
        out_cloud=args.out_cloud,
        preview=args.preview,
        out_depth_scale=args.out_depth_scale,
        skip_missing=args.skip_missing,
        max_pixels=max_pixels(args),
        on_error=args.on_error,
        resume=args.resume,
        progress=progress,
        executor=ex,
    )
    report_skipped(run.skipped)
    n = len(run.written)  # counted as it is read: no list of every output (issue 16)
    where = run.record_path.parent if run.pairs > 1 else ", ".join(str(p) for p in run.written)
    done = run.pairs - len(run.failed)
    print(
        f"wrote {n} file(s) for {done} of {run.pairs} pair(s) ({where}); conf in {run.record_path}"
    )
    return report_batch(run, "pair")


def _list_options(_name) -> str:
    from ..options import describe
    from ..stereo.options import OPTIONS, PRESETS

    return describe("stereo", OPTIONS, PRESETS, "balanced")
