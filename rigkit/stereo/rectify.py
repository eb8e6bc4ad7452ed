"""Rectification of a two-camera pair for :mod:`rigkit.stereo`.

``stereo_rectification`` runs ``cv2.stereoRectify`` and ``cv2.initUndistortRectifyMap`` once for a
pair of rig cameras and keeps the maps, the rectified camera matrix and the reprojection matrix Q
in a frozen :class:`Rectification`. ``RectificationCache`` keys them on the cameras, their pose and
the options, so a sequence computes the maps once. ``Rectification.for_rectified`` describes input
that is already rectified (Middlebury, a RealSense IR pair): no maps, and Q carries the difference
of the principal points (``doffs``), so disparity stays ``x_left - x_right`` on the input grid.

Q follows OpenCV: ``[X Y Z W]^T = Q [x y d 1]^T``; with the right camera at ``+B`` along x,
``W = (d + doffs) / B`` and ``Z = f B / (d + doffs)``.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from functools import cached_property

import cv2
import numpy as np

from .. import _check
from ..camera import Camera
from ..errors import InputError, RigkitError
from ..rig import Rig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Rectification:
    """Everything needed to rectify one pair and turn its disparity into metres.

    size: (width, height) of the rectified images (the left camera's size).
    K: 3 x 3 float64 camera matrix of the rectified left view (pixels).
    Q: 4 x 4 float64 disparity-to-depth matrix (``cv2.reprojectImageTo3D``).
    R_left: 3 x 3 rotation from the original left camera frame to the rectified frame
    (``X_rect = R_left @ X_left``); identity for input that is already rectified.
    baseline: metres between the optical centres. doffs: cx_right - cx_left in the rectified
    views (0 after ``stereoRectify``, which uses CALIB_ZERO_DISPARITY).
    maps_left, maps_right: ``cv2.remap`` map pairs (CV_16SC2 + CV_16UC1), or None when the input
    is already rectified. right_size: the right camera's (width, height). left_camera: the
    original left Camera (for :meth:`to_left_grid`).
    """

    size: tuple[int, int]
    K: np.ndarray
    Q: np.ndarray
    R_left: np.ndarray
    baseline: float
    doffs: float = 0.0
    maps_left: tuple[np.ndarray, np.ndarray] | None = None
    maps_right: tuple[np.ndarray, np.ndarray] | None = None
    right_size: tuple[int, int] | None = None
    left_camera: Camera | None = None

    @property
    def fB(self) -> float:
        """Rectified focal length (px) times baseline (m): ``Z = fB / (d + doffs)``."""
        return float(self.K[0, 0] * self.baseline)

    @property
    def is_identity(self) -> bool:
        return self.maps_left is None

    def apply(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rectify one pair. left, right: H x W (x 3) uint8 at the cameras' sizes.

        Returns the rectified pair, both ``size``, same dtype and channels as the input.
        """
        _check.image(left, "left")
        _check.image(right, "right")
        w, h = self.size
        rw, rh = self.right_size or self.size
        if left.shape[:2] != (h, w):
            raise InputError(f"left is {left.shape[1]}x{left.shape[0]} but the camera is {w}x{h}")
        if right.shape[:2] != (rh, rw):
            raise InputError(
                f"right is {right.shape[1]}x{right.shape[0]} but the camera is {rw}x{rh}"
            )
        if self.maps_left is None:
            return left, right
        # bilinear: the usual choice for matching; the maps are fixed-point for speed
        lr = cv2.remap(left, *self.maps_left, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        rr = cv2.remap(right, *self.maps_right, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        return lr, rr

    def to_left_grid(self, depth: np.ndarray) -> np.ndarray:
        """Depth on the rectified grid -> depth on the original left camera's own pixels.

        depth: H x W float32 metres (NaN unknown) on the rectified left grid. Returns H x W
        float32 metres, z along the original left camera's axis, NaN where the rectified view
        did not see the pixel. Nearest-neighbour lookup: no depth is blended across edges.
        """
        depth = _check.depth(depth, "depth", self.size)
        if self.maps_left is None:
            return depth
        mx, my, scale = self._left_inverse
        z = cv2.remap(depth, mx, my, cv2.INTER_NEAREST, borderValue=float("nan"))
        return (z * scale).astype(np.float32)

    @cached_property
    def _left_inverse(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Where each original left pixel lies in the rectified view, and z_orig / z_rect."""
        cam = self.left_camera
        n = cam.pixel_rays().reshape(-1, 2)  # undistorted normalised rays of the pixel centres
        rays = np.column_stack([n, np.ones(len(n))]) @ self.R_left.T  # in the rectified frame
        px = (rays[:, :2] / rays[:, 2:]) * np.diag(self.K)[:2] + self.K[:2, 2]
        h, w = cam.height, cam.width
        mx = px[:, 0].reshape(h, w).astype(np.float32)
        my = px[:, 1].reshape(h, w).astype(np.float32)
        # X_orig = R^T X_rect and the ray has z 1 in the original frame: z_orig = z_rect / r_z
        return mx, my, (1.0 / rays[:, 2]).reshape(h, w).astype(np.float32)

    @classmethod
    def for_rectified(cls, rig: Rig, left: str, right: str) -> Rectification:
        """Describe a pair that is already rectified (no maps): the rig gives f, B and doffs.

        The right camera must sit at +B along x (within 1% of B in y and z, rotation under
        0.1 degree); a rig that does not look rectified only gets a warning, because factory
        rectified pairs often carry their pre-rectification extrinsics.
        """
        cl, cr = rig[left], rig[right]
        T = rig.transform(left, right)
        t = T[:3, 3]
        B = float(np.linalg.norm(t))
        if B <= 0:
            raise RigkitError(f"cameras {left!r} and {right!r} share one optical centre")
        if -t[0] < 0.99 * B:
            log.warning(
                "the rig does not place %r at +x of %r; treating the pair as rectified anyway",
                right,
                left,
            )
        angle = np.degrees(np.arccos(np.clip((np.trace(T[:3, :3]) - 1) / 2, -1, 1)))
        if angle > 0.1:
            log.warning("the rig rotates %r by %.2f deg; treating it as rectified", right, angle)
        if abs(cl.fx - cr.fx) > 1e-6 * cl.fx or abs(cl.cy - cr.cy) > 0.5:
            log.warning("the two cameras differ in fx or cy; using the left camera's")
        doffs = cr.cx - cl.cx
        return cls(
            size=cl.size,
            K=cl.K.copy(),
            Q=q_matrix(cl.fx, cl.cx, cl.cy, B, doffs),
            R_left=np.eye(3),
            baseline=B,
            doffs=float(doffs),
            right_size=cr.size,
            left_camera=cl,
        )


def q_matrix(f: float, cx: float, cy: float, baseline: float, doffs: float = 0.0) -> np.ndarray:
    """OpenCV's Q for a rectified pair, right camera at +baseline (m) along x.

    ``Z = f * baseline / (d + doffs)`` where doffs = cx_right - cx_left (pixels).
    """
    Tx = -baseline  # OpenCV's Tx: x of the left centre in the right frame
    return np.array(
        [
            [1.0, 0.0, 0.0, -cx],
            [0.0, 1.0, 0.0, -cy],
            [0.0, 0.0, 0.0, f],
            [0.0, 0.0, -1.0 / Tx, -doffs / Tx],
        ]
    )


def stereo_rectification(
    rig: Rig, left: str = "left", right: str = "right", alpha: float = 0.0
) -> Rectification:
    """Rectify rig cameras ``left`` and ``right`` (``cv2.stereoRectify``, zero disparity at
    infinity) and build their remap tables at the left camera's size.

    alpha: 0 keeps only valid pixels, 1 keeps every source pixel (black borders), -1 is OpenCV's
    default. A right camera of another size (mono + RealSense) is rectified at the left's
    resolution. Raises RigkitError for a vertical pair or a right camera on the left.
    """
    cl, cr = rig[left], rig[right]
    T = rig.transform(left, right)
    R, t = T[:3, :3], T[:3, 3]
    if np.linalg.norm(t) <= 0:
        raise RigkitError(f"cameras {left!r} and {right!r} share one optical centre")
    # stereoRectify wants one image size; see the right camera at the left's resolution and map
    # its pixel coordinates back afterwards (pixel centres: x_orig = (x_s + 0.5) / s - 0.5).
    crs = cr.scaled(*cl.size) if cr.size != cl.size else cr
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(
        cl.K,
        _dist(cl),
        crs.K,
        _dist(crs),
        cl.size,
        R,
        t.reshape(3, 1),  # OpenCV 5 asserts on a flat (3,) translation here
        flags=cv2.CALIB_ZERO_DISPARITY,
        alpha=alpha,
    )
    if abs(P2[1, 3]) > abs(P2[0, 3]):
        raise RigkitError(
            f"cameras {left!r} and {right!r} are stacked vertically; rigkit stereo needs a "
            "side-by-side pair"
        )
    if P2[0, 3] > 0:
        raise RigkitError(
            f"camera {right!r} is to the left of {left!r}; swap --left-camera and --right-camera"
        )
    maps_l = cv2.initUndistortRectifyMap(cl.K, _dist(cl), R1, P1, cl.size, cv2.CV_16SC2)
    mx, my = cv2.initUndistortRectifyMap(crs.K, _dist(crs), R2, P2, cl.size, cv2.CV_32FC1)
    if crs is not cr:
        sx, sy = cr.width / cl.width, cr.height / cl.height
        mx = ((mx + 0.5) * sx - 0.5).astype(np.float32)
        my = ((my + 0.5) * sy - 0.5).astype(np.float32)
    maps_r = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    f = float(P1[0, 0])
    B = float(-P2[0, 3] / P2[0, 0])
    return Rectification(
        size=cl.size,
        K=P1[:, :3].copy(),
        Q=q_matrix(f, float(P1[0, 2]), float(P1[1, 2]), B, float(P2[0, 2] - P1[0, 2])),
        R_left=R1.copy(),
        baseline=B,
        doffs=float(P2[0, 2] - P1[0, 2]),
        maps_left=maps_l,
        maps_right=maps_r,
        right_size=cr.size,
        left_camera=cl,
    )


@dataclass
class RectificationCache:
    """Rectifications keyed on the two cameras, their relative pose and the options.

    A sequence (or a folder of frames) asks for the same pair again and again; the maps cost a few
    milliseconds at VGA and much more at 4K, so they are built once.
    """

    entries: dict[str, Rectification] = field(default_factory=dict)

    def get(
        self,
        rig: Rig,
        left: str = "left",
        right: str = "right",
        rectified: bool = False,
        alpha: float = 0.0,
    ) -> Rectification:
        """The pair's Rectification, built on first use (``rectified``: input already is)."""
        key = _key(rig[left], rig[right], rig.transform(left, right), rectified, alpha)
        rect = self.entries.get(key)
        if rect is None:
            if rectified:
                rect = Rectification.for_rectified(rig, left, right)
            else:
                rect = stereo_rectification(rig, left, right, alpha)
            self.entries[key] = rect
        return rect


def rectify(
    rig: Rig,
    left: np.ndarray,
    right: np.ndarray,
    left_camera: str = "left",
    right_camera: str = "right",
    alpha: float = 0.0,
    cache: RectificationCache | None = None,
) -> tuple[np.ndarray, np.ndarray, Rectification]:
    """Rectify one pair of images taken by rig cameras ``left_camera`` and ``right_camera``.

    left, right: H x W (x 3) uint8 images at the cameras' sizes. Returns (left_rect, right_rect,
    Rectification) with the maps, the rectified K and Q. Pass one ``cache`` for a sequence.
    """
    cache = cache if cache is not None else RectificationCache()
    rect = cache.get(rig, left_camera, right_camera, rectified=False, alpha=alpha)
    lr, rr = rect.apply(left, right)
    return lr, rr, rect


def _dist(cam: Camera) -> np.ndarray | None:
    return cam.dist if cam.dist.size else None


def _key(cl: Camera, cr: Camera, T: np.ndarray, rectified: bool, alpha: float) -> str:
    h = hashlib.sha1()
    for cam in (cl, cr):
        h.update(np.array(cam.size, np.int64).tobytes())
        h.update(cam.K.tobytes())
        h.update(cam.dist.tobytes())
    h.update(np.ascontiguousarray(T).tobytes())
    h.update(repr((bool(rectified), float(alpha))).encode())
    return h.hexdigest()
