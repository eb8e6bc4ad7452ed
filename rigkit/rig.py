"""A rig: named cameras with their poses, and the versioned YAML rig file.

Pose convention: each camera ``c`` stores ``R, t`` with ``X_c = R @ X_ref + t`` (metres), where
``ref`` is the rig's reference camera, whose pose is the identity.

The file schema (version 1) is documented in docs/formats.md::

    version: 1
    reference: mono
    cameras:
      mono:      {width, height, K: 3x3, dist: [...]}          # reference: R, t optional
      realsense: {width, height, K, dist, R: 3x3, t: [tx, ty, tz]}

Other top-level keys and per-camera keys are kept as they are (later features add optional keys).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .camera import Camera
from .errors import InputError, RigkitError

RIG_VERSION = 1
_CAMERA_KEYS = {"width", "height", "K", "dist", "R", "t"}


@dataclass
class Rig:
    """Named cameras and their poses relative to the reference camera.

    cameras: name -> Camera. poses: name -> (R 3x3 float64, t (3,) float64 metres), mapping
    reference-frame points into that camera. extra: other top-level keys of the rig file;
    camera_extra: other keys of each camera entry. Both are written back unchanged.
    roles: which camera plays which part for a depth fitter ({"mono": name, "realsense":
    name}), set by :meth:`pair`; not part of the rig file.
    """

    cameras: dict[str, Camera]
    poses: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    reference: str | None = None
    extra: dict = field(default_factory=dict)
    camera_extra: dict[str, dict] = field(default_factory=dict)
    roles: dict[str, str] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self):
        if not self.cameras:
            raise InputError("a rig needs at least one camera")
        if self.reference is None:
            self.reference = next(iter(self.cameras))
        if self.reference not in self.cameras:
            raise InputError(f"reference camera {self.reference!r} is not among the cameras")
        poses = {}
        for name in self.cameras:
            R, t = self.poses.get(name, (np.eye(3), np.zeros(3)))
            poses[name] = (_check_rotation(R, f"cameras.{name}.R"), _check_t(t))
        self.poses = poses

    # -- geometry ---------------------------------------------------------------------------
    def pose(self, name: str) -> np.ndarray:
        """4x4 matrix mapping reference-frame points into camera ``name``'s frame."""
        R, t = self.poses[self._known(name)]
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        return T

    def transform(self, src: str, dst: str) -> np.ndarray:
        """4x4 matrix mapping points in ``src``'s frame to ``dst``'s frame."""
        return self.pose(dst) @ np.linalg.inv(self.pose(src))

    def baseline(self, a: str, b: str) -> float:
        """Distance between the optical centres of cameras a and b, in metres."""
        return float(np.linalg.norm(self.transform(a, b)[:3, 3]))

    def __getitem__(self, name: str) -> Camera:
        return self.cameras[self._known(name)]

    def _known(self, name: str) -> str:
        if name not in self.cameras:
            raise InputError(
                f"the rig has no camera named {name!r}; it has {', '.join(self.cameras)}"
            )
        return name

    def pair(self, mono: str = "mono", realsense: str = "realsense") -> Rig:
        """The two cameras a depth fitter uses, by their names in this rig.

        Returns a two-camera rig: ``mono`` is its reference (pose identity), ``realsense`` (the
        RealSense camera the depth lies on: its colour camera, or its depth camera) keeps its
        pose relative to ``mono``; both keep their names, and ``roles`` says which is which,
        so every fitter works whatever the cameras are called.
        """
        if mono == realsense:
            raise InputError(
                f"mono and realsense must name two different cameras, got {mono!r} twice"
            )
        T = self.transform(mono, realsense)
        return Rig(
            {mono: self[mono], realsense: self[realsense]},
            {realsense: (T[:3, :3], T[:3, 3])},
            reference=mono,
            roles={"mono": mono, "realsense": realsense},
        )

    def role(self, role: str) -> str:
        """The name of the camera playing ``role`` ("mono" or "realsense"): the one :meth:`pair`
        named, else the camera called ``role`` itself (rigs built with those names)."""
        name = self.roles.get(role, role)
        if name not in self.cameras:
            raise InputError(
                f"the rig has no {role} camera (cameras: {', '.join(self.cameras)}); pass "
                f"rig.pair(mono=NAME, realsense=NAME) to say which camera is which"
            )
        return name

    def with_camera(self, name: str, camera: Camera, R=None, t=None) -> Rig:
        """A copy with camera ``name`` added or replaced (pose identity unless given)."""
        cams = dict(self.cameras)
        cams[name] = camera
        poses = dict(self.poses)
        poses[name] = (np.eye(3) if R is None else R, np.zeros(3) if t is None else t)
        return Rig(cams, poses, self.reference, dict(self.extra), dict(self.camera_extra))

    # -- file I/O ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        cams = {}
        for name, cam in self.cameras.items():
            d = cam.to_dict()
            if name != self.reference or not _is_identity(*self.poses[name]):
                R, t = self.poses[name]
                d["R"] = [[float(v) for v in row] for row in R]
                d["t"] = [float(v) for v in t]
            d.update(self.camera_extra.get(name, {}))
            cams[name] = d
        return {"version": RIG_VERSION, "reference": self.reference, "cameras": cams, **self.extra}

    def save(self, path) -> Path:
        """Write the rig file (YAML, version 1) atomically. Returns the path."""
        from ._atomic import atomic_write_text

        return atomic_write_text(path, self.to_yaml())

    def to_yaml(self) -> str:
        """The rig file's text (YAML, version 1), as :meth:`save` writes it."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=None)

    @classmethod
    def from_dict(cls, data, source: str = "rig file") -> Rig:
        """Build a Rig from a parsed rig file, raising one clear sentence per problem."""
        if not isinstance(data, dict):
            raise RigkitError(f"{source} is empty or not a YAML mapping")
        if "version" not in data:
            raise RigkitError(f"{source}: the key 'version' is missing (expected version: 1)")
        if data["version"] != RIG_VERSION:
            raise RigkitError(
                f"{source}: unknown version {data['version']!r}; this rigkit reads version 1"
            )
        cams = data.get("cameras")
        if not isinstance(cams, dict) or not cams:
            raise RigkitError(f"{source}: 'cameras' is missing or empty")
        ref = data.get("reference", next(iter(cams)))
        if ref not in cams:
            raise RigkitError(f"{source}: reference {ref!r} is not one of the cameras")
        cameras, poses, camera_extra = {}, {}, {}
        for name, entry in cams.items():
            where = f"{source}: cameras.{name}"
            if not isinstance(entry, dict):
                raise RigkitError(f"{where} must be a mapping")
            for key in ("width", "height", "K"):
                if key not in entry:
                    raise RigkitError(f"{where}.{key} is missing")
            for key in ("width", "height"):
                v = entry[key]
                if not isinstance(v, int) or isinstance(v, bool) or v <= 0:
                    raise RigkitError(f"{where}.{key} must be a positive integer, got {v!r}")
            try:
                cameras[name] = Camera(
                    entry["width"], entry["height"], entry["K"], entry.get("dist") or []
                )
            except (InputError, ValueError, TypeError) as exc:
                raise RigkitError(f"{where}: {exc}") from None
            if name != ref and ("R" not in entry or "t" not in entry):
                raise RigkitError(f"{where} needs R and t (its pose relative to {ref!r})")
            try:
                R = _check_rotation(entry.get("R", np.eye(3)), "R")
                t = _check_t(entry.get("t", np.zeros(3)))
            except InputError as exc:
                raise RigkitError(f"{where}.{exc}") from None
            if name == ref and not _is_identity(R, t, tol=1e-9):
                raise RigkitError(f"{where} is the reference, so its R and t must be the identity")
            poses[name] = (R, t)
            camera_extra[name] = {k: v for k, v in entry.items() if k not in _CAMERA_KEYS}
        extra = {k: v for k, v in data.items() if k not in ("version", "reference", "cameras")}
        return cls(cameras, poses, ref, extra, camera_extra)

    @classmethod
    def load(cls, path) -> Rig:
        """Read a rig file (version 1 YAML) or an OpenCV FileStorage camera file.

        An OpenCV file (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
        ``image_height``) becomes a one-camera rig named after the file stem.
        """
        path = Path(path)
        if path.is_dir():
            raise RigkitError(f"rig file {path} is a folder, not a file")
        if not path.is_file():
            raise RigkitError(f"rig file {path} does not exist")
        text = path.read_text(errors="replace")
        if text.lstrip().startswith("%YAML"):
            from .calibfile import read_opencv_camera

            return cls({path.stem: read_opencv_camera(path)})
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            where = f" at line {mark.line + 1}" if mark else ""
            raise RigkitError(f"rig file {path} is not valid YAML{where}") from None
        return cls.from_dict(data, source=f"rig file {path}")


def _check_rotation(R, name: str) -> np.ndarray:
    try:
        R = np.asarray(R, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a 3x3 list of numbers") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise InputError(f"{name} must be a finite 3x3 matrix, got shape {R.shape}")
    # 1e-6 admits rotations printed with 7+ significant digits and nothing that is really off.
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise InputError(f"{name} is not a rotation (it must be orthonormal with determinant +1)")
    return R


def _check_t(t) -> np.ndarray:
    try:
        t = np.asarray(t, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise InputError("t must be a list of 3 numbers (metres)") from None
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InputError("t must be 3 finite numbers (metres)")
    return t


def _is_identity(R, t, tol: float = 0.0) -> bool:
    return bool(np.abs(R - np.eye(3)).max() <= tol and np.abs(t).max() <= tol)
