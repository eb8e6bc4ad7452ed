"""`rigkit fit`: depth for the mono camera from a RealSense frame, with any registered method."""

from __future__ import annotations

import argparse

# stdlib only: keeps --help fast
from ._common import (
    BATCH_EPILOG,
    ListOptions,
    Registry,
    add_batch_arguments,
    add_depth_scale,
    add_max_depth,
    add_max_pixels,
    add_out_depth_scale,
    add_scheduler_arguments,
    add_skip_missing,
)
from .fit_bag import add_bag_arguments, parse_topics

DESCRIPTION = """\
Fit a depth map for the mono camera, at its full resolution, from a RealSense colour + depth
frame. Methods:
  reproject  calibrated: back-project the RealSense depth and z-buffer it into the mono camera
             (needs --rig from 'rigkit calibrate').
  feature    calibration-free: match features between the two colour images and fill SLIC
             superpixels with the matched depths (the paper's method; --preset paper|robust).
  auto       reproject with --rig; without one, self-calibrate the rig from the first frames
             given (--set frames=N, default 10; see 'rigkit selfcal') and reproject every frame.
             Needs the RealSense intrinsics: --intrinsics realsense=FILE, or --bag. Fills by
             default: reproject's fill, also beyond the RealSense's view (fill_outside), then
             the nearest depth for every pixel still empty (fill_all); filled pixels are 2 in
             --out-support (--set fill=false: the bare reprojection).

--image, --color, --depth and --out may each name a folder; frames pair by file-name stem.
Depth PNGs read are 16-bit in units of --depth-scale metres (RealSense: 0.001), those written
in units of --out-depth-scale (default 0.001: mm); .npy is float metres.

--bag REC replaces --color and --depth: a RealSense recording (librealsense's .db3/.bag, or a
ROS bag of the realsense2_camera node: .bag, .db3, .mcap or a rosbag2 folder) is played once,
and each mono image (--image, a folder with timestamps.csv as 'rigkit capture' writes it, or
files named by their time in ms: 1702563456123.5.png, not a frame number like 000001.png) gets
the recorded frame nearest in time (--max-skew), whose colour frame has the depth frame nearest
to it (--depth-skew). The depth is aligned to the recording's colour camera by rs.align (a ROS
bag's aligned_depth_to_color topic), or by rigkit's reprojection when the rig has a
'realsense_depth' camera (from 'rigkit realsense-info') or --bag-align rigkit is given; the
reproject method skips that step and reprojects the depth camera straight into the mono camera.
Depth of 65535 or past --max-depth is unknown.

example:
  rigkit fit --method reproject --rig rig.yaml --image mono.png --depth rs_depth.png \\
             --out mono_depth.png --preview preview.png
  rigkit fit --method reproject --rig rig.yaml --bag rec.db3 --image capture/mono --out depth/
"""


EPILOG = BATCH_EPILOG


def _methods():
    from ..fit import FITTERS

    return sorted(FITTERS)


def _presets():
    from ..fit import FITTERS

    return sorted({name for cls in FITTERS.values() for name in cls.presets})


# read from the registries when argparse needs them: no copy of the names here
METHODS = Registry(_methods, "rigkit.fit.FITTERS")
PRESETS = Registry(_presets, "rigkit.fit.FITTERS[*].presets")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--method",
        required=True,
        choices=METHODS,
        metavar="METHOD",
        help="depth-fitting method: %(choices)s",
    )
    p.add_argument(
        "--rig",
        help="rig file (YAML): required by reproject; feature ignores it; auto reprojects with it",
    )
    p.add_argument(
        "--intrinsics",
        action="append",
        metavar="NAME=FILE",
        help="auto without --rig: known intrinsics of camera NAME (realsense, mono) from a "
        "one-camera rig file (repeatable)",
    )
    p.add_argument("--image", required=True, help="mono image, or folder of them")
    p.add_argument(
        "--color",
        help="RealSense colour image or folder: required by feature; reproject ignores it",
    )
    p.add_argument(
        "--depth",
        help="RealSense depth aligned to its colour (.png/.npy/.pfm) or folder (or use --bag)",
    )
    p.add_argument(
        "--out",
        required=True,
        help="output depth .png (16-bit, --out-depth-scale) or .npy (float m), or a folder",
    )
    add_depth_scale(p, "read (--depth)")
    add_skip_missing(p)
    add_batch_arguments(p)
    add_scheduler_arguments(p)
    add_max_pixels(p)
    add_out_depth_scale(p)
    add_max_depth(p)
    add_bag_arguments(p)
    p.add_argument(
        "--mono",
        default="mono",
        metavar="NAME",
        help="mono camera's name in the rig (default: mono)",
    )
    p.add_argument(
        "--realsense",
        default="realsense",
        metavar="NAME",
        help="RealSense colour camera's name in the rig (default: realsense)",
    )
    p.add_argument(
        "--preset",
        choices=PRESETS,
        metavar="NAME",
        help="named configuration of the method (%(choices)s; --list-options lists each "
        "method's): feature (default: robust)",
    )
    p.add_argument(
        "--fill",
        action="store_true",
        default=None,
        help="reproject: fill holes guided by the mono image, marked filled in support "
        "(default: off). feature and auto fill by default (--set fill=false keeps only "
        "the matched or reprojected pixels)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override one option of the method (repeatable); --list-options shows the keys",
    )
    p.add_argument("--list-options", action=ListOptions, metavar="METHOD", lister=list_options)
    p.add_argument(
        "--preview",
        metavar="PNG",
        help="write a picture of the result with its colour bar (m) and legend (or a folder)",
    )
    p.add_argument(
        "--out-support",
        metavar="PNG",
        help="write the support codes (0 unknown, 1 observed, 2 filled, 3 occluded, 4 outside "
        "the RealSense's view) as an 8-bit PNG, and a coloured picture with a legend beside it "
        "(NAME.color.png)",
    )


def list_options(method: str | None) -> str:
    """The ``--set`` keys of one method (or of every method), for ``--list-options``, from
    each fitter's declarations (``rigkit.options``)."""
    from ..errors import RigkitError
    from ..fit import FITTERS
    from ..options import describe

    if method is not None and method not in FITTERS:
        raise RigkitError(f"unknown method {method!r}; choose one of {', '.join(sorted(FITTERS))}")
    tables = []
    for name in [method] if method else sorted(FITTERS):
        cls = FITTERS[name]
        preset = cls.default_conf.get("preset")
        tables.append(describe(f"fit --method {name}", cls.options, cls.presets, preset))
    return "\n\n".join(tables)


# what a local cluster's workers import as they start, while the client plans (docs/scale.md)
PRELOAD = ("rigkit.pipeline.fit_worker", "rigkit.fit")


def run(args) -> int:
    from ._common import executor

    with executor(args, PRELOAD) as ex:  # a --scheduler starts connecting now
        return _run(args, ex)


def _run(args, ex) -> int:
    from ..errors import RigkitError
    from ..pipeline import fit_frames, fit_recording
    from ._common import max_pixels, parse_sets, progress, report_batch, report_skipped
    from .selfcal import load_intrinsics

    options = parse_sets(args.set)
    if args.preset is not None:
        options["preset"] = args.preset
    if args.fill:
        options["fill"] = True
    outputs = dict(
        out_depth_scale=args.out_depth_scale,
        max_depth=args.max_depth,
        support=args.out_support,
        preview=args.preview,
        on_error=args.on_error,
        resume=args.resume,
        progress=progress,
    )
    common = dict(rig=args.rig, mono=args.mono, realsense=args.realsense, options=options)
    known = load_intrinsics(args.intrinsics) if args.method == "auto" and not args.rig else None
    if args.bag:
        if args.depth or args.color:
            raise RigkitError("give either --bag or --depth/--color, not both")
        run = fit_recording(
            args.method,
            args.image,
            args.bag,
            args.out,
            **common,
            intrinsics=known,
            align=args.bag_align,
            topics=parse_topics(args.topic),
            max_skew=args.max_skew,
            depth_skew=args.depth_skew,
            time_offset=args.time_offset,
            executor=ex,
            **outputs,
        )
        skew = run.record["pairing_skew_ms"]
        n = len(run.written)
        print(
            f"wrote {n} depth map(s) ({_where(run)}) from {n} of {run.inputs} mono frames "
            f"paired with {args.bag} (|skew| median {skew['median']:.1f} ms, max "
            f"{skew['max']:.1f} ms); configuration in {run.record_path}"
        )
        return report_batch(run)
    if not args.depth:
        raise RigkitError("--depth is required (or give a RealSense recording with --bag)")
    run = fit_frames(
        args.method,
        args.image,
        args.depth,
        args.out,
        color=args.color,
        **common,
        intrinsics=known,
        depth_scale=args.depth_scale,
        skip_missing=args.skip_missing,
        max_pixels=max_pixels(args),
        executor=ex,
        **outputs,
    )
    report_skipped(run.skipped)
    print(
        f"wrote {len(run.written)} depth map(s) ({_where(run)}); configuration in {run.record_path}"
    )
    return report_batch(run)


def _where(run) -> str:
    """The one output, or the folder of several."""
    if run.inputs > 1:
        return str(run.record_path.parent)
    return str(run.written[0]) if len(run.written) else "none"
