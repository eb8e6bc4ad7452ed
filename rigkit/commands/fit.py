"""`rigkit fit`: depth for the mono camera from a RealSense frame, with any registered method."""

from __future__ import annotations

import argparse

# stdlib only: keeps --help fast
from ._common import ListOptions, Registry, add_depth_scale, add_max_depth
from .fit_bag import add_bag_arguments

DESCRIPTION = """\
Fit a depth map for the mono camera, at its full resolution, from a RealSense colour + depth
frame. Methods:
  reproject  calibrated: back-project the RealSense depth and z-buffer it into the mono camera
             (needs --rig from 'rigkit calibrate').
  feature    calibration-free: match features between the two colour images and fill SLIC
             superpixels with the matched depths (the paper's method; --preset paper|robust).
  auto       reproject with --rig; without one, self-calibrate the rig from the first frames
             given (--set frames=N, default 10; see 'rigkit selfcal') and reproject every frame.
             Needs the RealSense intrinsics: --intrinsics realsense=FILE, or --bag.

--image, --color, --depth and --out may each name a folder; frames pair by file-name stem.
Depth PNGs are 16-bit in units of --depth-scale metres (RealSense: 0.001); .npy is float metres.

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
        "--out", required=True, help="output depth .png (16-bit mm) or .npy (float m), or a folder"
    )
    add_depth_scale(p)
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
        "(default: off). feature ignores it: it always fills (--set fill=false keeps only "
        "the matched pixels)",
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


def run(args) -> int:
    from .. import io
    from ..errors import RigkitError
    from ..fit import FITTERS
    from ..fit.base import rig_for_fit
    from ..io.realsense_frames import limit_depth
    from ..rig import Rig
    from ._common import parse_sets, progress

    options = parse_sets(args.set)
    if args.preset is not None:
        options["preset"] = args.preset
    if args.fill:
        options["fill"] = True
    if "max_depth" in getattr(FITTERS.get(args.method), "default_conf", {}):  # its range test
        options.setdefault("max_depth", args.max_depth)
    full_rig = Rig.load(args.rig) if args.rig else None
    rig = rig_for_fit(full_rig, args.mono, args.realsense) if full_rig else None
    if args.bag:
        if args.depth or args.color:
            raise RigkitError("give either --bag or --depth/--color, not both")
        fitter = FITTERS[args.method](**options)
        if rig is None and getattr(fitter, "needs_rig", False):
            raise RigkitError(
                f"method '{args.method}' needs --rig (make one with 'rigkit calibrate')"
            )
        from .fit_bag import run_bag

        if args.method == "auto" and rig is None:
            rig = full_rig = _self_calibrate(args, fitter, None)
        return run_bag(args, fitter, rig, full_rig)
    if not args.depth:
        raise RigkitError("--depth is required (or give a RealSense recording with --bag)")
    inputs = {
        "image": io.list_files(args.image, io.images.IMAGE_EXTS),
        "depth": io.list_files(args.depth, io.depth.DEPTH_EXTS),
    }
    if args.color:
        inputs["color"] = io.list_files(args.color, io.images.IMAGE_EXTS)
    fitter = FITTERS[args.method](**options)
    if rig is None and getattr(fitter, "needs_rig", False):
        raise RigkitError(f"method '{args.method}' needs --rig (make one with 'rigkit calibrate')")
    if "color" not in inputs and getattr(fitter, "needs_color", False):
        raise RigkitError(f"method '{args.method}' needs --color, the RealSense colour image")
    frames = io.pair_by_stem(inputs)
    if args.method == "auto" and rig is None:
        rig = _self_calibrate(args, fitter, frames)
    many = len(frames) > 1
    written = []
    for fr in progress(frames, desc=f"fit {args.method}"):
        mono = io.read_image(fr["image"])
        depth = limit_depth(io.read_depth(fr["depth"], scale=args.depth_scale), args.max_depth)
        color = io.read_image(fr["color"]) if "color" in fr else None
        check_frame(mono, color, depth, rig, fr)
        written.append(_fit_one(args, fitter, rig, fr["image"].stem, many, mono, color, depth))
    record = {
        "method": args.method,
        "conf": _plain(fitter.conf),
        "rig": args.rig,
        "depth_scale": args.depth_scale,
        "max_depth_m": args.max_depth,
        "frames": len(frames),
        **_rig_source(fitter),
    }
    conf_path = _write_record(written, many, record)
    print(
        f"wrote {len(written)} depth map(s) ({written[0] if not many else written[0].parent}); "
        f"configuration in {conf_path}"
    )
    return 0


def _self_calibrate(args, fitter, frames):
    """``fit --method auto`` without --rig: self-calibrate from the first ``frames`` option
    frames (folders: ``frames`` the paired files; None: the --bag recording). Returns the rig."""
    import logging

    from .. import io
    from ..errors import RigkitError
    from ..io.realsense_frames import limit_depth
    from ._common import progress
    from .selfcal import bag_frames, load_intrinsics

    known = load_intrinsics(args.intrinsics)
    n = int(fitter.conf["frames"])
    if n < 1:
        raise RigkitError("--set frames=N needs N >= 1")
    if frames is None:
        calib, factory = bag_frames(args.image, args.bag, n, args.max_skew, args.max_depth)
    else:
        if not all("color" in fr for fr in frames):
            raise RigkitError("method 'auto' needs --color, the RealSense colour image")
        calib, factory = [], None
        for fr in progress(frames[:n], desc="read frames for selfcal"):
            calib.append(
                (
                    io.read_image(fr["image"]),
                    io.read_image(fr["color"]),
                    limit_depth(io.read_depth(fr["depth"], scale=args.depth_scale), args.max_depth),
                )
            )
    rs_cam = known.get("realsense") or factory
    if rs_cam is None:
        raise RigkitError(
            "method 'auto' without --rig needs the RealSense intrinsics: --intrinsics "
            "realsense=FILE (a one-camera rig file, e.g. from 'rigkit realsense-info') or --bag"
        )
    for _, color, depth in calib:
        if color.shape[:2] != depth.shape or depth.shape[1::-1] != rs_cam.size:
            raise RigkitError(
                f"the RealSense frames are {depth.shape[1]}x{depth.shape[0]} (colour "
                f"{color.shape[1]}x{color.shape[0]}) but the RealSense intrinsics are for "
                f"{rs_cam.width}x{rs_cam.height}"
            )
    cal = fitter.calibrate(calib, rs_cam, known.get("mono"))
    s = cal.sigma
    logging.getLogger("rigkit.fit").info(
        "auto: self-calibrated from %d frame(s): RMS %.2f px, 1-sigma rotation %.3f deg, "
        "translation %.2f mm, fx %.2f%%",
        cal.n_frames,
        cal.rms_px,
        s["rotation_deg"],
        s["translation_mm"],
        s["fx_pct"],
    )
    return cal.rig


def _rig_source(fitter) -> dict:
    """For the record of ``auto``: where its rig came from (a self-calibration's summary)."""
    cal = getattr(fitter, "calibration", None)
    if getattr(fitter, "name", "") != "auto":
        return {}
    if cal is None:
        return {"rig_source": "rig file"}
    return {"rig_source": _plain(cal.summary()), "selfcal_rig": cal.rig.to_dict()}


def _fit_one(args, fitter, rig, stem, many, mono, color, depth, submit=None):
    """Fit one frame and write its depth (and support / preview when asked); returns the path.

    submit(fn, *args) runs the writes (default: at once); ``--bag`` hands them to a thread.
    """
    import logging

    import numpy as np

    from .. import io, viz
    from ..rig import Rig
    from ._common import output_path

    submit = submit or (lambda fn, *a: fn(*a))
    result = fitter.fit(mono, color, depth, rig)
    out = output_path(args.out, stem, many, ".png")
    # the map lies on the mono camera's pixels: record that camera beside it for 'rigkit eval'
    camera = None if rig is None else Rig({args.mono: rig["mono"]})
    submit(io.write_depth, out, result.depth, 0.001, camera)
    if args.out_support:
        raw = output_path(args.out_support, stem, many, ".png")
        submit(io.write_image, raw, result.support.astype(np.uint8))
        # the raw codes (0-4) look black in a viewer: a coloured copy with its legend beside
        submit(io.write_image, raw.with_suffix(".color.png"), viz.support_picture(result.support))
    if args.preview:
        submit(
            io.write_image,
            output_path(args.preview, stem, many, ".png"),
            fitter.preview(result, mono, color, depth),
        )
    known = np.isfinite(result.depth)
    logging.getLogger("rigkit.fit").debug(
        "%s: %.1f%% of pixels have depth", stem, 100 * known.mean()
    )
    return out


def _write_record(written, many, record):
    """Save the resolved configuration beside the outputs; returns its path."""
    import yaml

    from .. import io
    from ..errors import RigkitError

    if not written:
        raise RigkitError("no frame was fitted")
    conf_path = (
        written[0].with_suffix(".conf.yaml")
        if not many
        else written[0].parent / "rigkit-fit.conf.yaml"
    )
    io.atomic_write_text(conf_path, yaml.safe_dump(record, sort_keys=False))
    return conf_path


def check_frame(mono, color, depth, rig, names) -> None:
    """Refuse, in one sentence, a frame whose depth holds no valid pixel or whose sizes
    disagree with each other or with the rig."""
    import numpy as np

    from ..errors import RigkitError

    if not np.isfinite(depth).any():
        raise RigkitError(
            f"{names['depth'].name} holds no valid depth (every pixel is 0 or unknown); check "
            "that it is the depth image, its --depth-scale, and that the RealSense emitter was on"
        )

    if color is not None and color.shape[:2] != depth.shape[:2]:
        raise RigkitError(
            f"{names['depth'].name} is {depth.shape[1]}x{depth.shape[0]} but the colour image "
            f"{names['color'].name} is {color.shape[1]}x{color.shape[0]}; the depth must be "
            "aligned to the RealSense colour image"
        )
    if rig is None:
        return
    for key, img, cam in (("depth", depth, "realsense"), ("image", mono, "mono")):
        w, h = rig[cam].size
        if img.shape[:2] != (h, w):
            raise RigkitError(
                f"{names[key].name} is {img.shape[1]}x{img.shape[0]} but the rig's {cam} camera is "
                f"{w}x{h}; give images at the calibrated resolution"
            )


def _plain(conf: dict) -> dict:
    """The configuration with numpy values turned into plain Python, for YAML."""
    import numpy as np

    def conv(v):
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, np.generic):
            return v.item()
        if isinstance(v, np.ndarray):
            return v.tolist()
        return v

    return conv(conf)
