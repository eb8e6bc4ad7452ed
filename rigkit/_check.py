"""Input checks shared by the public functions: each raises InputError naming the argument."""

from __future__ import annotations

import numpy as np

from .errors import InputError


def as_points(arr, name: str, dim: int) -> np.ndarray:
    """Return ``arr`` as a float64 (N, dim) array, or raise naming ``name``."""
    a = np.asarray(arr, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == dim:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != dim:
        raise InputError(f"{name} must have shape (N, {dim}), got {np.shape(arr)}")
    return a


def image(arr, name: str, channels: tuple[int, ...] = (1, 3)) -> np.ndarray:
    """Check an H x W (x C) image; returns it unchanged."""
    if not isinstance(arr, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(arr).__name__}")
    c = 1 if arr.ndim == 2 else (arr.shape[2] if arr.ndim == 3 else -1)
    if arr.ndim not in (2, 3) or c not in channels or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InputError(
            f"{name} must be an H x W image with {' or '.join(map(str, channels))} channel(s), "
            f"got shape {arr.shape}"
        )
    return arr


def bgr(arr, name: str) -> np.ndarray:
    """Check an H x W x 3 uint8 BGR image; grey (H x W, or H x W x 1) is accepted and
    expanded to three equal channels, so every caller gets H x W x 3."""
    image(arr, name)
    if arr.dtype != np.uint8:
        raise InputError(f"{name} must be uint8, got {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 2:
        arr = np.repeat(arr[:, :, None], 3, axis=2)
    return arr


def depth(arr, name: str, size: tuple[int, int] | None = None) -> np.ndarray:
    """Check an H x W float32 depth map in metres (NaN unknown); ``size`` is (width, height)."""
    image(arr, name, channels=(1,))
    if arr.ndim == 3:
        arr = arr[:, :, 0]
    if arr.dtype != np.float32:
        raise InputError(f"{name} must be float32 metres with NaN for unknown, got {arr.dtype}")
    if size is not None and (arr.shape[1], arr.shape[0]) != tuple(size):
        raise InputError(
            f"{name} is {arr.shape[1]}x{arr.shape[0]} but the camera is {size[0]}x{size[1]}"
        )
    return arr
