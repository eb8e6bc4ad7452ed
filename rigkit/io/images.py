"""Colour images: read with a clear error, write atomically."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .. import _check
from .._atomic import atomic_write
from ..errors import RigkitError

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")


def read_image(path, grey: bool = False) -> np.ndarray:
    """Read an image as H x W x 3 uint8 BGR (or H x W uint8 when ``grey``)."""
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"image {path} does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE if grey else cv2.IMREAD_COLOR)
    if img is None:
        raise RigkitError(f"cannot read {path} as an image (corrupt or unsupported format)")
    return img


def write_image(path, img: np.ndarray) -> Path:
    """Write an H x W (x 3) uint8 (or uint16 PNG) image atomically; returns the path."""
    _check.image(img, "img", channels=(1, 3, 4))
    return atomic_write(path, lambda p: cv2.imwrite(str(p), img))
