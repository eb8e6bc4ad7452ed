"""Read and write caliscope's ``camera_array.toml`` (mprib/caliscope), so that a user can move a
calibration between the two tools.

caliscope stores for each camera its K (``matrix``), five distortion coefficients, image size,
and its extrinsics ``rotation`` (3x3) and ``translation`` (metres) mapping world points into the
camera, ``X_cam = R @ X_world + t`` (OpenCV's rvec/tvec convention). The Rig re-expresses them
relative to one reference camera.
"""

from __future__ import annotations

import re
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


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | np.integer):
        return str(int(v))
    if isinstance(v, float | np.floating):
        return repr(float(v))
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def caliscope_ids(names) -> dict[str, int]:
    """caliscope's cam_id of each camera: the number its name ends with (cam2 -> 2), or its
    position when the names do not end in distinct numbers."""
    nums = [re.search(r"(\d+)$", n) for n in names]
    ids = [int(m.group(1)) for m in nums if m]
    if len(ids) == len(names) and len(set(ids)) == len(ids):
        return dict(zip(names, ids, strict=True))
    return {n: i for i, n in enumerate(names)}


def caliscope_array_text(rig: Rig, errors: dict[str, float] | None = None) -> str:
    """A caliscope camera_array.toml for ``rig``: the rig's reference frame is caliscope's
    world frame (``X_cam = R @ X_world + t``), five distortion coefficients (k1, k2, p1, p2,
    k3), and ``error`` the per-camera RMS in px where ``errors`` gives it."""
    errors = errors or {}
    out = []
    for name, cid in caliscope_ids(list(rig.cameras)).items():
        cam = rig[name]
        d = np.zeros(5)
        d[: min(5, cam.dist.size)] = cam.dist[:5]
        if cam.dist.size > 5 and np.any(np.abs(cam.dist[5:]) > 1e-12):
            raise RigkitError(
                f"camera {name} uses the rational distortion model, which caliscope's "
                "camera_array.toml cannot hold (five coefficients)"
            )
        R, t = rig.poses[name]
        fields = {
            "cam_id": cid,
            "size": [cam.width, cam.height],
            "rotation_count": 0,
            "error": float(errors.get(name, 0.0)),
            "matrix": cam.K.tolist(),
            "distortions": d.tolist(),
            "exposure": 0,
            "grid_count": 0,
            "ignore": False,
            "verified_resolutions": [[cam.width, cam.height]],
            "translation": np.asarray(t, float).tolist(),
            "rotation": np.asarray(R, float).tolist(),
        }
        out.append(f"[cameras.{cid}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in fields.items()]
        out.append("")
    return "\n".join(out)


def write_caliscope_array(rig: Rig, path, errors: dict[str, float] | None = None) -> Path:
    """Write :func:`caliscope_array_text` to ``path`` atomically; returns the path."""
    from ..io import atomic_write_text

    return atomic_write_text(Path(path), caliscope_array_text(rig, errors))


def load_any_rig(path) -> Rig:
    """A rig file (YAML), an OpenCV FileStorage camera, or caliscope's camera_array.toml."""
    if Path(path).suffix.lower() == ".toml":
        return read_caliscope_array(path)
    return Rig.load(path)
