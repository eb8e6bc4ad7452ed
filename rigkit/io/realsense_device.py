"""RealSense devices and their stream profiles: the factory calibration as a Rig, device lookup.

Used by recordings (``rigkit.io.realsense``) and live capture (``rigkit.io.realsense_live``).
The functions only call the pyrealsense2 device / sensor / profile methods they name, so tests
can hand them stand-ins; pyrealsense2 itself is imported only inside :func:`_rs`.
"""

from __future__ import annotations

import numpy as np

from ..errors import RigkitError
from ..rig import Rig
from .realsense_calib import camera_from_intrinsics, pose_from_extrinsics
from .realsense_frames import enum_name

# rig camera name of each (stream, index); IR index 0 is the single IR imager of SR300/L500
CAMERA_NAMES = {
    ("color", 0): "realsense",
    ("depth", 0): "realsense_depth",
    ("infrared", 0): "realsense_ir1",
    ("infrared", 1): "realsense_ir1",
    ("infrared", 2): "realsense_ir2",
}


def _rs(why: str = "RealSense support"):
    from .. import _deps

    return _deps.realsense(why)


def stream_profiles(device, sizes: dict | None = None) -> dict:
    """Rig camera name -> the video stream profile to describe, for each stream a device has.

    A recording has one profile per stream. A live device has many: the default one is taken,
    or the one matching ``sizes[name] = (width, height)``.
    """
    found: dict = {}
    for sensor in device.query_sensors():
        for prof in sensor.get_stream_profiles():
            key = (enum_name(prof.stream_type()), prof.stream_index())
            name = CAMERA_NAMES.get(key)
            if name is None or not prof.is_video_stream_profile():
                continue
            vp = prof.as_video_stream_profile()
            want = (sizes or {}).get(name)
            size = (vp.width(), vp.height())
            score = (want is None or size == tuple(want), prof.is_default())
            if name not in found or score > found[name][0]:
                found[name] = (score, vp)
    for name, want in (sizes or {}).items():
        if name in found and not found[name][0][0]:
            raise RigkitError(f"the {name} stream offers no {want[0]}x{want[1]} profile")
    return {name: vp for name, (_, vp) in found.items()}


def rig_from_profiles(profiles: dict, extra: dict | None = None, lacks: list | None = None) -> Rig:
    """The factory calibration of ``profiles`` (name -> video stream profile) as a Rig.

    The colour camera ``realsense`` is the reference when present (else the depth camera); each
    camera's pose is the librealsense extrinsics from the reference to it
    (``X_cam = R @ X_ref + t``, the rotation read column-major), or the inverse of the
    extrinsics back from it. A stream with neither (recordings can lack them) is left out of
    the rig, and one sentence saying so is appended to ``lacks`` when given.
    """
    if not profiles:
        raise RigkitError("the RealSense source has no colour, depth or infrared stream")
    ref = "realsense" if "realsense" in profiles else next(iter(sorted(profiles)))
    cams, poses, camera_extra = {}, {}, {}
    for name, vp in profiles.items():
        pose = None
        if name != ref:
            pose = _pose_between(profiles[ref], vp)
            if pose is None:
                if lacks is not None:
                    lacks.append(
                        f"it holds no extrinsics between {ref} and {name}, so {name} is left "
                        "out of the rig"
                    )
                continue
            poses[name] = pose
        i = vp.get_intrinsics()
        cam, meta = camera_from_intrinsics(
            i.width, i.height, i.fx, i.fy, i.ppx, i.ppy, enum_name(i.model), i.coeffs
        )
        cams[name] = cam
        meta["rs_stream"] = f"{enum_name(vp.stream_type())}{vp.stream_index()}"
        meta["rs_format"] = enum_name(vp.format())
        meta["rs_fps"] = int(vp.fps())
        camera_extra[name] = meta
    order = [ref] + sorted(n for n in cams if n != ref)
    return Rig(
        {n: cams[n] for n in order},
        poses,
        reference=ref,
        extra=dict(extra or {}),
        camera_extra=camera_extra,
    )


def _pose_between(ref_profile, profile):
    """(R, t) with ``X_profile = R @ X_ref + t`` from librealsense's extrinsics in either
    direction, or None when the source has neither (librealsense raises RuntimeError)."""
    try:
        e = ref_profile.get_extrinsics_to(profile)
        return pose_from_extrinsics(e.rotation, e.translation)
    except RuntimeError:
        pass
    try:
        e = profile.get_extrinsics_to(ref_profile)
    except RuntimeError:
        return None
    R, t = pose_from_extrinsics(e.rotation, e.translation)
    return R.T, -R.T @ np.asarray(t)


def _device_info(rs, device) -> dict:
    out = {}
    for key, info in (
        ("serial", "serial_number"),
        ("model", "name"),
        ("firmware", "firmware_version"),
    ):
        ci = getattr(rs.camera_info, info)
        if device.supports(ci):
            out[key] = device.get_info(ci)
    return out


def _depth_units(rs, device) -> float | None:
    for sensor in device.query_sensors():
        if sensor.supports(rs.option.depth_units):
            return float(sensor.get_option(rs.option.depth_units))
    return None


def list_devices() -> list[dict]:
    """The connected RealSense devices: [{"serial", "model", "firmware"}, ...]."""
    rs = _rs("talking to a RealSense camera")
    return [_device_info(rs, d) for d in rs.context().query_devices()]


def open_device(serial: str | None = None, rs=None):
    """The connected device with ``serial`` (or the only one), else a clear RigkitError."""
    rs = rs or _rs("talking to a RealSense camera")
    devices = list(rs.context().query_devices())
    if not devices:
        raise RigkitError("no RealSense device is connected")
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if serial is None:
        if len(devices) > 1:
            raise RigkitError(
                f"{len(devices)} RealSense devices are connected ({', '.join(serials)}); "
                "choose one with --serial"
            )
        return devices[0]
    if serial not in serials:
        raise RigkitError(
            f"no RealSense device with serial {serial} is connected (found: {', '.join(serials)})"
        )
    return devices[serials.index(serial)]


def device_rig(serial: str | None = None, sizes: dict | None = None, rs=None) -> Rig:
    """Factory calibration of a connected device's streams (default profiles, or ``sizes``)."""
    rs = rs or _rs("talking to a RealSense camera")
    dev = open_device(serial, rs)
    extra = {"source": _device_info(rs, dev)}
    units = _depth_units(rs, dev)
    if units is not None:
        extra["source"]["depth_units"] = units
    return rig_from_profiles(stream_profiles(dev, sizes), extra)
