"""What every fault test shares: the command a user types (``rigkit.cli.main``) with stdout
and stderr captured at the file descriptors (so libpng, libjpeg, ffmpeg and librealsense lines
printed by C code are seen too), a small synthetic rig with its frames on disk, and a snapshot
of a folder to tell that nothing was written, changed or left behind."""

from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from rigkit import cli
from rigkit import synthetic as syn
from rigkit.io import write_depth, write_image

# raw lines of the C libraries that must never reach the user beside rigkit's sentence
RAW_LINES = ("libpng", "Premature end of JPEG", "Corrupt JPEG", "[ffmpeg", "Traceback")
# librealsense's C++ lines: "Error:   Received an invalid TCPROS header ..." then "at line 85 in"
RAW_STARTS = ("Error:", "at line ")


@dataclass
class Result:
    rc: int
    out: str
    err: str

    def sentence(self) -> str:
        """The error line rigkit printed (the last line on stderr)."""
        lines = [ln for ln in self.err.splitlines() if ln.strip()]
        return lines[-1] if lines else ""


@pytest.fixture
def rigkit(capfd):
    """``rigkit(*argv) -> Result``: run one command; stderr never holds a traceback or a raw
    library line, and an error is one line."""

    def run(*argv) -> Result:
        capfd.readouterr()
        rc = cli.main([str(a) for a in argv])
        out, err = capfd.readouterr()
        res = Result(rc, out, err)
        for raw in RAW_LINES:
            assert raw not in err, f"{raw!r} on stderr:\n{err}"
        for line in err.splitlines():
            assert not line.lstrip().startswith(RAW_STARTS), f"a raw line on stderr:\n{err}"
        if rc == 2:  # refused: one sentence (3, frames skipped, names each in its line)
            errors = [ln for ln in err.splitlines() if "error:" in ln]
            assert len(errors) == 1, err
        return res

    return run


def _snapshot(root) -> dict[str, str]:
    root = Path(root)
    return {
        str(p.relative_to(root)): hashlib.sha1(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def snapshot():
    """``snapshot(folder) -> {relative path: sha1}`` of every file under it, hidden ones
    (temporary files) included: equal snapshots before and after a refused command mean it
    wrote, changed and left behind nothing."""
    return _snapshot


@pytest.fixture
def unchanged_but_manifest():
    """``unchanged_but_manifest(folder, before) -> rows``: a refused command left every file as
    ``before`` (a snapshot) said, but for the batch's manifest (``manifest.jsonl`` /
    ``NAME.manifest.jsonl``) where a frame failed while the batch ran: its last row (this
    run's) is returned, and names the frame as failed with rigkit's sentence as the reason.
    A refusal before the work writes no manifest and returns []."""

    def check(root, before) -> list[dict]:
        root = Path(root)
        after = _snapshot(root)
        added = [k for k in after if k.endswith("manifest.jsonl") and after[k] != before.get(k)]
        assert {k: v for k, v in after.items() if k not in added} == {
            k: v for k, v in before.items() if k not in added
        }
        rows = [
            json.loads(line)
            for name in added
            for line in (root / name).read_text().splitlines()[-1:]  # this run's row
            if line.strip()
        ]
        assert all(r["status"] == "failed" and r["reason"] for r in rows), rows
        return rows

    return check


@functools.cache
def _rendered():
    """A small rig (mono 160x120, RealSense 80x60) and one frame: mono, colour, depth (m)."""
    rig = syn.example_rig(mono_size=(160, 120), rs_size=(80, 60))
    scene = syn.default_scene()
    identity = (np.eye(3), np.zeros(3))
    views = [syn.render(scene, rig[n], *rig.poses.get(n, identity)) for n in ("mono", "realsense")]
    (mono, _), (color, depth) = views
    return rig, mono, color, depth


@dataclass
class Frames:
    root: Path
    rig: Path
    mono: Path
    color: Path
    depth: Path

    def fit(self, method="reproject", **flags) -> list[str]:
        """argv of ``rigkit fit`` on these folders; flags: {"out": ...} -> --out ..."""
        argv = ["fit", "--method", method, "--image", self.mono, "--depth", self.depth]
        argv += ["--rig", self.rig] if method != "feature" else ["--color", self.color]
        for k, v in flags.items():
            argv += [f"--{k.replace('_', '-')}"] + ([] if v is True else [v])
        return [str(a) for a in argv]


@pytest.fixture
def frames(tmp_path):
    """``frames(n=3) -> Frames``: a rig file and n frames (mono, colour, depth PNGs) in folders
    m/, c/, d/ named 000, 001, ..."""

    def make(n: int = 3, root: Path | None = None) -> Frames:
        rig, mono, color, depth = _rendered()
        root = root or tmp_path
        f = Frames(root, root / "rig.yaml", root / "m", root / "c", root / "d")
        rig.save(f.rig)
        for d in (f.mono, f.color, f.depth):
            d.mkdir(parents=True, exist_ok=True)
        for i in range(n):
            write_image(f.mono / f"{i:03d}.png", mono)
            write_image(f.color / f"{i:03d}.png", color)
            write_depth(f.depth / f"{i:03d}.png", depth)
        return f

    return make


@pytest.fixture
def scene():
    """(rig, mono, colour, depth) of the small synthetic rig, in memory."""
    return _rendered()
