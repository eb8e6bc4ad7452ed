"""Depth and disparity files.

On disk: ``.png`` is 16-bit integer depth in units of ``scale`` metres (default 1 mm, the
RealSense and TUM convention) with 0 unknown; ``.npy`` is float32 metres with NaN unknown;
``.pfm`` is Middlebury's little-endian float32 with ``inf`` unknown. In memory depth is always
H x W float32 metres with NaN unknown, and disparity is float32 pixels with NaN unknown.

Beside a depth file ``NAME.EXT`` rigkit records the camera whose pixel grid it lies on, as a rig
file ``NAME.rig.yaml`` whose reference camera is that camera (docs/formats.md, "The depth
camera"); ``rigkit eval`` compares it with the ground truth's.
"""

from __future__ import annotations

import io
import logging
import re
from pathlib import Path

import cv2
import numpy as np

from .. import _check
from .._atomic import atomic_write
from ..errors import RigkitError
from .decode import DEFAULT_MAX_PIXELS, read_checked
from .images import encode_image

log = logging.getLogger(__name__)
DEPTH_EXTS = (".png", ".npy", ".pfm")


def read_pfm(path) -> np.ndarray:
    """Read a PFM file as float32 (H x W, or H x W x 3), top row first, ``inf`` kept as is.

    Parsed with numpy: cv2.imread multiplies PFM values by 255 (it applies the header scale).
    """
    path = Path(path)
    with open(path, "rb") as f:
        header = f.readline().strip()
        if header not in (b"Pf", b"PF"):
            raise RigkitError(f"{path} is not a PFM file (header {header[:8]!r})")
        dims = f.readline()
        while dims.startswith(b"#"):
            dims = f.readline()
        m = re.match(rb"^\s*(\d+)\s+(\d+)\s*$", dims)
        if not m:
            raise RigkitError(f"{path}: malformed PFM size line {dims[:40]!r}")
        w, h = int(m.group(1)), int(m.group(2))
        scale = float(f.readline().strip())
        endian = "<" if scale < 0 else ">"
        ch = 3 if header == b"PF" else 1
        data = np.fromfile(f, dtype=endian + "f4", count=w * h * ch)
    if data.size != w * h * ch:
        raise RigkitError(f"{path}: PFM file is truncated")
    shape = (h, w, 3) if ch == 3 else (h, w)
    return np.ascontiguousarray(np.flipud(data.reshape(shape)).astype(np.float32))


def write_pfm(path, arr: np.ndarray) -> Path:
    """Write an H x W float32 array as little-endian PFM (NaN written as ``inf``)."""
    data = _pfm_bytes(arr)
    return atomic_write(path, lambda p: p.write_bytes(data))


def _pfm_bytes(arr: np.ndarray) -> bytes:
    a = np.asarray(arr, dtype=np.float32)
    if a.ndim != 2:
        raise RigkitError(f"write_pfm needs an H x W array, got shape {a.shape}")
    a = np.where(np.isnan(a), np.inf, a).astype("<f4")
    head = f"Pf\n{a.shape[1]} {a.shape[0]}\n-1.0\n".encode()
    return head + np.flipud(a).tobytes()


def read_depth(
    path, scale: float = 0.001, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> np.ndarray:
    """Read a depth map as H x W float32 metres with NaN unknown.

    path: ``.png`` (16-bit, value * ``scale`` metres, 0 unknown), ``.npy`` (float metres, NaN or
    0 unknown) or ``.pfm`` (float metres, inf unknown). scale: metres per PNG unit, e.g. the
    RealSense ``depth_units`` (default 0.001). max_pixels: largest width * height accepted,
    checked before decoding (None: no limit); a truncated or damaged PNG is refused.
    """
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"depth file {path} does not exist")
    ext = path.suffix.lower()
    if ext == ".png":
        raw = read_checked(path, cv2.IMREAD_UNCHANGED, "depth file", max_pixels)
        if raw.dtype != np.uint16 or raw.ndim != 2:
            raise RigkitError(
                f"{path} is a {raw.dtype} image with shape {raw.shape}; a depth PNG must be "
                "single-channel 16-bit (millimetres by default)"
            )
        depth = raw.astype(np.float32) * np.float32(scale)
        depth[raw == 0] = np.nan
    elif ext == ".npy":
        depth = _load_npy(path, max_pixels)
        if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
            raise RigkitError(
                f"{path} must hold an H x W float array, got {depth.dtype} {depth.shape}"
            )
        depth = depth.astype(np.float32)
    elif ext == ".pfm":
        depth = read_pfm(path)
        if depth.ndim != 2:
            raise RigkitError(f"{path} holds a colour PFM; depth must be single-channel")
    else:
        raise RigkitError(f"unknown depth format {ext!r} for {path}; use .png, .npy or .pfm")
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return depth


def write_depth(path, depth: np.ndarray, scale: float = 0.001, camera=None) -> Path:
    """Write H x W float32 metres (NaN unknown) as ``.png`` (uint16 units of ``scale``),
    ``.npy`` or ``.pfm``, atomically. Depth beyond the PNG range is written as unknown.

    camera: the camera the map lies on, a ``Camera`` (its rig file names it ``camera``) or a
    ``Rig`` whose reference camera it is; written beside the map as ``NAME.rig.yaml``
    (:func:`depth_camera_path`). Without one, a stale ``NAME.rig.yaml`` from an earlier run is
    removed, so no file ever claims a camera the map does not have.
    """
    depth = _check.depth(depth, "depth")
    path = Path(path)
    rig = _depth_rig(camera, depth.shape)
    out = _write_depth_file(path, depth, scale)
    side = depth_camera_path(path)
    if rig is not None:
        rig.save(side)
    elif side.is_file():
        side.unlink()
    return out


def depth_camera_path(path) -> Path:
    """Where the camera of depth file ``NAME.EXT`` is recorded: ``NAME.rig.yaml`` beside it."""
    path = Path(path)
    return path.with_name(path.stem + ".rig.yaml")


def read_depth_camera(path):
    """The camera depth file ``path`` lies on (a ``Camera``), from ``NAME.rig.yaml`` beside it,
    or None when none is recorded. A broken record is an error naming it."""
    from ..rig import Rig

    side = depth_camera_path(path)
    if not side.is_file():
        return None
    rig = Rig.load(side)
    return rig[rig.reference]


def _depth_rig(camera, shape):
    """``camera`` (Camera, Rig or None) as the rig written beside a depth map of ``shape``."""
    from ..camera import Camera
    from ..rig import Rig

    if camera is None:
        return None
    if isinstance(camera, Camera):
        camera = Rig({"camera": camera})
    if not isinstance(camera, Rig):
        raise ValueError(f"camera must be a Camera, a Rig or None, got {type(camera).__name__}")
    w, h = camera[camera.reference].size
    if (h, w) != tuple(shape):
        raise ValueError(
            f"camera is {w}x{h} but the depth map is {shape[1]}x{shape[0]}; it must be the "
            "camera whose pixel grid the map lies on"
        )
    return camera


def _write_depth_file(path: Path, depth: np.ndarray, scale: float) -> Path:
    data = encode_depth(path, depth, scale)
    return atomic_write(path, lambda p: p.write_bytes(data))


def encode_depth(path, depth: np.ndarray, scale: float = 0.001) -> bytes:
    """The bytes ``write_depth`` writes for H x W float32 metres (NaN unknown) in the format of
    ``path``'s extension: ``.png`` (uint16 units of ``scale``; beyond its range: unknown),
    ``.npy`` (float32 metres) or ``.pfm``. For a caller that commits several files together
    (``rigkit.pipeline.batch``)."""
    ext = Path(path).suffix.lower()
    if ext == ".png":
        units = np.round(np.nan_to_num(depth, nan=0.0) / scale)
        over = units > 65535
        if np.any(over):
            log.warning(
                "%d pixels lie beyond %.1f m, the 16-bit PNG range; written as unknown (0)",
                int(over.sum()),
                65535 * scale,
            )
        units[over | (units < 0)] = 0
        return encode_image(path, units.astype(np.uint16))
    if ext == ".npy":
        return _npy_bytes(depth.astype(np.float32))
    if ext == ".pfm":
        return _pfm_bytes(depth)
    raise RigkitError(f"unknown depth format {ext!r} for {path}; use .png, .npy or .pfm")


def _npy_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)  # the same bytes as np.save to a file
    return buf.getvalue()


def read_disparity(
    path, scale: float = 1.0, max_pixels: int | None = DEFAULT_MAX_PIXELS
) -> np.ndarray:
    """Read a disparity map as float32 pixels with NaN unknown.

    ``.pfm``/``.npy`` hold pixels (inf/NaN unknown); a ``.png`` holds disparity * (1/scale)
    with 0 unknown (Middlebury 2003: scale 1/4, 2005: 1/3). max_pixels as in ``read_depth``.
    """
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"disparity file {path} does not exist")
    ext = path.suffix.lower()
    if ext == ".pfm":
        d = read_pfm(path)
    elif ext == ".npy":
        d = _load_npy(path, max_pixels)
        if d.ndim != 2 or not np.issubdtype(d.dtype, np.floating):
            raise RigkitError(f"{path} must hold an H x W float array, got {d.dtype} {d.shape}")
        d = d.astype(np.float32)
    elif ext == ".png":
        raw = read_checked(path, cv2.IMREAD_UNCHANGED, "disparity file", max_pixels)
        if raw.ndim != 2:
            raise RigkitError(f"cannot read {path} as a single-channel disparity PNG")
        d = raw.astype(np.float32) * np.float32(scale)
        d[raw == 0] = np.nan
    else:
        raise RigkitError(f"unknown disparity format {ext!r} for {path}; use .pfm, .npy or .png")
    d[~np.isfinite(d)] = np.nan
    return d


def _load_npy(path: Path, max_pixels: int | None) -> np.ndarray:
    """A .npy array, its shape checked against ``max_pixels`` through a memory map before it is
    read into memory."""
    try:
        mapped = np.load(path, allow_pickle=False, mmap_mode="r")
    except (ValueError, OSError, EOFError) as exc:
        raise RigkitError(f"cannot read {path} as a numpy array: {exc}") from None
    n = int(np.prod(mapped.shape[:2])) if mapped.ndim >= 2 else mapped.size
    if max_pixels is not None and n > max_pixels:
        raise RigkitError(
            f"{path} holds a {'x'.join(map(str, mapped.shape))} array, over the limit of "
            f"{max_pixels / 1e6:g} MP; raise --max-pixels if it is meant to be this large"
        )
    return np.array(mapped)


def write_disparity(path, disp: np.ndarray) -> Path:
    """Write float32 disparity (pixels, NaN unknown) as ``.npy`` or ``.pfm``, atomically."""
    data = encode_disparity(path, disp)
    return atomic_write(path, lambda p: p.write_bytes(data))


def encode_disparity(path, disp: np.ndarray) -> bytes:
    """The bytes ``write_disparity`` writes (``.npy`` or ``.pfm`` by ``path``'s extension)."""
    disp = np.asarray(disp, dtype=np.float32)
    ext = Path(path).suffix.lower()
    if ext == ".npy":
        return _npy_bytes(disp)
    if ext == ".pfm":
        return _pfm_bytes(disp)
    raise RigkitError(f"unknown disparity format {ext!r} for {path}; use .npy or .pfm")
