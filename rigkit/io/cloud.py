"""Point clouds as PLY, through open3d (imported lazily: it costs ~0.7 s and 200 MiB)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import _check, _deps
from .._atomic import atomic_write
from ..errors import RigkitError


def write_ply(path, points, colors=None) -> Path:
    """Write a point cloud as binary PLY, atomically.

    points: (N, 3) metres. colors: optional (N, 3) uint8 **BGR** (as cv2 images are), stored as RGB.
    Rows with a non-finite coordinate are dropped.
    """
    return atomic_write(path, ply_writer(points, colors))


def ply_writer(points, colors=None) -> Callable[[Path], bool]:
    """``write(path) -> bool``, writing the cloud of :func:`write_ply` (same arguments) to
    ``path`` as it is, for a caller that commits several files together."""
    P = _check.as_points(points, "points", 3)
    keep = np.all(np.isfinite(P), axis=1)
    o3d = _deps.open3d("writing point clouds")
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P[keep]))
    if colors is not None:
        C = np.asarray(colors)
        if C.shape != (P.shape[0], 3):
            raise RigkitError(f"colors must have shape ({P.shape[0]}, 3), got {C.shape}")
        rgb = C[keep][:, ::-1].astype(np.float64) / 255.0
        pc.colors = o3d.utility.Vector3dVector(rgb)
    return lambda p: o3d.io.write_point_cloud(str(p), pc, write_ascii=False)


def read_ply(path) -> tuple[np.ndarray, np.ndarray | None]:
    """Read a PLY point cloud: (N, 3) float64 metres and (N, 3) uint8 BGR colours or None."""
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"point cloud {path} does not exist")
    o3d = _deps.open3d("reading point clouds")
    pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points)
    cols = None
    if pc.has_colors():
        cols = np.round(np.asarray(pc.colors)[:, ::-1] * 255).astype(np.uint8)
    return pts, cols
