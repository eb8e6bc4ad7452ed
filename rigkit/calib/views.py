"""Synthetic board views with exact ground truth: a board texture on a ``rigkit.synthetic``
quad, seen by every camera of a rig from random poses, with blur and sensor noise.

``rigkit.synthetic.render`` undistorts every pixel ray of every view (seconds per view at
1920x1440). A board is a single plane, so here each camera's sub-pixel rays are computed once,
on a coarse grid interpolated bicubically (the ray field is smooth; the error is far below a
thousandth of a pixel), and each view only intersects them with the plane and samples the
texture. ``render_quad`` agrees with ``rigkit.synthetic.render`` (a test checks it).

Board coordinates as OpenCV's: origin at the top-left outer corner, x along the columns, y along
the rows, z into the board. Poses: ``X_cam = R @ X_board + t``.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..camera import Camera
from ..rig import Rig
from ..synthetic import Quad, plane
from .board import BoardSpec, board_image


def board_quad(spec: BoardSpec, px_per_m: float = 6000.0, margin: float | None = None) -> Quad:
    """The board as a textured quad in board coordinates, with a white margin (default half a
    square) around the pattern, as printed boards have."""
    dpi = px_per_m * 0.0254
    m = spec.square / 2 if margin is None else margin
    img = board_image(spec, dpi=dpi, margin_mm=m * 1000)
    # board_image adds a taller bottom margin for its caption; keep only the symmetric part
    mp = round(m * px_per_m)
    w_m, h_m = spec.size_m
    h_px = round(h_m * px_per_m) + 2 * mp
    tex = cv2.cvtColor(img[:h_px], cv2.COLOR_GRAY2BGR)
    th, tw = tex.shape[:2]
    W, H = tw / px_per_m, th / px_per_m  # the quad's true size, matching the texture exactly
    origin = np.array([-mp / px_per_m, -mp / px_per_m, 0.0])
    if spec.type == "chessboard":  # OpenCV's chessboard origin is the first inner corner
        origin -= [spec.square, spec.square, 0.0]
    return plane(origin + [W / 2, H / 2, 0.0], np.eye(3), W, H, texture=tex)


def _cubic_weights(n_out: int, offset: float, step: int, n_grid: int) -> np.ndarray:
    """(n_out, n_grid) Catmull-Rom weights sampling a grid with knots at ``(k - 1) * step`` at
    the positions ``i + offset``."""
    pos = (np.arange(n_out) + offset) / step + 1.0
    i0 = np.floor(pos).astype(int)
    f = pos - i0
    w = np.stack(
        [
            -0.5 * f**3 + f**2 - 0.5 * f,
            1.5 * f**3 - 2.5 * f**2 + 1,
            -1.5 * f**3 + 2 * f**2 + 0.5 * f,
            0.5 * f**3 - 0.5 * f**2,
        ],
        axis=1,
    )
    W = np.zeros((n_out, n_grid))
    rows = np.arange(n_out)
    for k in range(4):
        np.add.at(W, (rows, np.clip(i0 - 1 + k, 0, n_grid - 1)), w[:, k])
    return W


def subpixel_rays(camera: Camera, supersample: int = 2, step: int = 4) -> list[np.ndarray]:
    """Normalised rays (H x W x 2 float32) of each of the s x s sub-pixel sample positions.

    Rays are exact (``Camera.undistort_points``) on a grid every ``step`` pixels and
    interpolated with separable Catmull-Rom weights in float64 (a cubic's error, well under
    1e-3 px for real lenses; cv2.remap would quantise positions to 1/32 of a grid cell)."""
    s = int(supersample)
    w, h = camera.size
    gx = np.arange(-step, w + 3 * step, step, dtype=np.float64)
    gy = np.arange(-step, h + 3 * step, step, dtype=np.float64)
    u, v = np.meshgrid(gx, gy)
    coarse = camera.undistort_points(np.stack([u.ravel(), v.ravel()], 1))
    coarse = coarse.reshape(len(gy), len(gx), 2)
    out = []
    for i in range(s):
        for j in range(s):
            Wx = _cubic_weights(w, (j + 0.5) / s - 0.5, step, len(gx))
            Wy = _cubic_weights(h, (i + 0.5) / s - 0.5, step, len(gy))
            r = np.stack([Wy @ coarse[..., c] @ Wx.T for c in range(2)], axis=2)
            out.append(r.astype(np.float32))
    return out


def _texture_homography(quad: Quad, R, t) -> np.ndarray:
    """3x3 H with [tex_x, tex_y, 1] ~ H @ [x, y, 1] for a normalised camera ray (x, y, 1)
    that hits the quad's plane (texel centres at integer coordinates, as cv2.remap wants)."""
    n = np.cross(quad.u, quad.v)
    n_cam = R @ n
    d0 = float(n @ quad.origin + n_cam @ t)  # plane: n_cam . X_cam = d0
    shift = R.T @ t + quad.origin
    th, tw = quad.texture.shape[:2]
    rows = []
    for e, size in ((quad.u, tw), (quad.v, th)):
        ee = e @ e
        row = d0 * (R @ e) / ee - (e @ shift) / ee * n_cam
        rows.append(size * row - 0.5 * n_cam)
    return np.array([rows[0], rows[1], n_cam]) * np.sign(d0)


def _footprint(quad: Quad, camera: Camera, R, t, pad: int = 4):
    """Pixel box (x0, y0, x1, y1) holding the quad's image, or None when it is not in view."""
    a = np.linspace(0, 1, 33)
    edge = np.concatenate(
        [
            np.stack([a, np.zeros_like(a)], 1),
            np.stack([a, np.ones_like(a)], 1),
            np.stack([np.zeros_like(a), a], 1),
            np.stack([np.ones_like(a), a], 1),
        ]
    )
    P = quad.origin + edge[:, :1] * quad.u + edge[:, 1:] * quad.v
    Xc = P @ np.asarray(R).T + t
    if np.any(Xc[:, 2] <= 0):
        return 0, 0, camera.width, camera.height  # straddles the camera plane: render it all
    px = camera.project(Xc)
    x0, y0 = np.floor(px.min(0)).astype(int) - pad
    x1, y1 = np.ceil(px.max(0)).astype(int) + pad
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, camera.width), min(y1, camera.height)
    return None if x0 >= x1 or y0 >= y1 else (x0, y0, x1, y1)


def render_quad(
    quad: Quad, camera: Camera, rays: list[np.ndarray], R, t, background: int = 0
) -> np.ndarray:
    """Render one textured quad seen by ``camera`` at pose (R, t) through its precomputed
    sub-pixel rays (:func:`subpixel_rays`), only inside the quad's footprint. Returns
    H x W x 3 uint8 BGR; pixels off the quad are ``background``."""
    R, t = np.asarray(R, np.float64), np.asarray(t, np.float64)
    out = np.full((camera.height, camera.width, 3), background, np.uint8)
    box = _footprint(quad, camera, R, t)
    if box is None:
        return out
    x0, y0, x1, y1 = box
    H = [[float(v) for v in row] for row in _texture_homography(quad, R, t)]
    acc = None
    for r in rays:
        x, y = r[y0:y1, x0:x1, 0], r[y0:y1, x0:x1, 1]
        wz = H[2][0] * x + H[2][1] * y + H[2][2]
        front = wz > 0
        wz = np.where(front, wz, np.float32(1))
        mx = np.where(front, (H[0][0] * x + H[0][1] * y + H[0][2]) / wz, -10)
        my = np.where(front, (H[1][0] * x + H[1][1] * y + H[1][2]) / wz, -10)
        img = cv2.remap(
            quad.texture,
            mx.astype(np.float32),
            my.astype(np.float32),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(background,) * 3,
        ).astype(np.float32)
        acc = img if acc is None else acc + img
    out[y0:y1, x0:x1] = np.clip(np.round(acc / len(rays)), 0, 255).astype(np.uint8)
    return out


def degrade(img: np.ndarray, blur_sigma: float, noise_sigma: float, rng) -> np.ndarray:
    """Lens blur (Gaussian, ``blur_sigma`` px) and sensor noise (``noise_sigma`` grey levels,
    one luminance noise field shared by the three channels). Returns a new uint8 image."""
    out = img.astype(np.float32)
    if blur_sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_sigma)
    if noise_sigma > 0:
        noise = rng.standard_normal(img.shape[:2], dtype=np.float32)
        out += (noise * np.float32(noise_sigma))[:, :, None]
    np.clip(np.rint(out, out=out), 0, 255, out=out)
    return out.astype(np.uint8)


def random_board_poses(
    spec: BoardSpec,
    camera: Camera,
    n: int,
    seed: int = 0,
    distance: tuple[float, float] = (0.45, 0.9),
    max_tilt_deg: float = 40.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` board poses (R, t: board -> camera) with the board centre spread over the image,
    at ``distance`` metres and tilted by up to ``max_tilt_deg`` about a random in-plane axis."""
    rng = np.random.default_rng(seed)
    w_m, h_m = spec.size_m
    centre = np.array([w_m / 2, h_m / 2, 0.0])
    if spec.type == "chessboard":
        centre -= [spec.square, spec.square, 0.0]
    poses = []
    for i in range(n):
        # stratify the targets over a 5 x 4 grid of the image so that the edges get covered
        gx, gy = (i % 5 + rng.random()) / 5, ((i // 5) % 4 + rng.random()) / 4
        px = np.array([[0.08 + 0.84 * gx, 0.08 + 0.84 * gy]]) * camera.size
        ray = np.append(camera.undistort_points(px)[0], 1.0)
        c = ray / np.linalg.norm(ray) * rng.uniform(*distance)
        axis = np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a), 0.0])
        tilt = cv2.Rodrigues(axis * np.radians(rng.uniform(10, max_tilt_deg)))[0]
        spin = cv2.Rodrigues(np.array([0, 0, np.radians(rng.uniform(-20, 20))]))[0]
        R = tilt @ spin
        poses.append((R, c - R @ centre))
    return poses


def render_rig_views(
    spec: BoardSpec,
    rig: Rig,
    poses: list[tuple[np.ndarray, np.ndarray]],
    supersample: int = 2,
    blur_sigma: float = 0.8,
    noise_sigma: float = 2.0,
    seed: int = 0,
    background: int = 40,
) -> dict[str, list[np.ndarray]]:
    """Every camera's view of the board for each pose (board -> reference camera). Returns
    camera name -> list of H x W x 3 uint8 BGR images, in the order of ``poses``."""
    px_per_m = 6000.0
    quad = board_quad(spec, px_per_m)
    # a texture much finer than the sample spacing aliases (jagged edges, noisy corners): keep
    # a pyramid and sample the level just finer than the image's samples (mip-mapping)
    pyramid = [(px_per_m, quad)]
    while pyramid[-1][0] > 400:
        ppm, q = pyramid[-1]
        th, tw = q.texture.shape[:2]
        small = cv2.resize(q.texture, (tw // 2, th // 2), interpolation=cv2.INTER_AREA)
        pyramid.append((ppm / 2, Quad(q.origin, q.u, q.v, small)))
    centre = quad.origin + (quad.u + quad.v) / 2
    rng = np.random.default_rng(seed)
    out = {}
    for name, cam in rig.cameras.items():
        rays = subpixel_rays(cam, supersample)
        Rc, tc = rig.poses[name]
        imgs = []
        for R, t in poses:
            Rv, tv = Rc @ R, Rc @ t + tc
            density = supersample * cam.fx / max((Rv @ centre + tv)[2], 1e-3)
            level = next((q for ppm, q in reversed(pyramid) if ppm >= density), quad)
            img = render_quad(level, cam, rays, Rv, tv, background)
            imgs.append(degrade(img, blur_sigma, noise_sigma, rng))
        out[name] = imgs
    return out
