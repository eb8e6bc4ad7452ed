"""A 3-D look at one frame: a Rerun recording (``.rrd``) of a rig and its depth, for turning the
scene around in the Rerun viewer (``rerun scene.rrd``).

What is logged, in the rig's reference frame (OpenCV axes: x right, y down, z forward, metres,
declared as Rerun's ``RDF``):

- ``world/CAM``: each camera's pose (``Transform3D``, camera -> reference, from the rig's
  ``X_cam = R @ X_ref + t``) and under it ``world/CAM/image`` its pinhole (K, size: Rerun
  draws the frustum) with its image when one is given;
- ``world/CAM/image/depth``: the depth map on that camera (``DepthImage``, metres);
- ``world/CAM/points``: that depth back-projected through the camera's lens (distortion
  included, ``Camera.backproject``), coloured from the camera's image when given.

rerun-sdk is an optional dependency (``pip install 'rigkit[view]'``), imported only here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import RigkitError
from .rig import Rig


def _rerun():
    try:
        import rerun as rr
    except ImportError:
        raise RigkitError(
            "rigkit view needs the Rerun SDK: pip install 'rigkit[view]' (or rerun-sdk)"
        ) from None
    return rr


def write_view(
    path,
    rig: Rig,
    images: dict[str, np.ndarray] | None = None,
    depth: np.ndarray | None = None,
    depth_camera: str | None = None,
    max_points: int = 500_000,
) -> Path:
    """Write the recording of one frame to ``path`` (``.rrd``) and return the path.

    rig: the cameras. images: camera name -> H x W x 3 uint8 BGR at that camera's size.
    depth: H x W float32 metres (NaN unknown) on camera ``depth_camera`` (default: the rig's
    reference). max_points: the point cloud is thinned evenly to at most this many points.
    """
    from ._atomic import atomic_write

    rr = _rerun()
    images = dict(images or {})
    for name, img in images.items():
        w, h = rig[name].size
        if img.ndim != 3 or img.shape[:2] != (h, w) or img.dtype != np.uint8:
            raise RigkitError(
                f"the image for camera {name} is {img.shape[1]}x{img.shape[0]} {img.dtype}; "
                f"the rig says {w}x{h}, and it must be a uint8 colour image"
            )
    depth_camera = depth_camera or rig.reference
    if depth is not None:
        w, h = rig[depth_camera].size
        if depth.shape != (h, w):
            raise RigkitError(
                f"the depth is {depth.shape[1]}x{depth.shape[0]} but camera {depth_camera} is "
                f"{w}x{h}; give the camera the depth lies on with --depth-camera"
            )

    def build(tmp: Path) -> None:
        rec = rr.RecordingStream("rigkit_view")
        rec.save(str(tmp))
        rec.log("world", rr.ViewCoordinates.RDF, static=True)
        for name, cam in rig.cameras.items():
            R, t = rig.poses[name]
            # Rerun wants parent-from-child: X_ref = R^T X_cam - R^T t
            rec.log(
                f"world/{name}",
                rr.Transform3D(translation=-R.T @ t, mat3x3=R.T),
                static=True,
            )
            rec.log(
                f"world/{name}/image",
                rr.Pinhole(image_from_camera=cam.K, resolution=list(cam.size)),
                static=True,
            )
            if name in images:
                rec.log(
                    f"world/{name}/image",
                    rr.Image(images[name], color_model="BGR"),
                    static=True,
                )
        if depth is not None:
            rec.log(
                f"world/{depth_camera}/image/depth",
                rr.DepthImage(np.nan_to_num(depth, nan=0.0), meter=1.0),
                static=True,
            )
            pts, cols = cloud(rig[depth_camera], depth, images.get(depth_camera), max_points)
            rec.log(f"world/{depth_camera}/points", rr.Points3D(pts, colors=cols), static=True)
        rec.flush()
        rec.disconnect()

    return atomic_write(path, build)


def cloud(camera, depth: np.ndarray, image: np.ndarray | None, max_points: int):
    """(N x 3 float32 metres in the camera's frame, N x 3 uint8 RGB or None) of every known
    pixel of ``depth`` (H x W float32 m), thinned evenly to at most ``max_points``."""
    v, u = np.nonzero(np.isfinite(depth) & (depth > 0))
    step = max(1, int(np.ceil(len(v) / max_points)))
    v, u = v[::step], u[::step]
    pts = camera.backproject(np.column_stack([u, v]).astype(np.float64), depth[v, u])
    cols = None if image is None else image[v, u][:, ::-1].copy()  # BGR -> RGB
    return pts.astype(np.float32), cols
