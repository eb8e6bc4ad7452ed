"""Image files are checked before they are decoded: pixel limit from the header, truncated or
damaged PNG/JPEG refused in one sentence, and whole files decoded exactly as cv2 does."""

import struct
import subprocess
import sys
import zlib

import cv2
import numpy as np
import pytest

from rigkit import RigkitError
from rigkit.io import read_depth, read_disparity, read_image
from rigkit.io.decode import damage, header_size


@pytest.fixture()
def noise_image():
    return (np.random.default_rng(0).random((120, 160, 3)) * 255).astype(np.uint8)


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _huge_png(path, w=30000, h=30000, bits=8, colour=0):
    ihdr = struct.pack(">IIBBBBB", w, h, bits, colour, 0, 0, 0)
    idat = zlib.compress(b"\0" * (w + 1) * 4)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", idat) + _chunk(b"IEND", b"")
    )
    return path


@pytest.mark.parametrize("ext", [".png", ".jpg", ".bmp", ".ppm"])
def test_whole_files_decode_exactly_as_cv2_imread_and_headers_give_the_size(
    tmp_path, noise_image, ext
):
    p = tmp_path / f"a{ext}"
    cv2.imwrite(str(p), noise_image)
    assert np.array_equal(read_image(p), cv2.imread(str(p)))
    assert np.array_equal(read_image(p, grey=True), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))
    assert header_size(p.read_bytes()) == (160, 120)
    assert damage(p.read_bytes()) is None


@pytest.mark.parametrize("ext", [".png", ".jpg"])
@pytest.mark.parametrize("keep", [0.33, 0.9, 0.999])
def test_a_file_cut_short_is_refused_in_one_sentence(tmp_path, noise_image, ext, keep):
    p = tmp_path / f"a{ext}"
    cv2.imwrite(str(p), noise_image)
    data = p.read_bytes()
    cut = tmp_path / f"cut{ext}"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(RigkitError, match=r"cut\.(png|jpg) is cut short") as err:
        read_image(cut)
    assert "\n" not in str(err.value)


def test_a_damaged_png_chunk_is_refused_by_its_checksum(tmp_path, noise_image):
    p = tmp_path / "a.png"
    cv2.imwrite(str(p), noise_image)
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0x5A
    p.write_bytes(bytes(data))
    with pytest.raises(RigkitError, match="checksum of its IDAT chunk is wrong"):
        read_image(p)


def test_a_truncated_jpeg_decodes_nothing_and_prints_no_libjpeg_line(tmp_path, noise_image):
    """cv2.imread decodes the first third and pads the rest grey, with only libjpeg's warning
    on stderr; rigkit refuses it before libjpeg sees it, so nothing reaches stderr."""
    p = tmp_path / "a.jpg"
    cv2.imwrite(str(p), noise_image)
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 3])
    assert cv2.imread(str(p)) is not None  # the trap: OpenCV hands back an image
    code = (
        "import sys; from rigkit.cli import main;"
        f"sys.exit(main(['fit', '--method', 'feature', '--image', {str(p)!r}, "
        f"'--color', {str(p)!r}, '--depth', {str(p)!r}, '--out', {str(tmp_path / 'o.png')!r}]))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "cut short" in r.stderr and "Premature end" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o.png").exists()


def test_a_huge_image_is_refused_from_its_header_before_it_is_decoded(tmp_path):
    p = _huge_png(tmp_path / "huge.png")
    assert p.stat().st_size < 100_000
    with pytest.raises(RigkitError, match=r"30000x30000 \(900 MP\), over the limit of 250 MP"):
        read_image(p)
    with pytest.raises(RigkitError, match="--max-pixels"):
        read_depth(_huge_png(tmp_path / "d.png", bits=16))
    with pytest.raises(RigkitError, match="over the limit of 1 MP"):
        read_image(_huge_png(tmp_path / "small.png", 1001, 1000), max_pixels=1_000_000)


def test_a_huge_npy_is_refused_from_its_shape_without_reading_it(tmp_path):
    p = tmp_path / "big.npy"
    # a header that claims 20000 x 20000 float32 (1.6 GB), on a sparse file
    arr = np.lib.format.open_memmap(p, mode="w+", dtype=np.float32, shape=(20000, 20000))
    del arr
    with pytest.raises(RigkitError, match="20000x20000 array, over the limit of 250 MP"):
        read_depth(p)
    with pytest.raises(RigkitError, match="over the limit"):
        read_disparity(p)
    small = tmp_path / "small.npy"
    np.save(small, np.full((4, 5), 1.5, np.float32))
    assert read_depth(small).shape == (4, 5)


def test_empty_and_non_image_files_are_refused_clearly(tmp_path):
    (tmp_path / "e.png").write_bytes(b"")
    with pytest.raises(RigkitError, match="is empty"):
        read_image(tmp_path / "e.png")
    (tmp_path / "t.jpg").write_text("not an image at all")
    with pytest.raises(RigkitError, match="cannot read image"):
        read_image(tmp_path / "t.jpg")
