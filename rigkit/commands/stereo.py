"""`rigkit stereo`: depth from two cameras of a rig (rectify, SGBM, LR check, fill / WLS)."""

from __future__ import annotations

import argparse

from ._common import ListOptions, Registry, add_depth_scale  # stdlib only: keeps --help fast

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
    add_depth_scale(p)


def run(args) -> int:
    import logging

    import numpy as np

    from .. import io, viz
    from ..errors import RigkitError
    from ..io.cloud import write_ply
    from ..rig import Rig
    from ..stereo import StereoPipeline, point_cloud
    from ._common import output_path, parse_sets, progress

    log = logging.getLogger("rigkit.stereo")
    outputs = [args.out_disparity, args.out_depth, args.out_cloud, args.preview]
    if not any(outputs):
        raise RigkitError(
            "give at least one of --out-disparity, --out-depth, --out-cloud, --preview"
        )
    rig = Rig.load(args.rig)
    left_cam, right_cam = _camera_names(rig, args.left_camera, args.right_camera)
    options = parse_sets(args.set)
    for key in ("near", "far"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.left_grid and args.rectified_grid:
        raise RigkitError("--left-grid (the default) and --rectified-grid exclude each other")
    pipe = StereoPipeline(rig, left_cam, right_cam, args.rectified, args.preset, options)
    depth_rig = _depth_rig(rig, left_cam, pipe.rectification, args.rectified_grid)
    frames = io.pair_by_stem(
        {
            "left": io.list_files(args.left, io.images.IMAGE_EXTS),
            "right": io.list_files(args.right, io.images.IMAGE_EXTS),
        }
    )
    many = len(frames) > 1
    written = []
    for fr in progress(frames, desc=f"stereo {args.preset}"):
        stem = fr["left"].stem
        left = io.read_image(fr["left"])
        res = pipe.process(left, io.read_image(fr["right"]))
        if args.out_disparity:
            written.append(
                io.write_disparity(
                    output_path(args.out_disparity, stem, many, ".npy"), res.disparity
                )
            )
        depth = res.depth if args.rectified_grid else res.rect.to_left_grid(res.depth)
        if args.out_depth:
            path = output_path(args.out_depth, stem, many, ".png")
            written.append(io.write_depth(path, depth, args.depth_scale, camera=depth_rig))
        if args.out_cloud:
            pts, cols = point_cloud(res.disparity, res.rect.Q, res.left_rect, res.rect.R_left)
            written.append(write_ply(output_path(args.out_cloud, stem, many, ".ply"), pts, cols))
        if args.preview:
            shown = res.left_rect if args.rectified_grid else left
            near, far = viz.depth_range(depth)
            grid = "rectified grid" if args.rectified_grid else "left camera's grid"
            tiles = [
                (f"{left_cam} image", shown),
                (f"depth ({grid})", viz.colorize_depth(depth, near, far)),
            ]
            pic = viz.with_key(
                viz.figure_grid([tiles], tile_height=shown.shape[0]),
                [lambda w, a=near, b=far: viz.depth_colorbar(a, b, w)],
            )
            written.append(io.write_image(output_path(args.preview, stem, many, ".png"), pic))
        log.debug(
            "%s: %.1f%% of pixels have depth, %.0f ms",
            stem,
            100 * np.isfinite(depth).mean(),
            1000 * res.info["timings"]["total"],
        )
    conf_path = written[0].parent / "rigkit-stereo.conf.yaml" if many else None
    conf_path = conf_path or written[0].with_suffix(".conf.yaml")
    _write_record(conf_path, args, pipe, left_cam, right_cam, len(frames))
    where = written[0].parent if many else ", ".join(str(p) for p in written)
    print(f"wrote {len(written)} file(s) for {len(frames)} pair(s) ({where}); conf in {conf_path}")
    return 0


def _list_options(_name) -> str:
    from ..options import describe
    from ..stereo.options import OPTIONS, PRESETS

    return describe("stereo", OPTIONS, PRESETS, "balanced")


def _camera_names(rig, left: str | None, right: str | None) -> tuple[str, str]:
    """Left defaults to 'left' if the rig has it, else the reference; right to 'right' or the
    only other camera."""
    from ..errors import RigkitError

    names = list(rig.cameras)
    if left is None:
        left = "left" if "left" in names else rig.reference
    if right is None:
        others = [n for n in names if n != left]
        if "right" in others:
            right = "right"
        elif len(others) == 1:
            right = others[0]
        else:
            raise RigkitError(
                f"the rig has cameras {', '.join(names)}; name the second one with --right-camera"
            )
    for n in (left, right):
        if n not in names:
            raise RigkitError(f"the rig has no camera named {n!r}; it has {', '.join(names)}")
    if left == right:
        raise RigkitError("--left-camera and --right-camera must differ")
    return left, right


def _depth_rig(rig, left: str, rect, rectified_grid: bool):
    """The rig file written beside each depth map: its reference camera is the grid the map
    lies on. The rectified grid is a pinhole camera of its own (K of the rectified view, no
    distortion), rotated from the left camera by R_left; the left camera is listed with that
    pose so the record says how the two relate."""
    from ..camera import Camera
    from ..rig import Rig

    if not rectified_grid or rect.is_identity:
        return Rig({left: rig[left]})
    name = f"{left}_rectified"
    w, h = rect.size
    cams = {name: Camera(w, h, rect.K.copy(), []), left: rig[left]}
    # X_rect = R_left @ X_left, so X_left = R_left^T @ X_rect
    return Rig(cams, {left: (rect.R_left.T.copy(), [0.0, 0.0, 0.0])}, reference=name)


def _write_record(path, args, pipe, left_cam: str, right_cam: str, n: int) -> None:
    """Save what reproduces the outputs: the resolved conf and the rectified geometry."""
    import yaml

    from .. import io

    rect = pipe.rectification
    record = {
        "preset": args.preset,
        "rig": args.rig,
        "left_camera": left_cam,
        "right_camera": right_cam,
        "rectified_input": bool(args.rectified),
        "depth_grid": "rectified left" if args.rectified_grid else "left camera",
        "frames": n,
        "conf": {k: (v.item() if hasattr(v, "item") else v) for k, v in pipe.conf.items()},
        "rectified_camera": {
            "width": rect.size[0],
            "height": rect.size[1],
            "K": rect.K.tolist(),
            "R_left": rect.R_left.tolist(),
            "Q": rect.Q.tolist(),
            "baseline_m": rect.baseline,
            "doffs_px": rect.doffs,
        },
        "depth_scale": args.depth_scale,
    }
    io.atomic_write_text(path, yaml.safe_dump(record, sort_keys=False))
