"""`rigkit selfcal`: a calibrated rig file from ordinary mono + RealSense frames, no board."""

from __future__ import annotations

import argparse

from ._common import add_depth_scale, add_max_depth  # stdlib only: keeps --help fast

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
    from ..pipeline import read_frames, recording_frames
    from ..pipeline.outputs import check_single_outputs
    from ._common import parse_sets, progress

    if args.max_frames < 1:
        raise RigkitError("--max-frames must be at least 1")
    # found now, not after the self-calibration
    check_single_outputs(
        {"--out": args.out, "--report": args.report},
        {"--rig": [args.rig], "--intrinsics": [i.partition("=")[2] for i in args.intrinsics or []]},
    )
    known = load_intrinsics(args.intrinsics)
    start = load_start(args.rig)
    if args.bag:
        if args.color or args.depth:
            raise RigkitError("give either --bag or --color/--depth, not both")
        frames, factory = recording_frames(
            args.image, args.bag, args.max_frames, args.max_skew, args.max_depth
        )
    else:
        if not (args.color and args.depth):
            raise RigkitError("selfcal needs --color and --depth (or a recording with --bag)")
        frames = read_frames(
            args.image,
            args.color,
            args.depth,
            args.max_frames,
            args.depth_scale,
            args.max_depth,
            progress,
        )
        factory = None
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
    from ..errors import RigkitError, given_by
    from ..rig import Rig

    out = {}
    for item in items or []:
        name, sep, path = item.partition("=")
        if not sep or name not in ("mono", "realsense"):
            raise RigkitError(f"--intrinsics expects mono=FILE or realsense=FILE, got {item!r}")
        with given_by(f"--intrinsics {name}"):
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
    from ..errors import RigkitError, given_by
    from ..rig import Rig

    with given_by("--rig"):
        rig = Rig.load(path)
    if not {"mono", "realsense"} <= set(rig.cameras):
        raise RigkitError(f"--rig {path} needs cameras named mono and realsense")
    return rig.pair()
