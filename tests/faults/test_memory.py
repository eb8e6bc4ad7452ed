"""Issue 14, case 10: sizes refused from what the file or the flags say, before memory is
spent: a small PNG whose header claims 30000x30000 pixels, a 10000x10000 one under a lower
--max-pixels, a .npy whose header claims 20000x20000, and `rigkit board --dpi 100000`. The
process's peak RSS must not grow (decoding the PNG would take 2.7 GB)."""

from __future__ import annotations

import resource
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest


def _png_claiming(path, w, h):
    """A PNG with whole chunks and true CRCs whose IHDR says w x h (8-bit RGB), and only a few
    rows of data: its header alone must be enough to refuse it."""

    def chunk(kind, body):
        return (
            struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
        )

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    idat = zlib.compress(bytes((1 + 3 * w) * 4))
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat)
                     + chunk(b"IEND", b""))  # fmt: skip
    return path


def _peak_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: kB


def test_case10_a_png_claiming_900_mp_is_refused_from_its_header(
    frames, rigkit, snapshot, unchanged_but_manifest
):
    f = frames(1)
    _png_claiming(f.mono / "000.png", 30000, 30000)
    before, peak = snapshot(f.root), _peak_mb()
    r = rigkit(*f.fit(out=f.root / "o.png"))
    assert r.rc == 2
    assert r.sentence().endswith(
        f"--image: image {f.mono / '000.png'} is 30000x30000 (900 MP), over the limit of 250 MP; "
        "raise --max-pixels if it is meant to be this large"
    )
    assert _peak_mb() - peak < 200
    unchanged_but_manifest(f.root, before)


@pytest.mark.parametrize("command", ["fit", "stereo"])
def test_case10_max_pixels_lowers_the_limit(
    frames, rigkit, snapshot, command, unchanged_but_manifest
):
    f = frames(1)
    _png_claiming(f.mono / "000.png", 10000, 10000)
    before, peak = snapshot(f.root), _peak_mb()
    if command == "fit":
        argv = f.fit(out=f.root / "o.png")
    else:
        argv = ["stereo", "--rig", f.rig, "--left-camera", "mono", "--right-camera", "realsense",
                "--left", f.mono, "--right", f.color, "--out-depth", f.root / "s.png"]  # fmt: skip
    r = rigkit(*argv, "--max-pixels", "50")
    flag = "--image" if command == "fit" else "--left"
    assert r.rc == 2 and f"{flag}: image {f.mono / '000.png'} is 10000x10000 (100 MP)" in (
        r.sentence()
    )
    assert "over the limit of 50 MP" in r.sentence()
    assert _peak_mb() - peak < 200
    unchanged_but_manifest(f.root, before)


def test_case10_a_npy_claiming_400_mp_is_refused_from_its_shape(
    frames, rigkit, unchanged_but_manifest
):
    f = frames(1)
    (f.depth / "000.png").unlink()
    big = np.lib.format.open_memmap(f.depth / "000.npy", "w+", np.float32, (20000, 20000))
    del big  # a sparse file: 1.6 GB claimed, nothing written
    names, peak = sorted(f.root.rglob("*")), _peak_mb()  # names only: hashing would read it
    r = rigkit(*f.fit(out=f.root / "o.png"))
    assert r.rc == 2 and f"--depth: {f.depth / '000.npy'} holds a 20000x20000 array" in (
        r.sentence()
    )
    assert _peak_mb() - peak < 200
    left = [p for p in sorted(f.root.rglob("*")) if not p.name.endswith("manifest.jsonl")]
    assert left == names


def test_case10_board_dpi_is_bounded_before_any_allocation(tmp_path, rigkit, snapshot):
    board = Path(__file__).resolve().parents[2] / "calib" / "boards" / "charuco_a4.yaml"
    peak = _peak_mb()
    r = rigkit("board", "--board", board, "--out", tmp_path / "b.png", "--dpi", "100000")
    assert r.rc == 2 and "internal error" not in r.err
    assert "at 100000 dpi with a 10 mm margin the page would be" in r.sentence()
    assert "so lower --dpi or --margin-mm" in r.sentence()
    assert _peak_mb() - peak < 200
    assert list(tmp_path.iterdir()) == []
