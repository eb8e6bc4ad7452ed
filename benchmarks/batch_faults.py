"""Issue 14's batch check: 10,000 generated 160x120 frames with ``--on-error skip``, 1 % of them
bad, one SIGKILL halfway, then ``--resume``; against a clean run of the same input.

usage: nice -n 10 .venv/bin/python benchmarks/batch_faults.py [--frames 10000] [--work DIR]

Method: ``reproject`` (a rig of a 160x120 mono camera and a 160x120 RealSense, depth 16-bit
PNGs): some 6-9 ms a frame with its reads and writes on the shared machine, the fastest route here.
Every frame's depth differs (a per-frame offset), so a frame written under another's name would
show. The bad frames, one in a hundred, cycle through a depth PNG cut to 300 bytes, a mono
image that is text, and an all-zero depth.

Three ``rigkit fit`` processes: the clean run (into ``clean/``); the faulted run (into
``out/``), SIGKILLed once its manifest holds half the frames; ``--resume`` of it. While a
process runs, the manifest's rows are counted and ``/proc/PID/status`` is sampled (VmRSS, and
VmHWM, the peak so far), so RSS is known at frame 100 and at the last frame. Checks (exit 1
when any fails): each good frame's depth and camera file are byte-identical to the clean run's;
each bad frame's last manifest row is ``failed`` with a reason and it has no output; no
temporary file (``.NAME.rigkit-...``) is left; every frame has a row; the clean run's peak RSS
at the last frame is within 10 % of its peak at frame 100.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def make_frames(root: Path, n: int, every: int) -> dict[str, str]:
    """n frames under root (m/ mono images, d/ depth PNGs, rig.yaml); {stem: fault} of the bad."""
    from rigkit import synthetic as syn
    from rigkit.io import write_depth, write_image

    rig = syn.example_rig(mono_size=(160, 120), rs_size=(160, 120))
    rig.save(root / "rig.yaml")
    scene = syn.default_scene()
    mono, _ = syn.render(scene, rig["mono"])
    color, depth = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    (root / "m").mkdir()
    (root / "d").mkdir()
    faults = ("cut depth", "text mono", "all-zero depth")
    bad = {}
    for i in range(n):
        stem = f"f{i:05d}"
        write_image(root / "m" / f"{stem}.png", mono)
        write_depth(root / "d" / f"{stem}.png", depth + 0.001 * (i % 997))
        if i % every == every // 2:
            kind = faults[len(bad) % len(faults)]
            bad[stem] = kind
            if kind == "cut depth":
                p = root / "d" / f"{stem}.png"
                p.write_bytes(p.read_bytes()[:300])
            elif kind == "text mono":
                (root / "m" / f"{stem}.png").write_text("not an image\n")
            else:
                write_depth(root / "d" / f"{stem}.png", np.full_like(depth, np.nan))
    return bad


def status(pid: int) -> dict[str, int]:
    """VmRSS and VmHWM of a live process, in KiB ({} once it is gone)."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return {}
    out = {}
    for line in text.splitlines():
        key, _, val = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = int(val.split()[0])
    return out


def run(argv: list[str], manifest: Path, kill_at: int | None = None, marks=(100,)) -> dict:
    """Run ``rigkit`` with argv, counting the manifest's rows as they come; the RSS samples at
    each mark (the first sample once that many rows exist) and at the last row, the exit code,
    the rows and the seconds. kill_at: SIGKILL the process once that many rows exist."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    t0 = time.perf_counter()
    log = tempfile.TemporaryFile("w+")  # a pipe could fill and stall the child
    cmd = [sys.executable, "-m", "rigkit", *argv]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=log, text=True)
    offset = manifest.stat().st_size if manifest.is_file() else 0  # --resume appends
    rows, at, last = 0, {}, {}
    while True:
        alive = proc.poll() is None
        if manifest.is_file():
            with open(manifest, "rb") as f:
                f.seek(offset)
                chunk = f.read()
            offset += len(chunk)
            rows += chunk.count(b"\n")
        s = status(proc.pid) if alive else {}
        if s:
            last = {"rows": rows, **s}
            for m in marks:
                if rows >= m and m not in at:
                    at[m] = {"rows": rows, **s}
        if kill_at is not None and alive and rows >= kill_at:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            break
        if not alive:
            break
        time.sleep(0.01)
    log.seek(0)
    err = log.read()
    return {"rc": proc.returncode, "rows": rows, "at": at, "last": last,
            "seconds": time.perf_counter() - t0, "stderr": err[-2000:]}  # fmt: skip


def last_rows(manifest: Path) -> dict[str, dict]:
    rows = {}
    for line in manifest.read_text().splitlines():
        r = json.loads(line)
        rows[r["frame"]] = r
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10000, help="frames (default 10000)")
    ap.add_argument("--bad-every", type=int, default=100, help="one bad frame in N (default 100)")
    ap.add_argument("--work", help="folder for the frames and outputs (default: a temporary one)")
    ap.add_argument("--keep", action="store_true", help="keep the work folder")
    a = ap.parse_args()
    root = Path(a.work or tempfile.mkdtemp(prefix="rigkit-batch-faults-"))
    root.mkdir(parents=True, exist_ok=True)
    n = a.frames
    try:
        t0 = time.perf_counter()
        bad = make_frames(root, n, a.bad_every)
        print(
            f"{n} frames of 160x120 ({len(bad)} bad) generated in {time.perf_counter() - t0:.0f} s"
        )
        base = ["fit", "--method", "reproject", "--rig", str(root / "rig.yaml"), "--image",
                str(root / "m"), "--depth", str(root / "d"), "--on-error", "skip"]  # fmt: skip
        clean, out = root / "clean", root / "out"
        c = run([*base, "--out", str(clean)], clean / "manifest.jsonl", marks=(100, n))
        k = run([*base, "--out", str(out)], out / "manifest.jsonl", kill_at=n // 2)
        r = run([*base, "--out", str(out), "--resume"], out / "manifest.jsonl")
        for name, x in (("clean", c), ("killed", k), ("resumed", r)):
            fps = x["rows"] / x["seconds"]
            print(f"{name:8s} exit {x['rc']:4d}  rows {x['rows']:6d}  {x['seconds']:7.1f} s  "
                  f"{fps:6.1f} rows/s")  # fmt: skip
        checks = {}
        rows = last_rows(out / "manifest.jsonl")
        checks["exit codes: clean 3, killed -9, resumed 3"] = (c["rc"], k["rc"], r["rc"]) == (
            3, -signal.SIGKILL, 3)  # fmt: skip
        checks["the kill came halfway (rows at kill within 45-60 %)"] = (
            0.45 * n <= k["rows"] <= 0.6 * n
        )
        checks["every frame has a row"] = len(rows) == n
        bad_before = sum(1 for s in bad if int(s[1:]) < k["rows"])
        checks["--resume redid only what the kill left and the failed frames"] = (
            r["rows"] <= n - k["rows"] + bad_before + 1  # +1: a row cut by the kill
        )
        good = [f"f{i:05d}" for i in range(n) if f"f{i:05d}" not in bad]
        same = all(
            (out / f"{s}{ext}").read_bytes() == (clean / f"{s}{ext}").read_bytes()
            for s in good
            for ext in (".png", ".rig.yaml")
        )
        checks["every good frame byte-identical to the clean run"] = same and all(
            rows[s]["status"] == "ok" for s in good
        )
        checks["every bad frame named failed in the manifest, with no output"] = all(
            rows[s]["status"] == "failed" and rows[s]["reason"] and not (out / f"{s}.png").exists()
            for s in bad
        )
        temps = [p.name for p in out.iterdir() if ".rigkit-" in p.name]
        checks["no temporary file left"] = not temps
        print(f"rows written by --resume: {r['rows']} (frames the kill left: {n - k['rows']}, "
              f"plus the bad frames before it, redone as failed rows are)")  # fmt: skip
        h100, hn = c["at"].get(100, {}), c["at"].get(n) or c["last"]
        print("clean run, RSS (MiB):   frame  VmRSS  VmHWM (peak so far)")
        for label, s in (("100", h100), (str(n), hn)):
            if s:
                rss, hwm = s["VmRSS"] / 1024, s["VmHWM"] / 1024
                print(f"{label:>30} {rss:6.1f} {hwm:6.1f}  (sampled at row {s['rows']})")
        if h100 and hn:
            ratio = hn["VmHWM"] / h100["VmHWM"]
            print(f"peak RSS at frame {n} / at frame 100: {ratio:.3f}")
            checks["peak RSS flat from frame 100 to the last (within 10 %)"] = ratio <= 1.10
        for what, ok in checks.items():
            print(f"{'ok  ' if ok else 'FAIL'} {what}")
        if not all(checks.values()):
            print(c["stderr"], k["stderr"], r["stderr"], sep="\n---\n", file=sys.stderr)
        return 0 if all(checks.values()) else 1
    finally:
        if not a.keep and not a.work:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
