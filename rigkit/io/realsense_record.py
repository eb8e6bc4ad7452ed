"""Write RealSense recordings from arrays, through pyrealsense2's own recorder.

No RealSense is needed: a ``software_device`` with a depth and a colour sensor (and optionally
the two infrared imagers) carries the given intrinsics, extrinsics and depth units, and
``rs.recorder`` wraps it. pyrealsense2 2.59's recorder writes rosbag2 SQLite and accepts only a
``.db3`` path. The tests and ``benchmarks/bag_throughput.py`` build their recordings with this.
"""

from __future__ import annotations

import gc
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..camera import Camera
from ..errors import RigkitError
from .realsense_calib import extrinsics_from_pose
from .realsense_frames import metres_to_z16


def _intrinsics(rs, cam: Camera):
    if cam.dist.size not in (0, 5):
        raise RigkitError("a recorded stream needs 0 or 5 distortion coefficients (Brown-Conrady)")
    if cam.K[0, 1] != 0:
        raise RigkitError("librealsense intrinsics have no skew; the camera's K[0, 1] must be 0")
    i = rs.intrinsics()
    i.width, i.height = cam.width, cam.height
    i.fx, i.fy, i.ppx, i.ppy = cam.fx, cam.fy, cam.cx, cam.cy
    i.model = rs.distortion.brown_conrady
    i.coeffs = [float(v) for v in cam.dist] if cam.dist.size else [0.0] * 5
    return i


def _stream(rs, kind, index, uid, fmt, bpp, cam: Camera, fps):
    s = rs.video_stream()
    s.type, s.index, s.uid = kind, index, uid
    s.width, s.height, s.fps, s.bpp, s.fmt = cam.width, cam.height, fps, bpp, fmt
    s.intrinsics = _intrinsics(rs, cam)
    return s


def write_bag(
    path,
    frames: Iterable[dict],
    color: Camera | None,
    depth: Camera | None = None,
    depth_pose=None,
    depth_units: float = 0.001,
    fps: int = 30,
    ir: bool = False,
    ir_baseline: float = 0.05,
    serial: str = "000000000000",
    model: str = "Intel RealSense (rigkit software device)",
    streams: tuple[str, ...] | None = None,
    extrinsics: bool = True,
    pace_s: float = 0.0,
) -> Path:
    """Record ``frames`` to a rosbag2 ``.db3`` file with pyrealsense2's recorder, atomically.

    frames: dicts with "color" (H x W x 3 uint8 BGR), "depth" (h x w float32 metres in the
    depth camera, NaN unknown; 65.535 m is stored as 65535, the z16 maximum), optional "timestamp"
    (ms; default 1000 + i * 1000 / fps) and, when ``ir``, "ir1" / "ir2" (h x w uint8).
    color, depth: the two cameras (Brown-Conrady, 0 or 5 coefficients); depth defaults to
    ``color`` (depth already registered to colour). depth_pose: (R, t) of the depth camera
    relative to colour, ``X_depth = R @ X_color + t`` (default identity). ir: also record
    infrared 1 (at the depth camera) and infrared 2 (``ir_baseline`` metres along +x).
    streams: which of "color", "depth" to record (default both; ("depth",) is a depth-only
    recording, as some D4xx set-ups write). extrinsics=False registers none between streams,
    as in recordings whose extrinsics are missing. pace_s: seconds to wait after each frame.
    librealsense's recorder compresses on its own thread and silently drops frames pushed
    while it is behind: a 300-frame 1280x720 + 1920x1080 recording pushed at full speed kept
    183 to 203 of them on a loaded 2-core machine (waiting for the frames to pass the sensors'
    callbacks did not help).
    """
    from .. import _deps

    rs = _deps.realsense("writing RealSense recordings")
    path = Path(path)
    if path.suffix != ".db3":
        raise RigkitError(f"pyrealsense2 records only .db3 (rosbag2) files, not {path.name}")
    streams = tuple(streams or ("color", "depth"))
    if not set(streams) <= {"color", "depth"} or not (streams or ir):
        raise RigkitError(f"streams must be 'color' and/or 'depth', got {streams!r}")
    depth = depth or color
    cam = color if color is not None else depth
    R, t = depth_pose if depth_pose is not None else (np.eye(3), np.zeros(3))

    dev = rs.software_device()
    dev.register_info(rs.camera_info.serial_number, serial)
    dev.register_info(rs.camera_info.name, model)
    stereo = dev.add_sensor("Stereo Module")
    rgb = dev.add_sensor("RGB Camera") if "color" in streams else None
    stereo.add_read_only_option(rs.option.depth_units, float(depth_units))
    profiles = {}
    if "depth" in streams:
        dp = stereo.add_video_stream(
            _stream(rs, rs.stream.depth, 0, 0, rs.format.z16, 2, depth, fps)
        )
        profiles["depth"] = (stereo, dp, 2)
    if rgb is not None:
        cp = rgb.add_video_stream(_stream(rs, rs.stream.color, 0, 1, rs.format.bgr8, 3, cam, fps))
        profiles["color"] = (rgb, cp, 3)
    if extrinsics and {"color", "depth"} <= set(profiles):
        rot, tr = extrinsics_from_pose(R, t)
        ext = rs.extrinsics()
        ext.rotation, ext.translation = rot, tr
        cp.register_extrinsics_to(dp, ext)
    if ir:
        for name, idx, uid in (("ir1", 1, 2), ("ir2", 2, 3)):
            p = stereo.add_video_stream(
                _stream(rs, rs.stream.infrared, idx, uid, rs.format.y8, 1, depth, fps)
            )
            if extrinsics and "depth" in profiles:
                e = rs.extrinsics()
                e.rotation = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
                e.translation = [0.0, 0.0, 0.0] if idx == 1 else [-ir_baseline, 0.0, 0.0]
                dp.register_extrinsics_to(p, e)  # depth is the IR1 imager's frame
            profiles[name] = (stereo, p, 1)

    sensors = [s for s in (stereo, rgb) if any(s is v[0] for v in profiles.values())]
    with atomic_path(path) as tmp:
        tmp.unlink()  # the recorder creates the file itself
        recorder = rs.recorder(str(tmp), dev)
        for sensor in sensors:
            sensor.open([p for s, p, _ in profiles.values() if s is sensor])
        sink = rs.frame_queue(1)
        for sensor in sensors:
            sensor.start(sink)
        try:
            for n, fr in enumerate(frames):
                ts = float(fr.get("timestamp", 1000.0 + n * 1000.0 / fps))
                for name, (sensor, prof, bpp) in profiles.items():
                    pix = fr[name]
                    if name == "depth":
                        pix = metres_to_z16(pix, depth_units)
                    _push(rs, sensor, prof, np.ascontiguousarray(pix), bpp, ts, n + 1, depth_units)
                if pace_s:
                    time.sleep(pace_s)
        finally:
            for sensor in sensors:
                sensor.stop()
                sensor.close()
            del recorder, sink
            gc.collect()  # the recorder finalises the file when it is destroyed
    return path


def _push(rs, sensor, profile, pixels, bpp, timestamp, number, units) -> None:
    f = rs.software_video_frame()
    f.pixels = pixels
    f.bpp = bpp
    f.stride = pixels.shape[1] * bpp
    f.timestamp = timestamp
    f.domain = rs.timestamp_domain.hardware_clock
    f.frame_number = number
    f.profile = profile.as_video_stream_profile()
    if bpp == 2:
        f.depth_units = units
    sensor.on_video_frame(f)
