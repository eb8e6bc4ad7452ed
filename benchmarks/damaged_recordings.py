"""Issue 14, case 11: how damaged recordings are reported, over many random damages.

usage: nice -n 10 .venv/bin/python benchmarks/damaged_recordings.py [--seeds 25] [--flips 200]
       [--size 320x240] [--frames 10] [--work DIR]

A librealsense .db3 of ``--frames`` frames of the synthetic scene (``rs.recorder`` through
``rigkit.io.realsense_record.write_bag``, colour and depth of ``--size``) gets ``--flips``
random bytes inverted, once per seed. ``rigkit fit --method reproject --bag`` and ``rigkit
realsense-info --bag`` run on each copy (in this process, through ``rigkit.cli.main``), and
each outcome is sorted by its message: "corrupt" (SQLite's structure or topic check, before
playing), "played short" (the playback count against the file's: frames that do not decode),
"cannot open" (pyrealsense2 refuses the file), "timestamps" (the old pairing message: damage
blamed on time), "exit 0" (no error at all), or "other". Prints one line per seed and the
totals; then times ``RecordingBase.verify()`` (what realsense-info adds: one playback of every
frame) on the clean file. Exit 1 when a damaged file exits 0 or is blamed on timestamps.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rigkit import cli  # noqa: E402
from rigkit import synthetic as syn  # noqa: E402
from rigkit.io import write_image  # noqa: E402
from rigkit.io.realsense_record import write_bag  # noqa: E402


def _outcome(argv) -> tuple[str, str]:
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        rc = cli.main([str(a) for a in argv])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    msg = lines[-1] if lines else ""
    if rc == 0:
        return "exit 0", msg
    for key, kind in (("is corrupt", "corrupt"), (" played ", "played short"),
                      ("cannot open", "cannot open"), ("cannot be read", "cannot open"),
                      ("had no recorded", "timestamps")):  # fmt: skip
        if key in msg:
            return kind, msg
    return "other", msg


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=25)
    ap.add_argument("--flips", type=int, default=200)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--frames", type=int, default=10)
    ap.add_argument("--work", type=Path, default=None)
    args = ap.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    work = args.work or Path(tempfile.mkdtemp(prefix="rigkit-damaged-"))
    work.mkdir(parents=True, exist_ok=True)
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(w, h))
    scene = syn.default_scene()
    mono, _ = syn.render(scene, rig["mono"])
    T = rig.pose("realsense")
    color, depth = syn.render(scene, rig["realsense"], T[:3, :3], T[:3, 3])
    frames = [{"color": color, "depth": depth, "timestamp": 1000.0 + 100 * i}
              for i in range(args.frames)]  # fmt: skip
    clean = write_bag(work / "clean.db3", frames, rig["realsense"], rig["realsense"], fps=10)
    rig.pair().save(work / "rig.yaml")
    (work / "m").mkdir(exist_ok=True)
    for i in range(args.frames):
        write_image(work / "m" / f"{1000 + 100 * i + 3}.png", mono)
    data = clean.read_bytes()
    print(f"{clean.name}: {len(data)} bytes, {args.frames} frames of {w}x{h}; "
          f"{args.flips} flipped bytes per seed")  # fmt: skip
    totals: dict[str, Counter] = {"fit": Counter(), "realsense-info": Counter()}
    bad = 0
    for seed in range(args.seeds):
        rng = np.random.default_rng(seed)
        b = bytearray(data)
        for off in rng.integers(0, len(b), args.flips):
            b[off] ^= 0xFF
        path = work / f"seed{seed}.db3"
        path.write_bytes(bytes(b))
        fit = _outcome(["fit", "--method", "reproject", "--rig", work / "rig.yaml", "--image",
                        work / "m", "--bag", path, "--out", work / f"o{seed}"])  # fmt: skip
        info = _outcome(["realsense-info", "--bag", path, "--out", work / f"r{seed}.yaml"])
        totals["fit"][fit[0]] += 1
        totals["realsense-info"][info[0]] += 1
        bad += sum(k in ("exit 0", "timestamps") for k in (fit[0], info[0]))
        print(f"seed {seed:3d}: fit {fit[0]:<13} realsense-info {info[0]:<13} {fit[1][:110]}")
        path.unlink()
    for cmd, c in totals.items():
        print(f"{cmd}: " + ", ".join(f"{k} {n}" for k, n in sorted(c.items())))
    from rigkit.io.realsense import open_recording

    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        with open_recording(clean) as rec:
            short = rec.verify()
        times.append(time.perf_counter() - t0)
    print(f"verify() on the clean file: median {np.median(times):.2f} s for {args.frames} "
          f"frames ({short or 'every frame played'}); load {os.getloadavg()[0]:.1f}")  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
