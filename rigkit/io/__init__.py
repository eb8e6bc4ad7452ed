"""File I/O: images, depth (png16 / npy / pfm), disparity, point clouds, calibration files.

Unit conversion happens here and only here: everything returned is float32 metres (depth) or
float32 pixels (disparity) with NaN for unknown. Every write is atomic.
"""

from .._atomic import atomic_path, atomic_write, atomic_write_text
from ..calibfile import read_opencv_camera, write_opencv_camera
from .depth import (
    depth_camera_path,
    read_depth,
    read_depth_camera,
    read_disparity,
    read_pfm,
    write_depth,
    write_disparity,
    write_pfm,
)
from .images import read_image, write_image
from .pairing import Pairing, list_files, pair_by_stem, pair_frames, pair_listings, scan_files

__all__ = [
    "atomic_path",
    "atomic_write",
    "atomic_write_text",
    "depth_camera_path",
    "list_files",
    "pair_by_stem",
    "pair_frames",
    "pair_listings",
    "Pairing",
    "read_depth",
    "read_depth_camera",
    "read_disparity",
    "read_image",
    "read_opencv_camera",
    "read_pfm",
    "scan_files",
    "write_depth",
    "write_disparity",
    "write_image",
    "write_opencv_camera",
    "write_pfm",
]
