"""Synthetic scenes with exact ground truth, for tests and benchmarks.

A scene is a list of primitives (textured quads, spheres) in a world frame. ``render`` ray-casts
it from any :class:`Camera` at any pose, including lens distortion, and returns BGR plus the true
z-depth of every pixel centre. ``degrade_depth`` adds what a RealSense does to depth.

Pose convention as everywhere in rigkit: ``X_cam = R @ X_world + t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Camera
from .rig import Rig

_CHUNK = 1 << 20  # pixels ray-cast at once: bounds memory at 4K to a few hundred MiB


@dataclass(frozen=True)
class Quad:
    """A textured parallelogram: ``origin + a*u + b*v`` for a, b in [0, 1].

    origin: (3,) world point of the texture's top-left corner; u, v: (3,) edges along the
    texture's x and y (their lengths are the quad's size in metres); texture: th x tw x 3 uint8.
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    texture: np.ndarray


@dataclass(frozen=True)
class Sphere:
    """A textured sphere (equirectangular texture); centre (3,) and radius in metres."""

    center: np.ndarray
    radius: float
    texture: np.ndarray


def noise_texture(height: int, width: int, seed: int = 0) -> np.ndarray:
    """Multi-scale coloured noise (H x W x 3 uint8): rich in corners and blobs for matching."""
    rng = np.random.default_rng(seed)
    acc = np.zeros((height, width, 3), np.float32)
    for octave in range(2, 10):
        cells = 2**octave
        small = rng.random((cells, cells, 3), dtype=np.float32)
        acc += cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC) / octave**0.7
    acc -= acc.min()
    return np.round(255 * acc / max(acc.max(), 1e-6)).astype(np.uint8)


def plane(
    center, R, width: float, height: float, texture=None, seed: int = 0, texels_per_m: float = 400.0
) -> Quad:
    """A width x height rectangle centred at ``center``; R's columns are its x, y and normal axes
    in world coordinates. The texture defaults to noise at ``texels_per_m``."""
    R = np.asarray(R, np.float64)
    center = np.asarray(center, np.float64)
    u, v = R[:, 0] * width, R[:, 1] * height
    if texture is None:
        tw = int(np.clip(width * texels_per_m, 16, 4096))
        th = int(np.clip(height * texels_per_m, 16, 4096))
        texture = noise_texture(th, tw, seed)
    return Quad(center - u / 2 - v / 2, u, v, texture)


def box(center, size, R=None, seed: int = 0, texels_per_m: float = 400.0) -> list[Quad]:
    """The six faces of a box with edge lengths ``size`` (sx, sy, sz), rotated by R."""
    R = np.eye(3) if R is None else np.asarray(R, np.float64)
    c = np.asarray(center, np.float64)
    s = np.asarray(size, np.float64)
    faces = []
    for axis in range(3):
        a1, a2 = [i for i in range(3) if i != axis]
        for sign in (-1, 1):
            Rf = np.stack([R[:, a1], R[:, a2], sign * R[:, axis]], axis=1)
            faces.append(
                plane(
                    c + sign * R[:, axis] * s[axis] / 2,
                    Rf,
                    s[a1],
                    s[a2],
                    seed=seed * 7 + axis * 2 + (sign > 0),
                    texels_per_m=texels_per_m,
                )
            )
    return faces


def look_at(eye, target, up=(0.0, -1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a camera at ``eye`` looking at ``target`` (x right, y down, z forward)."""
    eye, target = np.asarray(eye, np.float64), np.asarray(target, np.float64)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, np.float64), z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def render(
    scene, camera: Camera, R=None, t=None, supersample: int = 1, background: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Ray-cast ``scene`` from ``camera`` at pose (R, t) (``X_cam = R X_world + t``).

    Returns (bgr H x W x 3 uint8, depth H x W float32 metres of the pixel centres, NaN where no
    surface is hit). ``supersample`` s > 1 averages s x s rays per pixel for the colour only
    (anti-aliasing); depth always comes from the pixel centre.
    """
    R = np.eye(3) if R is None else np.asarray(R, np.float64)
    t = np.zeros(3) if t is None else np.asarray(t, np.float64)
    rays = camera.pixel_rays().reshape(-1, 2)
    depth, _, _ = _cast(scene, rays, R, t, want_colour=False)
    if supersample <= 1:
        _, colour, _ = _cast(scene, rays, R, t, want_colour=True, background=background)
    else:
        s = int(supersample)
        acc = np.zeros((rays.shape[0], 3), np.float64)
        u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
        base = np.stack([u.ravel(), v.ravel()], axis=1).astype(np.float64)
        for i in range(s):
            for j in range(s):
                off = np.array([(j + 0.5) / s - 0.5, (i + 0.5) / s - 0.5])
                sub = camera.undistort_points(base + off)
                acc += _cast(scene, sub, R, t, want_colour=True, background=background)[1]
        colour = acc / (s * s)
    bgr = np.clip(np.round(colour), 0, 255).astype(np.uint8).reshape(camera.height, camera.width, 3)
    return bgr, depth.reshape(camera.height, camera.width).astype(np.float32)


def _cast(scene, rays, R, t, want_colour: bool, background: int = 0):
    """Nearest hit along each normalised camera ray; returns (z, colour or None, primitive id)."""
    C = -R.T @ t
    n = rays.shape[0]
    z = np.full(n, np.inf)
    prim = np.full(n, -1, np.int32)
    colour = np.full((n, 3), float(background)) if want_colour else None
    for start in range(0, n, _CHUNK):
        sl = slice(start, min(n, start + _CHUNK))
        d = np.column_stack([rays[sl], np.ones(sl.stop - sl.start)]) @ R  # world dirs, z_cam = 1
        zc, pc = z[sl], prim[sl]
        hits = []
        for k, p in enumerate(scene):
            s, uv = _intersect(p, C, d)
            closer = s < zc
            zc[closer], pc[closer] = s[closer], k
            hits.append(uv)
        if want_colour:
            for k, p in enumerate(scene):
                m = pc == k
                if np.any(m):
                    colour[sl][m] = _sample(p.texture, hits[k][0][m], hits[k][1][m])
    z[~np.isfinite(z)] = np.nan
    return z, colour, prim


def _intersect(p, C, d):
    """Ray parameter s (= camera z, since d has z_cam = 1) and texture (a, b) for each ray."""
    if isinstance(p, Quad):
        nrm = np.cross(p.u, p.v)
        denom = d @ nrm
        with np.errstate(divide="ignore", invalid="ignore"):  # rays parallel to the quad
            s = ((p.origin - C) @ nrm) / denom
            w = C - p.origin + s[:, None] * d
        uu, uv, vv = p.u @ p.u, p.u @ p.v, p.v @ p.v
        det = uu * vv - uv * uv
        wu, wv = w @ p.u, w @ p.v
        a = (vv * wu - uv * wv) / det
        b = (uu * wv - uv * wu) / det
        ok = (s > 1e-9) & (a >= 0) & (a <= 1) & (b >= 0) & (b <= 1)
    else:
        oc = C - p.center
        A = np.einsum("ij,ij->i", d, d)
        B = 2 * d @ oc
        disc = B * B - 4 * A * (oc @ oc - p.radius**2)
        with np.errstate(invalid="ignore"):
            s = (-B - np.sqrt(disc)) / (2 * A)
        ok = (disc >= 0) & (s > 1e-9)
        q = (C + s[:, None] * d - p.center) / p.radius
        a = (np.arctan2(q[:, 0], q[:, 2]) / (2 * np.pi)) % 1.0
        b = np.arccos(np.clip(q[:, 1], -1, 1)) / np.pi
    s = np.where(ok, s, np.inf)
    return s, (a, b)


def _sample(texture, a, b) -> np.ndarray:
    """Bilinear texture lookup at texture coordinates (a, b) in [0, 1]; returns (N, 3) float64."""
    th, tw = texture.shape[:2]
    n = a.shape[0]
    cols = 1024  # cv2.remap wants maps under 32767 rows, so lay the N lookups out as rows of 1024
    pad = (-n) % cols
    mx = np.pad((a * tw - 0.5).astype(np.float32), (0, pad)).reshape(-1, cols)
    my = np.pad((b * th - 0.5).astype(np.float32), (0, pad)).reshape(-1, cols)
    out = cv2.remap(texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    return out.reshape(-1, 3)[:n].astype(np.float64)


def degrade_depth(
    depth: np.ndarray,
    seed: int = 0,
    sigma_at_1m: float = 0.0024,
    quantum: float = 0.001,
    edge_px: int = 3,
    blob_fraction: float = 0.02,
    edge_jump: float = 0.05,
) -> np.ndarray:
    """What a RealSense does to depth: noise, quantisation and holes.

    depth: H x W float32 metres (NaN unknown). Returns a new array with Gaussian noise of standard
    deviation ``sigma_at_1m * z**2`` (stereo depth error grows as z²; 2.4 mm at 1 m matches a D415
    at its 0.08 px subpixel spec), rounded to ``quantum`` metres; holes ``edge_px`` wide on the far
    side of every depth jump larger than ``edge_jump`` (relative), where one imager is occluded;
    and random elliptical blobs covering about ``blob_fraction`` of the image (dark or shiny
    surfaces).
    """
    rng = np.random.default_rng(seed)
    z = depth.astype(np.float32).copy()
    known = np.isfinite(z)
    z[known] += (rng.standard_normal(int(known.sum())) * sigma_at_1m * z[known] ** 2).astype(
        np.float32
    )
    if quantum > 0:
        z = np.round(z / quantum) * np.float32(quantum)
    # far side of a discontinuity: a pixel whose neighbourhood holds something much nearer
    filled = np.where(known, depth, np.float32(1e6)).astype(np.float32)
    k = 2 * edge_px + 1
    nearest = cv2.erode(filled, np.ones((k, k), np.uint8))
    hole = known & (nearest < depth * (1 - edge_jump))
    h, w = depth.shape
    blobs = np.zeros((h, w), np.uint8)
    target = blob_fraction * h * w
    while blobs.sum() < target and blob_fraction > 0:
        c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
        ax = (int(rng.integers(3, max(4, w // 25))), int(rng.integers(3, max(4, h // 25))))
        cv2.ellipse(blobs, c, ax, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    z[hole | (blobs > 0) | ~known | (z <= 0)] = np.nan
    return z


def add_outliers(
    depth: np.ndarray, share: float, near: float, far: float, seed: int = 0
) -> np.ndarray:
    """``depth`` (H x W float32 metres, NaN unknown) with ``share`` (0-1) of its known pixels,
    chosen at random, replaced by depths drawn uniformly from [``near``, ``far``] metres: flying
    pixels at edges (inside the sensor's range) or wild far readings. Returns a new array."""
    if not 0 <= share <= 1:
        raise ValueError(f"share must be within 0..1, got {share!r}")
    if not 0 < near <= far:
        raise ValueError(f"near and far must satisfy 0 < near <= far, got {near!r}, {far!r}")
    rng = np.random.default_rng(seed)
    z = depth.astype(np.float32).copy()
    known = np.flatnonzero(np.isfinite(z))
    pick = rng.choice(known, round(share * len(known)), replace=False)
    z.ravel()[pick] = rng.uniform(near, far, len(pick)).astype(np.float32)
    return z


def default_scene(seed: int = 0) -> list:
    """A room-like scene in front of the origin: back wall (4 m), floor, three boxes, a sphere."""
    rot = np.eye(3)
    floor_R = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], float)  # x, z axes span the floor
    scene = [
        plane([0, 0, 4.0], rot, 8.0, 6.0, seed=seed),
        plane([0, 1.0, 2.25], floor_R, 8.0, 3.5, seed=seed + 1),
    ]
    scene += box([-0.7, 0.6, 2.2], [0.5, 0.8, 0.5], seed=seed + 2)
    scene += box([0.6, 0.5, 1.4], [0.4, 0.4, 0.4], R=_rot_y(0.5), seed=seed + 3)
    scene += box([0.2, -0.3, 3.0], [0.8, 0.6, 0.3], R=_rot_y(-0.3), seed=seed + 4)
    scene.append(Sphere(np.array([-0.1, 0.2, 0.9]), 0.15, noise_texture(256, 512, seed + 5)))
    return scene


def example_rig(
    mono_size=(1280, 960),
    rs_size=(640, 480),
    baseline: float = 0.05,
    angle_deg: float = 2.0,
    mono_dist=None,
    rs_dist=None,
) -> Rig:
    """A mono + RealSense rig: mono at the origin (reference), RealSense ``baseline`` m to its
    right and turned ``angle_deg`` about y. Focal lengths give ~70° (mono) and ~69° (RealSense
    colour, as a D415) horizontal fields of view."""
    mw, mh = mono_size
    rw, rh = rs_size
    fm, fr = 0.71 * mw, 0.72 * rw
    mono = Camera(
        mw,
        mh,
        [[fm, 0, (mw - 1) / 2], [0, fm, (mh - 1) / 2], [0, 0, 1]],
        mono_dist if mono_dist is not None else [],
    )
    rs = Camera(
        rw,
        rh,
        [[fr, 0, (rw - 1) / 2], [0, fr, (rh - 1) / 2], [0, 0, 1]],
        rs_dist if rs_dist is not None else [],
    )
    R = _rot_y(np.deg2rad(angle_deg))
    t = -R @ np.array([baseline, 0.0, 0.0])  # RealSense centre sits at +baseline in x
    return Rig({"mono": mono, "realsense": rs}, {"realsense": (R, t)}, "mono")


def _rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def example_frame(mono_size=(160, 120), rs_size=(80, 60), seed: int = 0):
    """(rig, mono, RealSense colour, RealSense depth, mono depth truth) of
    :func:`default_scene` seen by :func:`example_rig`: one frame of a mono + RealSense rig
    with exact ground truth. Images H x W x 3 uint8 BGR; depth float32 metres, NaN unknown."""
    rig = example_rig(mono_size=mono_size, rs_size=rs_size)
    scene = default_scene(seed)
    mono, truth = render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = render(scene, rig["realsense"], R, t)
    return rig, mono, color, depth, truth
