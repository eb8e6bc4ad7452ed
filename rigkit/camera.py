"""A pinhole camera with OpenCV's distortion model.

Conventions (OpenCV): x right, y down, z forward, metres; pixel centres at integer coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from . import _check
from .errors import InputError

_DIST_LENGTHS = (0, 4, 5, 8, 12, 14)
# undistortPoints stops on whichever comes first; 1e-12 in normalised units is far below
# a thousandth of a pixel for any real lens, and 100 iterations converge for |k1| up to ~0.5.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


@dataclass(frozen=True)
class Camera:
    """Image size, intrinsics and distortion of one camera.

    width, height: image size in pixels (> 0).
    K: 3 x 3 float64 camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` (no skew).
    dist: OpenCV distortion vector of length 0, 4, 5, 8, 12 or 14 (float64).
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        for name in ("width", "height"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v <= 0:
                raise InputError(f"{name} must be a positive integer, got {v!r}")
            object.__setattr__(self, name, int(v))
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise InputError(f"K must be a finite 3x3 matrix, got shape {K.shape}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise InputError(f"K must have positive fx and fy, got fx={K[0, 0]}, fy={K[1, 1]}")
        if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0:
            raise InputError("K must have the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
        if K[0, 1] != 0:
            # cv2.projectPoints and undistortPoints ignore K[0][1]; accepting it would make
            # project and backproject disagree. OpenCV's calibration never produces skew.
            raise InputError(f"K has a skew K[0][1] = {K[0, 1]}; rigkit (like OpenCV) needs 0")
        dist = np.asarray(self.dist, dtype=np.float64).ravel()
        if dist.size not in _DIST_LENGTHS or not np.all(np.isfinite(dist)):
            raise InputError(
                f"dist must hold 0, 4, 5, 8, 12 or 14 finite coefficients, got {dist.size}"
            )
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    # -- properties -------------------------------------------------------------------------
    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels, the order OpenCV wants."""
        return (self.width, self.height)

    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    @property
    def has_distortion(self) -> bool:
        return bool(self.dist.size and np.any(self.dist != 0))

    # -- geometry ---------------------------------------------------------------------------
    def project(self, points) -> np.ndarray:
        """Project camera-frame points to pixels.

        points: (N, 3) metres in this camera's frame. Returns (N, 2) float64 pixels; points with
        z <= 0 (behind the camera) give NaN.
        """
        P = _check.as_points(points, "points", 3)
        out = np.full((P.shape[0], 2), np.nan)
        front = P[:, 2] > 0
        if np.any(front):
            px, _ = cv2.projectPoints(
                P[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self._dist_cv()
            )
            out[front] = px.reshape(-1, 2)
        return out

    def undistort_points(self, pixels) -> np.ndarray:
        """Map distorted pixels to normalised image coordinates (x/z, y/z).

        pixels: (N, 2) float pixels. Returns (N, 2) float64 normalised coordinates.
        """
        p = _check.as_points(pixels, "pixels", 2)
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        if not self.has_distortion:
            x = (p[:, 0] - self.cx) / self.fx
            y = (p[:, 1] - self.cy) / self.fy
            return np.stack([x, y], axis=1)
        # OpenCV 5 folded undistortPointsIter into undistortPoints(criteria=...); without the
        # criteria it runs a fixed 5 iterations, visibly off in the corners of a strong lens.
        n = cv2.undistortPoints(
            p.reshape(-1, 1, 2), self.K, self.dist, criteria=_UNDISTORT_CRITERIA
        )
        return n.reshape(-1, 2).astype(np.float64)

    def backproject(self, pixels, depth) -> np.ndarray:
        """Lift pixels with their z-depth to 3D points in this camera's frame.

        pixels: (N, 2) float pixels; depth: (N,) z in metres (NaN allowed, propagates).
        Returns (N, 3) float64 metres.
        """
        n = self.undistort_points(pixels)
        z = np.asarray(depth, dtype=np.float64).ravel()
        if z.shape[0] != n.shape[0]:
            raise InputError(f"depth must have one value per pixel: {z.shape[0]} vs {n.shape[0]}")
        return np.stack([n[:, 0] * z, n[:, 1] * z, z], axis=1)

    def pixel_rays(self) -> np.ndarray:
        """Normalised ray (x/z, y/z) of every pixel centre, as an H x W x 2 float64 array."""
        u, v = np.meshgrid(np.arange(self.width), np.arange(self.height))
        n = self.undistort_points(np.stack([u.ravel(), v.ravel()], axis=1))
        return n.reshape(self.height, self.width, 2)

    def scaled(self, width: int, height: int) -> Camera:
        """The same lens seen at another resolution (the sensor resampled, not cropped).

        Pixel centres sit at integer coordinates, so a centre maps as ``(c + 0.5) * s - 0.5``.
        The distortion coefficients act on normalised coordinates and do not change.
        """
        sx, sy = width / self.width, height / self.height
        K = self.K.copy()
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = (K[0, 2] + 0.5) * sx - 0.5
        K[1, 2] = (K[1, 2] + 0.5) * sy - 0.5
        return Camera(width, height, K, self.dist.copy())

    def _dist_cv(self) -> np.ndarray | None:
        return self.dist if self.dist.size else None

    # -- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "width": self.width,
            "height": self.height,
            "K": [[float(v) for v in row] for row in self.K],
            "dist": [float(v) for v in self.dist],
        }

    def __eq__(self, other) -> bool:
        return (
            isinstance(other, Camera)
            and self.size == other.size
            and np.array_equal(self.K, other.K)
            and np.array_equal(self.dist, other.dist)
        )

    __hash__ = None  # mutable-looking arrays inside; equality is by value
