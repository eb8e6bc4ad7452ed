"""Synthetic self-calibration data with exact ground truth (tests and benchmarks/selfcal.py).

A textured room from 0.6 to 5 m (back wall, side walls, floor, boxes at several depths) seen by
a mono + RealSense rig from a few poses, rendered with ``rigkit.synthetic`` (the mono camera's
lens distortion included) and the RealSense depth degraded as ``degrade_depth`` does it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .. import synthetic as sy
from ..rig import Rig


@lru_cache(maxsize=4)  # the textures take seconds; callers never change the scene
def room(seed: int = 0, boxes: int = 5) -> list:
    """Primitives of a room: depth from about 0.6 m (a box in front) to 5 m (the back wall);
    ``boxes`` (1 to 5) of its boxes, nearest first (fewer render faster)."""
    rng = np.random.default_rng(seed)
    floor_R = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)
    side_R = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)
    scene = [
        sy.plane([0, 0, 5.0], np.eye(3), 6.0, 4.0, seed=seed, texels_per_m=250),
        sy.plane([0, 1.2, 2.6], floor_R, 6.0, 5.0, seed=seed + 1, texels_per_m=250),
        sy.plane([-2.2, 0, 2.6], side_R, 5.0, 4.0, seed=seed + 2, texels_per_m=250),
        sy.plane([2.2, 0, 2.6], side_R, 5.0, 4.0, seed=seed + 3, texels_per_m=250),
    ]
    for k, (x, y, z, s) in enumerate(
        [
            (-0.25, 0.25, 0.75, 0.2),
            (0.45, 0.1, 1.2, 0.35),
            (-0.8, 0.4, 2.0, 0.5),
            (0.9, -0.3, 3.0, 0.6),
            (-0.2, -0.4, 3.8, 0.7),
        ][:boxes]
    ):
        c = np.array([x, y, z]) + rng.uniform(-0.05, 0.05, 3)
        scene += sy.box(c, [s, s, s], R=sy._rot_y(rng.uniform(-0.6, 0.6)), seed=seed + 10 + k)
    return scene


def true_rig(mono_size=(1920, 1200), rs_size=(640, 480), k1: float = -0.06, seed: int = 0) -> Rig:
    """The rig of the benchmark: RealSense about 50 mm beside the mono camera, turned about 2
    degrees (both varied a little with ``seed``), mono distortion k1 (k2 = k1 / 4)."""
    rng = np.random.default_rng(1000 + seed)
    base = sy.example_rig(
        mono_size,
        rs_size,
        baseline=0.05 + rng.uniform(-0.005, 0.005),
        angle_deg=2.0 + rng.uniform(-0.3, 0.3),
        mono_dist=[k1, k1 / 4, 0, 0, 0],
    )
    R, t = base.poses["realsense"]
    import cv2

    dR = cv2.Rodrigues(rng.normal(0, np.deg2rad(0.5), 3))[0]  # a little off-axis too
    return Rig(dict(base.cameras), {"realsense": (dR @ R, t + rng.normal(0, 0.003, 3))}, "mono")


def world_poses(n: int, seed: int = 0) -> list:
    """``n`` mono-camera poses (R, t: world -> mono) spread over the room, looking in."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        eye = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.1), rng.uniform(-0.4, 0.0)])
        target = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.2, 0.3), 3.0])
        out.append(sy.look_at(eye, target))
    return out


class _CachedRays:
    """A camera whose pixel rays are undistorted once (the iterative undistortion of every
    pixel costs far more than ray casting a view)."""

    def __init__(self, cam):
        self.width, self.height, self._rays = cam.width, cam.height, cam.pixel_rays()

    def pixel_rays(self):
        return self._rays


def render_mono(rig: Rig, poses, scene) -> list:
    """Mono images (H x W x 3 uint8) from each world pose; independent of the RealSense's
    pose, so one set serves every rig with the same mono camera."""
    cam = _CachedRays(rig["mono"])
    return [sy.render(scene, cam, R, t)[0] for R, t in poses]


def render_realsense(rig: Rig, poses, scene, degrade_seed: int | None = 0) -> list:
    """(colour, depth) of the RealSense from each world pose of the mono camera; depth through
    ``degrade_depth`` (seeded per frame) unless ``degrade_seed`` is None."""
    T = rig.pose("realsense")
    cam = _CachedRays(rig["realsense"])
    out = []
    for i, (R, t) in enumerate(poses):
        color, depth = sy.render(scene, cam, T[:3, :3] @ R, T[:3, :3] @ t + T[:3, 3])
        if degrade_seed is not None:
            depth = sy.degrade_depth(depth, seed=degrade_seed * 100 + i)
        out.append((color, depth))
    return out


def rig_frames(rig: Rig, n_frames: int = 5, seed: int = 0, degrade: bool = True, scene=None):
    """``n_frames`` (mono, rs_color, rs_depth) views of the room from poses spread over it."""
    scene = room(seed) if scene is None else scene
    poses = world_poses(n_frames, seed)
    monos = render_mono(rig, poses, scene)
    rs = render_realsense(rig, poses, scene, seed if degrade else None)
    return [(m, c, d) for m, (c, d) in zip(monos, rs, strict=True)]
