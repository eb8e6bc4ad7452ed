"""`rigkit selfcal`: a calibrated rig file from ordinary mono + RealSense frames, no board."""

from __future__ import annotations

import argparse

from ._common import MAX_DEPTH_M, add_depth_scale, add_max_depth  # stdlib only: keeps --help fast

DESCRIPTION = """\
Self-calibrate a mono + RealSense rig from the frames themselves: features matched between the
mono image and the RealSense colour image, with the RealSense depth at each match, pooled over
all frames. Writes a rig file (docs/formats.md) that 'rigkit fit --method reproject' reads.

The RealSense intrinsics come from --intrinsics realsense=FILE, the --rig file, or the --bag
recording's factory calibration. The mono intrinsics are solved for (fx, fy, cx, cy, k1, k2,
and p1, p2, k3 where the frames support them) unless --intrinsics mono=FILE or --rig gives them.
An intrinsics FILE is a one-camera rig file (or an OpenCV camera file).

With --rig, the calibrated rig is the starting point, and the report says how far the mount
has moved since (rotation and translation, with their uncertainty) and whether that is more
than the noise.

Frames need texture and a variety of depth (near and far things); several frames from
different places do better than one. docs/selfcal.md has the method and its refusals.

example:
  rigkit selfcal --image frames/mono --color frames/color --depth frames/depth \\
                 --intrinsics realsense=rs.yaml --out rig.yaml --report selfcal.json
  rigkit selfcal --image capture/mono --bag rec.db3 --rig rig.yaml --out rig_now.yaml
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--image", required=True, metavar="MONO", help="mono image or folder of them")
    p.add_argument("--color", metavar="RS", help="RealSense colour image or folder")
    p.add_argument("--depth", metavar="RS", help="RealSense depth aligned to colour, or folder")
    p.add_argument(
        "--bag",
        metavar="REC",
        help="RealSense recording (.db3 or .bag) instead of --color/--depth; mono frames pair "
        "with its frames by timestamp (timestamps.csv or times as file names)",
    )
    p.add_argument(
        "--intrinsics",
        action="append",
        metavar="NAME=FILE",
        help="known intrinsics of camera NAME (mono or realsense) from a one-camera rig file "
        "(repeatable)",
    )
    p.add_argument("--rig", metavar="YAML", help="calibrated rig to start from and check drift")
    p.add_argument("--out", required=True, metavar="YAML", help="rig file to write")
    p.add_argument("--report", metavar="JSON", help="also write the report as JSON")
    p.add_argument(
        "--max-frames",
        type=int,
        default=30,
        metavar="N",
        help="use at most the first N frames (default 30)",
    )
    p.add_argument(
        "--max-skew",
        type=float,
        default=50.0,
        metavar="MS",
        help="with --bag: skip mono frames farther than this from every recorded frame (50 ms)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a self-calibration option (rigkit.calib.selfcal.DEFAULTS)",
    )
    add_depth_scale(p)
    add_max_depth(p)


def run(args) -> int:
    import json

    from .. import io
    from ..calib.selfcal import self_calibrate
    from ..errors import RigkitError
    from ._common import parse_sets

    if args.max_frames < 1:
        raise RigkitError("--max-frames must be at least 1")
    known = load_intrinsics(args.intrinsics)
    start = load_start(args.rig)
    if args.bag:
        if args.color or args.depth:
            raise RigkitError("give either --bag or --color/--depth, not both")
        frames, factory = bag_frames(
            args.image, args.bag, args.max_frames, args.max_skew, args.max_depth
        )
    else:
        if not (args.color and args.depth):
            raise RigkitError("selfcal needs --color and --depth (or a recording with --bag)")
        frames, factory = folder_frames(args), None
    rs_cam = known.get("realsense") or (start["realsense"] if start else None) or factory
    if rs_cam is None:
        raise RigkitError(
            "the RealSense intrinsics are needed: give --intrinsics realsense=FILE (a one-camera "
            "rig file, e.g. from 'rigkit realsense-info'), --rig, or a recording with --bag"
        )
    mono_size = frames[0][0].shape[1::-1]
    res = self_calibrate(frames, rs_cam, mono_size, known.get("mono"), start, parse_sets(args.set))
    report = {
        "rig": str(args.out),
        "realsense_intrinsics": "--intrinsics"
        if "realsense" in known
        else ("--rig" if start else "recording factory calibration"),
        "start_rig": args.rig,
        **res.rig.extra["selfcal"],
    }
    res.rig.save(args.out)
    if args.report:
        io.atomic_write_text(args.report, json.dumps(report, indent=1) + "\n")
    print(describe(res, args.out))
    return 0


def describe(res, out) -> str:
    """Two or three lines for the terminal: what was written and how sure it is."""
    s = res.sigma
    base = res.rig.baseline("mono", "realsense") * 1000
    lines = [
        f"wrote {out}: RealSense {base:.1f} mm from the mono camera ({res.mode} mono "
        f"intrinsics), RMS {res.rms_px:.2f} px over {res.n_points} points in {res.n_frames} "
        "frame(s)",
        f"  1-sigma: rotation {s['rotation_deg']:.3f} deg, translation {s['translation_mm']:.2f} "
        f"mm, fx {s['fx_pct']:.2f}%, a point 3 m away {s['px_at_3m']:.2f} px",
    ]
    if res.fixed:
        lines.append("  held fixed: " + ", ".join(f"{k} ({v})" for k, v in res.fixed.items()))
    if res.drift is not None:
        d = res.drift
        verdict = "the mount has MOVED" if d["moved"] else "no drift beyond the noise"
        lines.append(
            f"  drift since --rig: {d['rotation_deg']:.3f} deg (sigma "
            f"{d['rotation_sigma_deg']:.3f}), {d['translation_mm']:.2f} mm (sigma "
            f"{d['translation_sigma_mm']:.2f}): {verdict}"
        )
    return "\n".join(lines)


def load_intrinsics(items) -> dict:
    """``--intrinsics NAME=FILE`` -> {name: Camera}; each FILE a one-camera rig file."""
    from ..errors import RigkitError
    from ..rig import Rig

    out = {}
    for item in items or []:
        name, sep, path = item.partition("=")
        if not sep or name not in ("mono", "realsense"):
            raise RigkitError(f"--intrinsics expects mono=FILE or realsense=FILE, got {item!r}")
        rig = Rig.load(path)
        if len(rig.cameras) != 1 and name not in rig.cameras:
            raise RigkitError(
                f"{path} holds {len(rig.cameras)} cameras ({', '.join(rig.cameras)}) and none is "
                f"named {name}; --intrinsics wants a one-camera rig file"
            )
        out[name] = rig[name] if name in rig.cameras else next(iter(rig.cameras.values()))
    return out


def load_start(path):
    """The --rig start rig, checked to have cameras mono and realsense."""
    if not path:
        return None
    from ..errors import RigkitError
    from ..rig import Rig

    rig = Rig.load(path)
    if not {"mono", "realsense"} <= set(rig.cameras):
        raise RigkitError(f"--rig {path} needs cameras named mono and realsense")
    return rig.pair()


def folder_frames(args) -> list:
    """(mono, colour, depth) per frame from --image/--color/--depth, one of each per frame."""
    from .. import io
    from ..errors import RigkitError
    from ..io.realsense_frames import limit_depth
    from ._common import progress

    files = {
        "image": io.list_files(args.image, io.images.IMAGE_EXTS),
        "color": io.list_files(args.color, io.images.IMAGE_EXTS),
        "depth": io.list_files(args.depth, io.depth.DEPTH_EXTS),
    }
    counts = {k: len(v) for k, v in files.items()}
    if len(set(counts.values())) > 1:
        raise RigkitError(
            f"the frame counts differ ({counts['image']} mono images, {counts['color']} colour "
            f"images, {counts['depth']} depth maps): selfcal needs one of each per frame"
        )
    pairs = io.pair_by_stem(files)
    if len(pairs) < counts["image"]:
        raise RigkitError(
            f"only {len(pairs)} of {counts['image']} frames pair by file name between --image, "
            "--color and --depth; give each frame's three files the same stem"
        )
    frames = []
    for fr in progress(pairs[: args.max_frames], desc="read frames"):
        mono = io.read_image(fr["image"])
        color = io.read_image(fr["color"])
        depth = limit_depth(io.read_depth(fr["depth"], scale=args.depth_scale), args.max_depth)
        if color.shape[:2] != depth.shape:
            raise RigkitError(
                f"{fr['depth'].name} is {depth.shape[1]}x{depth.shape[0]} but {fr['color'].name} "
                f"is {color.shape[1]}x{color.shape[0]}; the depth must be aligned to colour"
            )
        if frames and mono.shape != frames[0][0].shape:
            raise RigkitError(f"{fr['image'].name} differs in size from the first mono image")
        frames.append((mono, color, depth))
    return frames


def bag_frames(image, bag, max_frames: int, max_skew: float, max_depth: float = MAX_DEPTH_M):
    """(frames, factory RealSense colour camera) from mono images paired with a recording."""
    import numpy as np

    from .. import io
    from ..errors import RigkitError
    from ..fit.align import depth_aligner
    from ..io.realsense import open_recording
    from ..io.realsense_frames import assign_nearest, read_timestamps

    monos = io.list_files(image, io.images.IMAGE_EXTS)
    times = read_timestamps(monos, image)
    if times is None and len(monos) > 1:
        raise RigkitError(
            f"the mono images in {image} carry no timestamps: add timestamps.csv (columns "
            "file,timestamp_ms, as 'rigkit capture' writes) or name them by their time in ms"
        )
    frames = []
    with open_recording(bag) as rec:
        try:
            factory = rec.rig()["realsense"]
        except RigkitError:  # no colour stream, or its calibration is missing
            factory = None
        it = rec.frames(align="auto", max_depth=max_depth, aligner=depth_aligner())
        try:
            if times is None:
                first = next(it, None)
                pairs = [] if first is None else [(0, first, 0.0)]
                order = [0]
            else:
                order = sorted(range(len(monos)), key=lambda i: times[i])
                pairs = assign_nearest(
                    [times[i] for i in order], it, lambda f: f.timestamp, max_skew
                )
            for k, fr, _ in pairs:
                if not np.isfinite(fr.depth).any():
                    continue  # a RealSense's first frames can be empty
                frames.append((io.read_image(monos[order[k]]), fr.color, fr.depth))
                if len(frames) >= max_frames:
                    break
        finally:
            it.close()
    if not frames:
        raise RigkitError(
            f"no mono frame of {image} paired with a frame of {bag} that has depth (within "
            f"{max_skew:g} ms)"
        )
    return frames, factory
