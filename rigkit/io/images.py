"""Colour images: read with a clear error, write atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import _check
from .._atomic import atomic_write
from ..errors import RigkitError
from .decode import DEFAULT_MAX_PIXELS, read_checked

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


def read_image(path, grey: bool = False, max_pixels: int | None = DEFAULT_MAX_PIXELS) -> np.ndarray:
    """Read an image as H x W x 3 uint8 BGR (or H x W uint8 when ``grey``).

    The file is checked before it is decoded (``decode.read_checked``): more than
    ``max_pixels`` pixels (None: no limit), a truncated or damaged PNG or JPEG, or an
    unreadable file raise RigkitError in one sentence.
    """
    flags = cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR
    return read_checked(path, flags, "image", max_pixels)


def write_image(path, img: np.ndarray) -> Path:
    """Write an H x W (x 3) uint8 (or uint16 PNG) image atomically; returns the path.

    The image is encoded in memory and written as bytes, so a failing write says why (a full
    disk, a read-only folder) instead of cv2.imwrite's bare False."""
    _check.image(img, "img", channels=(1, 3, 4))
    data = encode_image(path, img)
    return atomic_write(path, lambda p: p.write_bytes(data))


def has_writer(path) -> bool:
    """True when OpenCV can write an image with ``path``'s extension."""
    return bool(Path(path).suffix) and cv2.haveImageWriter(str(path))


def encode_image(path, img: np.ndarray) -> bytes:
    """``img`` encoded in the format of ``path``'s extension (bytes); RigkitError in one
    sentence when no encoder exists for it or the image does not fit the format."""
    path = Path(path)
    if not has_writer(path):
        raise RigkitError(
            f"cannot write {path}: no image format has the extension "
            f"{path.suffix or '(none)'!r}; use .png, .jpg, .tif, ..."
        )
    try:
        ok, buf = cv2.imencode(path.suffix, img)
    except cv2.error as exc:
        raise RigkitError(f"cannot encode {path}: {str(exc).strip().splitlines()[-1]}") from None
    if not ok:
        raise RigkitError(f"cannot encode a {img.dtype} {img.shape} image as {path.suffix}")
    return buf.tobytes()
