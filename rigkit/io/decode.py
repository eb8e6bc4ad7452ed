"""Image files checked before they are decoded: the size from the header, and the file whole.

``cv2.imread`` decodes first and asks later. A small PNG that claims 30000 x 30000 pixels
costs 5 GB before any size check can run, and a JPEG cut short decodes as a grey lower part,
with only libjpeg's "Premature end of JPEG file" on stderr and a normal-looking array in hand.
So the bytes are read once, the header gives the size (PNG, JPEG, BMP, PNM) and is held
against a pixel limit, the structure is checked for completeness (PNG: every chunk's CRC and
the closing IEND chunk; JPEG: an end-of-image marker after the first scan), and only then
does ``cv2.imdecode`` run. A JPEG whose entropy-coded data is damaged in the middle but whose
structure is whole still decodes (libjpeg cannot tell us, and OpenCV does not pass its
warning on); docs/reliability.md says so.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import cv2
import numpy as np

from ..errors import RigkitError

DEFAULT_MAX_PIXELS = 250_000_000  # 250 MP: a 16-bit 250 MP PNG decodes to 500 MB
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
# JPEG start-of-frame markers (all but DHT C4, JPG C8 and DAC CC): they carry the size
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def read_checked(path, flags: int, what: str, max_pixels: int | None = DEFAULT_MAX_PIXELS):
    """Decode the image file ``path`` with ``cv2.imdecode(..., flags)`` after checking it.

    what: how the error sentence names the file ("image", "depth file", ...). max_pixels:
    largest width * height accepted (None for no limit). Returns the decoded array. Raises
    RigkitError, in one sentence, for a missing, unreadable, oversized, truncated or corrupt
    file.
    """
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"{what} {path} does not exist")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise RigkitError(f"cannot read {what} {path}: {exc.strerror}") from None
    if not data:
        raise RigkitError(f"{what} {path} is empty (0 bytes)")
    size = header_size(data)
    if size is not None:
        _check_pixels(size, path, what, max_pixels)
    problem = damage(data)
    if problem:
        raise RigkitError(f"{what} {path} is {problem}; it cannot be used")
    img = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if img is None:
        raise RigkitError(f"cannot read {what} {path} (corrupt or unsupported format)")
    if size is None:  # formats without a header parser here: check after decoding
        _check_pixels((img.shape[1], img.shape[0]), path, what, max_pixels)
    return img


def _check_pixels(size, path, what, max_pixels) -> None:
    w, h = size
    if max_pixels is not None and w * h > max_pixels:
        raise RigkitError(
            f"{what} {path} is {w}x{h} ({w * h / 1e6:.0f} MP), over the limit of "
            f"{max_pixels / 1e6:g} MP; raise --max-pixels if it is meant to be this large"
        )


def header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from the header of a PNG, JPEG, BMP or binary PNM file held in
    ``data``, or None for another format (or a header too damaged to read)."""
    try:
        if data.startswith(_PNG_SIG) and data[12:16] == b"IHDR":
            return struct.unpack(">II", data[16:24])
        if data.startswith(b"\xff\xd8"):
            return _jpeg_size(data)
        if data.startswith(b"BM") and len(data) >= 26:
            w, h = struct.unpack("<ii", data[18:26])
            return abs(w), abs(h)
        if data[:2] in (b"P5", b"P6"):
            fields = data[2:64].split()
            return int(fields[0]), int(fields[1])
    except (struct.error, ValueError, IndexError):
        return None
    return None


def _jpeg_segments(data: bytes):
    """The header segments of a JPEG held in ``data``, in order, as (marker, position, length
    of the segment after its marker; 0 for markers without one), up to and including the first
    scan (SOS). A last item (None, position, 0) says where the walk stopped early: a byte that
    is not a marker, or the end of the data."""
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            break
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if 0xD0 <= marker <= 0xD9 or marker == 0x01:  # markers without a length
            yield marker, pos, 0
            if marker == 0xD9:
                return
            pos += 2
            continue
        n = struct.unpack(">H", data[pos + 2 : pos + 4])[0]
        yield marker, pos, n
        if marker == 0xDA:
            return
        pos += 2 + n
    yield None, pos, 0


def _jpeg_size(data: bytes) -> tuple[int, int] | None:
    for marker, pos, _ in _jpeg_segments(data):
        if marker in _SOF:
            h, w = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return w, h
    return None  # the scan (or the end) came before any frame header


def damage(data: bytes) -> str | None:
    """Why the PNG or JPEG file held in ``data`` is incomplete or damaged ("cut short",
    "damaged (...)"), or None when its structure is whole or the format is another one."""
    if data.startswith(_PNG_SIG):
        return _png_damage(data)
    if data.startswith(b"\xff\xd8"):
        return _jpeg_damage(data)
    return None


def _png_damage(data: bytes) -> str | None:
    view = memoryview(data)  # slices of a view do not copy: the CRCs read the file in place
    pos = len(_PNG_SIG)
    while True:
        if pos + 12 > len(data):
            return "cut short (it ends before its last chunk)"
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        end = pos + 12 + n
        if end > len(data):
            return f"cut short (its {kind.decode('latin-1')} chunk is incomplete)"
        (crc,) = struct.unpack(">I", data[end - 4 : end])
        if zlib.crc32(view[pos + 4 : end - 4]) != crc:
            return f"damaged (the checksum of its {kind.decode('latin-1')} chunk is wrong)"
        if kind == b"IEND":
            return None
        pos = end


def _jpeg_damage(data: bytes) -> str | None:
    for marker, pos, n in _jpeg_segments(data):
        if marker == 0xD9:
            return "cut short (it ends before its image data)"
        if marker == 0xDA:  # the entropy-coded data follows: the file must end the image
            if data.rfind(b"\xff\xd9", pos + 2 + n) < 0:
                return "cut short (its image data has no end marker)"
            return None
        if marker is None:
            if pos + 4 <= len(data):
                return "damaged (a marker is missing in its header)"
            return "cut short (it ends inside its header)"
    return None
