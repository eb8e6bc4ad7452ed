"""Issue 14, cases 6-8, through ``rigkit.cli.main``: a blank pair is a failed frame, never an
all-zero output with exit 0; ``--on-error skip`` goes on past a corrupt or all-zero frame and
exits 3; after a SIGKILL, ``--resume`` redoes only what is missing and leaves no temporary."""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from rigkit import cli
from rigkit import synthetic as syn
from rigkit.io import write_depth, write_image

TEMP = ".rigkit-"  # the mark of rigkit's temporary files (rigkit/_atomic.py)


@functools.cache
def _scene():
    return syn.example_frame()[:4]  # rig (mono 160x120, RealSense 80x60), mono, colour, depth


def _batch(d: Path, n: int) -> list[str]:
    """n frames of mono / colour / depth files under d; the argv of a reproject fit of them."""
    rig, mono, color, depth = _scene()
    rig.save(d / "rig.yaml")
    for f in ("m", "c", "d"):
        (d / f).mkdir(exist_ok=True)
    for i in range(n):
        write_image(d / "m" / f"f{i:02d}.png", mono)
        write_image(d / "c" / f"f{i:02d}.png", color)
        write_depth(d / "d" / f"f{i:02d}.png", depth)
    return ["fit", "--method", "reproject", "--rig", str(d / "rig.yaml"), "--image",
            str(d / "m"), "--depth", str(d / "d")]  # fmt: skip


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _temporaries(*folders: Path) -> list[Path]:
    return [p for f in folders for p in f.iterdir() if TEMP in p.name]


def test_case6_a_blank_pair_fails_the_frame_and_leaves_the_old_output(tmp_path, capsys):
    """feature on a blank pair used to warn, overwrite the old depth with zeros and exit 0."""
    # a RealSense of the mono camera's size: enough texture for feature's matches at 160x120
    rig, mono, color, depth, _ = syn.example_frame((160, 120), (160, 120))
    write_image(tmp_path / "m.png", mono)
    write_image(tmp_path / "c.png", color)
    write_depth(tmp_path / "d.png", depth)
    write_image(tmp_path / "blank_m.png", np.full_like(mono, 128))
    write_image(tmp_path / "blank_c.png", np.full_like(color, 128))
    out = tmp_path / "out.png"
    base = ["fit", "--method", "feature", "--depth", str(tmp_path / "d.png"), "--out", str(out)]
    assert (
        cli.main([*base, "--image", str(tmp_path / "m.png"), "--color", str(tmp_path / "c.png")])
        == 0
    )
    before = out.read_bytes()
    blank = [
        *base,
        "--image",
        str(tmp_path / "blank_m.png"),
        "--color",
        str(tmp_path / "blank_c.png"),
    ]
    capsys.readouterr()
    assert cli.main(blank) == 2
    err = capsys.readouterr().err
    assert "found no depth for blank_m.png" in err and "blank or textureless" in err
    assert out.read_bytes() == before  # the previous output is left as it was
    assert cli.main([*blank, "--on-error", "skip"]) == 3
    assert out.read_bytes() == before and not _temporaries(tmp_path)
    (row,) = _rows(tmp_path / "out.manifest.jsonl")
    assert row["status"] == "failed" and "usable feature matches" in row["reason"]


def test_case6_a_blank_stereo_pair_fails_the_frame(tmp_path, capsys):
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(160, 120), angle_deg=0.0)
    rig.save(tmp_path / "rig.yaml")
    scene = syn.default_scene()
    left, _ = syn.render(scene, rig["mono"])
    right, _ = syn.render(scene, rig["realsense"], *rig.poses["realsense"])
    for folder, (a, b) in {"l": (left, left * 0 + 90), "r": (right, right * 0 + 90)}.items():
        (tmp_path / folder).mkdir()
        write_image(tmp_path / folder / "p0.png", a)
        write_image(tmp_path / folder / "p1.png", b)  # p1: a blank pair
    argv = ["stereo", "--rig", str(tmp_path / "rig.yaml"), "--left-camera", "mono",
            "--right-camera", "realsense", "--left", str(tmp_path / "l"), "--right",
            str(tmp_path / "r"), "--out-depth", str(tmp_path / "z"),
            "--preset", "fast"]  # fmt: skip
    assert cli.main(argv) == 2
    assert "no valid disparity between p1.png and p1.png" in capsys.readouterr().err
    assert not (tmp_path / "z" / "p1.png").exists() and (tmp_path / "z" / "p0.png").exists()
    assert cli.main([*argv, "--on-error", "skip"]) == 3
    rows = {r["frame"]: r for r in _rows(tmp_path / "z" / "manifest.jsonl")}
    assert rows["p0"]["status"] == "ok" and rows["p0"]["coverage"] > 0.3
    assert rows["p1"]["status"] == "failed" and not (tmp_path / "z" / "p1.png").exists()


def test_case7_skip_goes_on_past_a_corrupt_and_an_all_zero_frame_and_exits_3(tmp_path, capsys):
    """One corrupt frame used to stop a 10-frame batch at frame 5, with no keep-going option."""
    argv = _batch(tmp_path, 10)
    cut = tmp_path / "d" / "f04.png"
    cut.write_bytes(cut.read_bytes()[:300])
    write_depth(tmp_path / "d" / "f07.png", np.full(_scene()[3].shape, np.nan, np.float32))
    out = tmp_path / "o"
    assert cli.main([*argv, "--out", str(out), "--on-error", "skip"]) == 3
    err = capsys.readouterr().err
    assert "2 frame(s) failed and were skipped: f04, f07" in err
    rows = _rows(out / "manifest.jsonl")
    reasons = {r["frame"]: r["reason"] for r in rows}
    assert "f04.png is cut short" in reasons["f04"]
    assert "f07.png holds no valid depth" in reasons["f07"]
    assert [r["frame"] for r in rows] == [f"f{i:02d}" for i in range(10)]
    failed = {r["frame"] for r in rows if r["status"] == "failed"}
    assert failed == {"f04", "f07"}
    for i in range(10):
        assert (out / f"f{i:02d}.png").exists() == (f"f{i:02d}" not in failed)
    # the default, stop: the first failure ends the batch with exit 2; the manifest keeps the
    # frames done before it
    assert cli.main([*argv, "--out", str(tmp_path / "s")]) == 2
    rows = _rows(tmp_path / "s" / "manifest.jsonl")
    assert [(r["frame"], r["status"]) for r in rows][-2:] == [("f03", "ok"), ("f04", "failed")]
    assert len(rows) == 5 and not (tmp_path / "s" / "f05.png").exists()


def test_case8_sigkill_then_resume_redoes_only_the_rest_and_leaves_no_temporary(tmp_path):
    """A rerun after SIGKILL redid every frame and a hidden temporary file stayed behind."""
    n = 150
    argv = _batch(tmp_path, n)
    clean, out = tmp_path / "clean", tmp_path / "o"
    assert cli.main([*argv, "--out", str(clean)]) == 0
    # another program's dot-file and a temporary of a live process (this one) must stay
    other = out / ".f00.partial.png"
    live = out / f".f01{TEMP}{_host()}-{os.getpid()}-abcd.png"
    out.mkdir()
    other.write_bytes(b"theirs")
    live.write_bytes(b"live")
    env = {**os.environ, "PYTHONPATH": str(Path(cli.__file__).parents[1])}
    cmd = [sys.executable, "-m", "rigkit", *argv, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = out / "manifest.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if manifest.is_file() and manifest.read_text().count("\n") >= n // 3:
            break
        time.sleep(0.005)
    assert proc.poll() is None, "the run ended before it could be killed: give it more frames"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = manifest.read_text().count("\n")
    assert 0 < done < n
    # what a kill between a write and its rename leaves: a temporary of a dead process
    dead = out / f".f99{TEMP}{_host()}-{proc.pid}-wxyz.png"
    dead.write_bytes(b"half")
    assert cli.main([*argv, "--out", str(out), "--resume"]) == 0
    assert not dead.exists()
    assert other.read_bytes() == b"theirs" and live.read_bytes() == b"live"
    live.unlink()
    assert not _temporaries(out)
    rows = _rows(manifest)
    assert {r["frame"] for r in rows} == {f"f{i:02d}" for i in range(n)}
    assert all(r["status"] == "ok" for r in rows)
    assert len(rows) == n  # resumed frames are not redone, so each frame has one row
    for i in range(n):
        name = f"f{i:02d}.png"
        assert (out / name).read_bytes() == (clean / name).read_bytes(), name


def _host() -> str:
    from rigkit._atomic import _HOST

    return _HOST
