"""A one-page PDF holding one grey image, losslessly (zlib / FlateDecode), at a given dpi.

Pillow's PDF writer stores grey images as JPEG (DCTDecode): up to 46 grey levels of error at
the board's edges, unacceptable for a calibration target. This writes the PDF by hand: one
page exactly the image's physical size (``width / dpi`` inches), one 8-bit DeviceGray image
XObject painted over the whole page. Every PDF viewer and printer reads it.
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

from .._atomic import atomic_write


def pdf_bytes(img: np.ndarray, dpi: float) -> bytes:
    """The PDF of an H x W uint8 grey image at ``dpi`` (page W/dpi x H/dpi inches)."""
    img = np.ascontiguousarray(img)
    if img.ndim != 2 or img.dtype != np.uint8:
        raise ValueError(f"img must be H x W uint8 grey, got {img.dtype} {img.shape}")
    if not dpi > 0:
        raise ValueError(f"dpi must be positive, got {dpi}")
    h, w = img.shape
    pw, ph = w / dpi * 72.0, h / dpi * 72.0  # PDF units are points (1/72 inch)
    data = zlib.compress(img.tobytes(), 9)
    content = f"q {pw:.4f} 0 0 {ph:.4f} 0 0 cm /Im0 Do Q".encode()
    objects = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        f"<< /Type /Page /Parent 2 0 R /MediaBox [ 0 0 {pw:.4f} {ph:.4f} ] "
        "/Resources << /XObject << /Im0 4 0 R >> >> /Contents 5 0 R >>".encode(),
        f"<< /Type /XObject /Subtype /Image /Width {w} /Height {h} /ColorSpace /DeviceGray "
        f"/BitsPerComponent 8 /Interpolate false /Filter /FlateDecode /Length {len(data)} >>\n"
        "stream\n".encode()
        + data
        + b"\nendstream",
        f"<< /Length {len(content)} >>\nstream\n".encode() + content + b"\nendstream",
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{i} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{o:010d} 00000 n \n".encode() for o in offsets)
    out += (
        f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R >>\nstartxref\n{xref}\n%%EOF\n".encode()
    )
    return bytes(out)


def write_pdf_image(path, img: np.ndarray, dpi: float) -> Path:
    """Write :func:`pdf_bytes` of ``img`` to ``path`` atomically. Returns the path."""
    blob = pdf_bytes(img, dpi)
    return atomic_write(path, lambda p: Path(p).write_bytes(blob))
