"""Read caliscope's ``camera_array.toml`` (mprib/caliscope) as a Rig, for comparison and reuse.

caliscope stores for each camera its K (``matrix``), five distortion coefficients, image size,
and its extrinsics ``rotation`` (3x3) and ``translation`` (metres) mapping world points into the
camera, ``X_cam = R @ X_world + t`` (OpenCV's rvec/tvec convention). The Rig re-expresses them
relative to one reference camera.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from ..rig import Rig


def read_caliscope_array(path, reference: str | None = None, prefix: str = "cam") -> Rig:
    """A Rig with cameras ``cam0``, ``cam1``... from a caliscope camera_array.toml."""
    path = Path(path)
    if not path.is_file():
        raise RigkitError(f"caliscope file {path} does not exist")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise RigkitError(f"{path} is not valid TOML ({exc})") from None
    entries = data.get("cameras") or {
        k.split("_", 1)[1]: v for k, v in data.items() if k.startswith("cam_")
    }
    if not entries:
        raise RigkitError(f"{path} holds no [cameras.N] tables")
    cams, world = {}, {}
    for key in sorted(entries, key=lambda k: int(k)):
        e = entries[key]
        name = f"{prefix}{key}"
        w, h = e["size"]
        cams[name] = Camera(int(w), int(h), e["matrix"], e["distortions"])
        if "rotation" in e and "translation" in e:
            world[name] = (np.asarray(e["rotation"], float), np.asarray(e["translation"], float))
    reference = reference or next(iter(cams))
    if reference not in world:
        return Rig(cams, {}, reference)
    R0, t0 = world[reference]
    poses = {}
    for n, (R, t) in world.items():
        Rr = R @ R0.T
        poses[n] = (Rr, t - Rr @ t0)
    return Rig(cams, poses, reference)
