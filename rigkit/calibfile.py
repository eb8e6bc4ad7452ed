"""OpenCV FileStorage calibration files (``camera_matrix``, ``distortion_coefficients``,
``image_width``, ``image_height``), as written by OpenCV's calibration samples."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ._atomic import atomic_write
from .camera import Camera
from .errors import InputError, RigkitError


def read_opencv_camera(path) -> Camera:
    """Read one camera from an OpenCV FileStorage YAML/XML file."""
    path = Path(path)
    if path.is_dir():
        raise RigkitError(f"calibration file {path} is a folder, not a file")
    if not path.is_file():
        raise RigkitError(f"calibration file {path} does not exist")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        raise RigkitError(f"{path} is not a readable OpenCV FileStorage file") from None
    try:
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        w = fs.getNode("image_width").real()
        h = fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None:
        raise RigkitError(f"{path}: 'camera_matrix' is missing")
    if not w or not h:
        raise RigkitError(f"{path}: 'image_width' and 'image_height' are missing or 0")
    try:
        return Camera(int(w), int(h), K, np.zeros(0) if dist is None else dist.ravel())
    except InputError as exc:
        raise RigkitError(f"{path}: {exc}") from None


def write_opencv_camera(path, camera: Camera, extra: dict | None = None) -> Path:
    """Write one camera as an OpenCV FileStorage YAML file, atomically."""

    def write(p: Path):
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", camera.width)
        fs.write("image_height", camera.height)
        fs.write("camera_matrix", camera.K)
        dist = camera.dist if camera.dist.size else np.zeros(5)
        fs.write("distortion_coefficients", dist.reshape(1, -1))
        for k, v in (extra or {}).items():
            fs.write(k, v)
        fs.release()

    return atomic_write(path, write)
