"""Start-up: wall time of a whole single-frame `rigkit fit` process at the demo's size.

What a user waits for when fitting one frame is mostly start-up (imports, numba loading its
cache), not the fit itself (about 10 ms for reproject). This runs, as separate processes and
interleaved so that load on the machine hits every command alike:

- the floor (the peer): ``python -c "import numpy, cv2"``, what any OpenCV program pays;
- ``rigkit --help``;
- ``rigkit fit --method reproject`` (741x497 mono, 370x248 RealSense depth, the demo's frame);
- ``rigkit fit --method feature`` (the default preset, robust), same frame.

Each command runs once untimed first ("warm": numba's cache written, files in the page cache),
then ``--runs`` times. Prints the median, min and max wall time of each, its ratio to the
floor, and whether the targets of issue 17 are met (reproject < 1.0 s, feature < 1.5 s),
as a markdown table for docs/startup.md.

usage: .venv/bin/python benchmarks/startup.py [--runs 12] [--baseline DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rigkit import io
from rigkit.compare import realsense_view
from rigkit.datasets import bundled_scene

TARGETS = {"fit reproject": 1.0, "fit feature": 1.5}


def write_frame(d: Path) -> None:
    frame = realsense_view(bundled_scene(), scale=0.5, degrade=True, seed=0)
    frame.rig.save(d / "rig.yaml")
    io.write_image(d / "mono.png", frame.mono)
    io.write_image(d / "rs_color.png", frame.rs_color)
    io.write_depth(d / "rs_depth.png", frame.rs_depth)


def commands(d: Path) -> dict[str, list[str]]:
    exe = Path(sys.executable).parent / "rigkit"
    rigkit = [str(exe)] if exe.exists() else [sys.executable, "-m", "rigkit"]
    frame = ["--image", str(d / "mono.png"), "--depth", str(d / "rs_depth.png")]
    return {
        "floor: python -c 'import numpy, cv2'": [sys.executable, "-c", "import numpy, cv2"],
        "rigkit --help": [*rigkit, "--help"],
        "fit reproject": [*rigkit, "fit", "--method", "reproject", "--rig", str(d / "rig.yaml")]
        + [*frame, "--out", str(d / "out_reproject.png")],
        "fit feature": [*rigkit, "fit", "--method", "feature", "--color", str(d / "rs_color.png")]
        + [*frame, "--out", str(d / "out_feature.png")],
    }


def wall(cmd: list[str], env: dict | None = None) -> tuple[float, float]:
    """(wall seconds, CPU seconds: user + system of the process and its threads)."""
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env)
    dt = time.perf_counter() - t0
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{r.stderr}")
    return dt, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="timed runs per command (default 12)")
    ap.add_argument(
        "--baseline",
        type=Path,
        help="also run `fit reproject` with another rigkit (a folder holding a `rigkit` "
        "package, e.g. `git archive COMMIT rigkit | tar -x -C DIR`) first on PYTHONPATH, "
        "interleaved with the others",
    )
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        write_frame(d)
        cmds = {name: (cmd, None) for name, cmd in commands(d).items()}
        if args.baseline is not None:
            env = {**os.environ, "PYTHONPATH": str(args.baseline.resolve())}
            cmds["fit reproject (baseline)"] = (cmds["fit reproject"][0], env)
        for cmd, env in cmds.values():  # warm: numba cache written, files read once
            wall(cmd, env)
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in cmds}
        for _ in range(args.runs):  # interleaved: machine load hits every command alike
            for name, (cmd, env) in cmds.items():
                times[name].append(wall(cmd, env))
    floor = statistics.median(t for t, _ in next(iter(times.values())))
    print(f"{args.runs} runs each, interleaved, after one warm-up run; wall time in seconds")
    load = os.getloadavg()[0]
    print(f"(CPU: user + system seconds of the whole process; load average {load:.1f})\n")
    print("| command | median | min | max | / floor | CPU median | target |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | --- |")
    for name, runs in times.items():
        ts = [t for t, _ in runs]
        med = statistics.median(ts)
        target = TARGETS.get(name)
        verdict = (
            "" if target is None else f"< {target:.1f} s: {'met' if med < target else 'MISSED'}"
        )
        print(
            f"| `{name}` | {med:.3f} | {min(ts):.3f} | {max(ts):.3f} | {med / floor:.2f}x "
            f"| {statistics.median(c for _, c in runs):.3f} | {verdict} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
