"""RealSense recordings and devices through pyrealsense2: frames, depth units, factory calibration.

(Over the ~400-line guide, at about 440: ``Recording`` and ``open_recording`` share one
pyrealsense2 playback session, its sensors and its context; the pure-array parts already live in
``realsense_frames``, ``realsense_calib`` and ``realsense_device``.)

What pyrealsense2 2.59 plays (``load_device`` / ``config.enable_device_from_file`` pick the reader
by the file extension):
  ``.db3``  rosbag2 SQLite, what 2.59's ``rs.recorder`` and the RealSense Viewer write now.
  ``.bag``  ROS1 bags of older RealSense tools, read by the legacy reader still built in.
Any other extension is refused here with one sentence. :func:`open_recording` is the entry
point: it tells librealsense's files from ROS bags of the realsense2_camera node (read by
``rigkit.io.ros_bag`` through rosbags) by their topics.

Frames come out as :class:`RealSenseFrame`: BGR colour and depth in metres, paired by nearest
timestamp (rigkit pairs them itself: the pipeline syncer's first framesets can hold colour only,
and during playback it repeats stale frames), with depth aligned to colour by
  "rs"      librealsense's ``rs.align`` (it writes the depth camera's z and ignores the colour
            camera's distortion),
  "rigkit"  the ``aligner`` callable given to ``frames`` (rigkit's own z-buffered reprojection:
            ``rigkit.fit.align.depth_aligner()``) with the factory or a given rig's calibration:
            this layer plays frames and never builds a method itself,
  "none"    no alignment (depth stays in the depth camera's grid),
  "auto"    none when the depth stream is already registered to colour (same intrinsics,
            identity extrinsics), else "rs".
pyrealsense2 is imported only inside functions, through :func:`rigkit._deps.realsense`.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import RigkitError
from ..rig import Rig
from .realsense_device import (
    _depth_units,
    _device_info,
    _rs,
    device_rig,
    list_devices,
    open_device,
    rig_from_profiles,
    stream_profiles,
)
from .realsense_frames import (
    MAX_DEPTH_M,
    RealSenseFrame,
    RecordingBase,
    captured_stderr,
    color_to_bgr,
    depth_to_metres,
    enum_name,
    frame_depth_units,
    pair_nearest,
)

log = logging.getLogger(__name__)

BAG_EXTS = (".db3", ".bag")
ALIGN_MODES = ("auto", "rs", "rigkit", "none")
_READ_TIMEOUT_S = 10.0  # longest silence from a playback that is not finished


_CONTEXTS = threading.local()


def _context(rs):
    """This thread's librealsense context, kept between recordings: destroying a process's
    last context tears down its backend, about 110 ms (measured), which every ``Recording()``
    and every playback paid, so opening a recording cost three times what pyrealsense2's own
    pipeline start does (``benchmarks/bag_throughput.py --long``). One per thread, so that
    threads playing recordings at once never share one."""
    kept = getattr(_CONTEXTS, "kept", None)
    if kept is None or kept[0] is not rs:  # another module object: a test's stand-in
        kept = _CONTEXTS.kept = (rs, rs.context())
    return kept[1]


def check_bag_path(path) -> Path:
    """The recording path, or a RigkitError saying why pyrealsense2 cannot play it."""
    p = Path(path)
    if p.suffix.lower() not in BAG_EXTS:
        raise RigkitError(
            f"{p} is not a RealSense recording: rigkit plays .db3 and .bag (librealsense's own, "
            "or ROS bags of realsense2_camera), .mcap and rosbag2 folders"
        )
    if not p.is_file():
        raise RigkitError(f"recording {p} does not exist")
    return p


class Recording(RecordingBase):
    """A RealSense recording (.db3 or .bag) opened for its streams, calibration and frames.

    ``Recording(path)`` reads the stream list and factory calibration at once (raising one clear
    sentence for a missing, corrupt or unsupported file); :meth:`frames` plays it back. Use as
    a context manager, or call :meth:`close`.
    """

    def __init__(self, path):
        self.path = check_bag_path(path)
        rs = _rs("reading RealSense recordings")
        # Read everything static now and let the device go: each playback loads its own, so
        # nothing stays open between calls and a Recording needs no explicit close.
        ctx = _context(rs)
        # librealsense prints its reader's complaints to fd 2 itself; they go into the
        # sentence instead (no rigkit thread that prints runs yet when a recording is opened)
        with captured_stderr() as raw:
            try:
                device = ctx.load_device(str(self.path))
            except RuntimeError as exc:
                device, why = None, str(exc)
        if device is None:
            lines = [ln.strip() for ln in raw[0].splitlines() if ln.strip()]
            # the first line, without its "Error:" (the rest names librealsense's C++ sources)
            noise = " ".join(lines[0].removeprefix("Error:").split()) if lines else ""
            extra = f" (librealsense: {noise[:200]})" if noise and noise not in why else ""
            raise RigkitError(
                f"pyrealsense2 cannot open recording {self.path}, which may be damaged: "
                f"{why}{extra}"
            )
        profiles: dict = {}
        self.lacks: list[str] = []  # one sentence per thing a fit or rig may miss
        self._rig, self._rig_error = None, None
        try:
            self.info = _device_info(rs, device)
            profiles = stream_profiles(device)
            self.depth_units = _depth_units(rs, device)
            self.fps = {name: int(vp.fps()) for name, vp in profiles.items()}
            extra = {"source": {"recording": self.path.name, **self.info}}
            if self.depth_units is not None:
                extra["source"]["depth_units"] = self.depth_units
            for need, what in (("realsense", "colour"), ("realsense_depth", "depth")):
                if need not in profiles:
                    self.lacks.append(f"it has no {what} stream")
            # The factory rig is built now (the profiles die with the device) but a failure
            # waits until rig() is called: a fit with the user's own rig may never need it.
            try:
                if profiles:
                    self._rig = rig_from_profiles(profiles, extra, self.lacks)
            except RigkitError as exc:
                self._rig_error = str(exc)
        except BaseException as exc:
            # an error while reading wins: unloading must not replace it with its own
            profiles.clear()
            try:
                ctx.unload_device(str(self.path))
            except RuntimeError:
                pass
            if isinstance(exc, RuntimeError):  # pyrealsense2's own: say which file, in one line
                raise RigkitError(f"pyrealsense2 cannot read {self.path}: {exc}") from None
            raise
        profiles.clear()  # the profiles die with the device
        ctx.unload_device(str(self.path))
        self.stats: dict = {}

    @property
    def streams(self) -> list[str]:
        """Rig camera names of the streams recorded ("realsense", "realsense_depth", ...)."""
        return list(self.fps)

    def frame_period_ms(self) -> float:
        """The longest frame period among the colour and depth streams, milliseconds."""
        rates = [self.fps[n] for n in ("realsense", "realsense_depth") if self.fps.get(n)]
        return 1000.0 / min(rates) if rates else 1000.0 / 30

    def depth_registered(self, tol: float = 1e-9) -> bool:
        """True when the depth stream already lies in the colour camera's pixel grid."""
        if not {"realsense", "realsense_depth"} <= set(self.fps) or self._rig is None:
            return False
        rig = self._rig
        if not {"realsense", "realsense_depth"} <= set(rig.cameras):
            return False
        T = rig.transform("realsense_depth", "realsense")
        return rig["realsense"] == rig["realsense_depth"] and np.abs(T - np.eye(4)).max() <= tol

    def frames(
        self,
        align: str = "auto",
        rig: Rig | None = None,
        max_skew_ms: float | None = None,
        color: bool = True,
        max_depth: float | None = MAX_DEPTH_M,
        aligner=None,
        start_ms: float = 0.0,
        decode: bool = True,
    ) -> Iterator[RealSenseFrame]:
        """Play the recording once, as fast as it decodes, yielding colour + paired depth.

        align: one of ALIGN_MODES (see the module docstring). rig: for align="rigkit", a rig
        with cameras ``realsense`` and ``realsense_depth`` (default: the factory calibration).
        aligner: for align="rigkit", ``aligner(color, depth, pair) -> depth`` on the colour
        camera's pixels (``rigkit.fit.align.depth_aligner()``), pair = ``rig.pair(mono=
        "realsense", realsense="realsense_depth")``.
        max_skew_ms: drop colour frames with no depth this close in time (default: one frame
        period of the slower stream, :meth:`frame_period_ms`: at 6 fps a colour frame can lie
        more than half a period from every depth frame). color=False plays the depth stream
        alone (about half the decoding): one frame per depth frame, ``color`` None, its own
        time and number, depth in the depth camera's grid. max_depth: metres beyond which
        depth is unknown (65535 always is). Counts land in ``self.stats``; ``stats["nearest_
        unpaired"]`` holds the smallest skew of a dropped colour frame and the two frames.
        start_ms: seek this many ms past the recording's start before playing (a part of a
        recording: the frames from about there on, a frame or so earlier). decode=False: the
        frames' times and numbers only (``color`` and ``depth`` None, no alignment): the
        pairing of a cluster's client, which leaves the pixels to its workers.
        """
        if align not in ALIGN_MODES:
            raise RigkitError(f"align must be one of {', '.join(ALIGN_MODES)}, got {align!r}")
        self._max_depth = max_depth
        self._start_ms = float(start_ms)
        self._decode = bool(decode)
        if not color:
            yield from self._depth_only()
            return
        for need, what in (("realsense", "colour"), ("realsense_depth", "depth")):
            if need not in self.fps:
                raise RigkitError(
                    f"{self.path.name} has no {what} stream (it has: "
                    f"{', '.join(self.streams) or 'none'}); rigkit needs colour and depth"
                )
        registered = self.depth_registered()
        if align == "auto":
            align = "none" if registered else "rs"
        if max_skew_ms is None:
            max_skew_ms = self.frame_period_ms()
        aligner = _make_aligner(align if decode else "none", self, rig, max_depth, aligner)
        self.stats = {"color": 0, "depth": 0, "pairs": 0, "align": align, "max_skew_ms": 0.0}
        self.stats["window_ms"] = float(max_skew_ms)
        for c, d, skew in pair_nearest(self._events(), max_skew_ms, self._note_drop):
            depth = aligner(c, d)
            units = frame_depth_units(d[0], self.depth_units)
            self.stats["pairs"] += 1
            self.stats["max_skew_ms"] = max(self.stats["max_skew_ms"], abs(skew))
            yield RealSenseFrame(
                color=c[1],
                depth=depth,
                timestamp=c[0].get_timestamp(),
                frame_number=int(c[0].get_frame_number()),
                depth_timestamp=d[0].get_timestamp(),
                depth_frame_number=int(d[0].get_frame_number()),
                depth_units=float(units),
                domain=enum_name(c[0].get_frame_timestamp_domain()),
                aligned=align != "none" or registered,
            )
        self.stats["dropped"] = self.stats["color"] - self.stats["pairs"]

    @staticmethod
    def _frame_number(payload) -> int:
        return int(payload[0].get_frame_number())

    def _depth_only(self) -> Iterator[RealSenseFrame]:
        if "realsense_depth" not in self.fps:
            raise RigkitError(
                f"{self.path.name} has no depth stream (it has: {', '.join(self.streams)})"
            )
        self.stats = {"color": 0, "depth": 0, "pairs": 0, "align": "none", "max_skew_ms": 0.0}
        registered = self.depth_registered()
        for _, t, (f, depth) in self._events(kinds=("depth",)):
            self.stats["pairs"] += 1
            yield RealSenseFrame(
                color=None,
                depth=depth,
                timestamp=t,
                frame_number=int(f.get_frame_number()),
                depth_timestamp=t,
                depth_frame_number=int(f.get_frame_number()),
                depth_units=float(frame_depth_units(f, self.depth_units)),
                domain=enum_name(f.get_frame_timestamp_domain()),
                aligned=registered,
            )
        self.stats["dropped"] = 0

    def _events(self, kinds=("color", "depth")):
        """Each colour / depth frame once, in file order: ("color"|"depth", ms, payload).

        The sensors of a freshly loaded playback device are started while it is paused and in
        non-real-time mode, and hand frames to a small blocking queue: the playback waits for
        rigkit instead of dropping frames. (``rs.pipeline`` with ``enable_device_from_file``
        starts playing in real time before ``set_real_time(False)`` can be called, and on a
        short recording it drops the first frames.)
        """
        import datetime
        import threading
        import time
        from collections import deque

        rs = _rs()
        ctx = _context(rs)
        try:
            device = ctx.load_device(str(self.path))
        except RuntimeError as exc:
            raise RigkitError(f"pyrealsense2 cannot play {self.path}: {exc}") from None
        playback = device.as_playback()
        playback.set_real_time(False)
        playback.pause()
        buf: deque = deque()
        cond = threading.Condition()
        state = {"running": True, "cap": None, "ended": False}  # cap None: never block

        def on_status(status):  # wakes the reader at once instead of polling for the end
            if state["cap"] and enum_name(status) == "stopped":
                with cond:
                    state["ended"] = True
                    cond.notify_all()

        def on_frame(f):
            f.keep()
            with cond:  # block the playback while rigkit is behind: it then never drops frames
                while state["running"] and state["cap"] and len(buf) >= state["cap"]:
                    cond.wait(0.1)
                buf.append(f)
                cond.notify_all()

        started = []
        for sensor in device.query_sensors():
            profs = [
                p
                for p in sensor.get_stream_profiles()
                if enum_name(p.stream_type()) in kinds and p.stream_index() == 0
            ]
            if profs:
                sensor.open(profs)
                started.append(sensor)
        for sensor in started:
            sensor.start(on_frame)
        # Sensors start one after another and the first start already plays, so rewind once
        # all listen, and drop what came before. (Pausing before the first start has no effect,
        # and resume() holds the GIL while it waits for a callback, hence no cap until then.)
        playback.pause()
        playback.seek(datetime.timedelta(milliseconds=getattr(self, "_start_ms", 0.0)))
        with cond:
            buf.clear()
        playback.resume()
        with cond:
            state["cap"] = 4
        playback.set_status_changed_callback(on_status)
        units = self.depth_units or 0.001
        quiet_since = time.monotonic()
        try:
            while True:
                with cond:
                    if not buf and not state["ended"]:
                        cond.wait(0.1)
                    f = buf.popleft() if buf else None
                    cond.notify_all()
                if f is None:
                    if state["ended"] or enum_name(playback.current_status()) == "stopped":
                        with cond:
                            if not buf:
                                self.stats["ended"] = True  # played to the end
                                return
                        continue
                    if time.monotonic() - quiet_since > _READ_TIMEOUT_S:
                        raise RigkitError(f"playback of {self.path} stalled")
                    continue
                quiet_since = time.monotonic()
                kind = enum_name(f.get_profile().stream_type())
                self.stats[kind] += 1
                if not getattr(self, "_decode", True):
                    payload = (f, None)
                elif kind == "color":
                    payload = (f, color_to_bgr(f))
                else:
                    du = frame_depth_units(f, units)
                    payload = (f, depth_to_metres(f, du, getattr(self, "_max_depth", MAX_DEPTH_M)))
                yield kind, f.get_timestamp(), payload
        finally:
            with cond:
                state["running"] = False
                buf.clear()
                cond.notify_all()
            release_sensors(started)
            try:
                ctx.unload_device(str(self.path))
            except RuntimeError:
                pass


def release_sensors(sensors) -> None:
    """Stop, then close, each started sensor. Each call has its own guard: a sensor whose
    ``stop`` fails (the playback already ended) must still be closed, and one failing sensor
    must not leave the others open."""
    for sensor in sensors:
        for step in (sensor.stop, sensor.close):
            try:
                step()
            except RuntimeError:
                pass


def _db3s(p: Path):
    return p.glob("*.db3") if p.is_dir() else ()


def open_recording(path, topics: dict | None = None):
    """A recording opened for playback, whichever tool wrote it.

    librealsense's own files (``/device_N/...`` topics, .db3 or .bag) play through
    pyrealsense2 as a :class:`Recording`; ROS bags of the realsense2_camera node (.bag, .db3,
    .mcap, a rosbag2 folder) through rosbags as a ``ros_bag.RosRecording``. topics: {kind:
    topic} overrides for ROS bags (kind: color, depth, color_info, depth_info).
    """
    from .bag_check import check_sqlite
    from .ros_bag import RosRecording, bag_flavour, is_ros_path, librealsense_topics

    p = Path(path)
    counts: dict = {}
    for db in [p] if p.suffix.lower() == ".db3" and p.is_file() else sorted(_db3s(p)):
        # damage is reported as damage, not as frames that do not pair
        counts.update(check_sqlite(db) or {})
    if is_ros_path(p):
        return RosRecording(p, topics)
    p = check_bag_path(p)
    if librealsense_topics(counts):
        # a .db3's topics, read by the check, already say it is librealsense's (what
        # bag_flavour would find: rosbags' own open parses its metadata, 11 ms of a 70 ms open)
        flavour = "librealsense"
    else:
        flavour = bag_flavour(p)  # one sentence when it is a bag of neither kind
    if flavour == "ros":
        return RosRecording(p, topics)
    if topics:
        raise RigkitError(f"--topic applies to ROS bags; {p.name} is a librealsense recording")
    rec = Recording(p)  # librealsense's, or unreadable by rosbags: pyrealsense2 says why
    rec.recorded = librealsense_counts(counts)
    return rec


def librealsense_counts(topic_counts: dict) -> dict:
    """{"color": n, "depth": n}: the image messages of a librealsense rosbag2 file's first
    colour and depth streams, from {topic name: message count} (``bag_check.check_sqlite``)."""
    import re

    out = {}
    for topic, n in topic_counts.items():
        m = re.fullmatch(r"/device_\d+/sensor_\d+/(Color|Depth)_0/image/data(/\w+)?", topic)
        if m:
            kind = "color" if m.group(1) == "Color" else "depth"
            out[kind] = out.get(kind, 0) + n
    return out


def _make_aligner(mode: str, rec, rig: Rig | None, max_depth=MAX_DEPTH_M, aligner=None):
    """A function (colour payload, depth payload) -> depth array, for one alignment mode;
    "rigkit" runs the given ``aligner(color, depth, pair)``."""
    if mode == "none":
        return lambda c, d: d[1]
    if mode == "rs":
        return _RsAlign(max_depth)
    if aligner is None:
        raise RigkitError(
            f"aligning the depth of {rec.path.name} to colour by rigkit needs an aligner: pass "
            "aligner=rigkit.fit.align.depth_aligner(), or use align='rs'"
        )
    rig = rig if rig is not None and "realsense_depth" in rig.cameras else rec.rig()
    pair = rig.pair(mono="realsense", realsense="realsense_depth")
    return lambda c, d: aligner(c[1], d[1], pair)


class _RsAlign:
    """rs.align on a (depth, colour) pair: a processing block composes the two frames into the
    frameset that rs.align wants, since rigkit pairs frames itself."""

    def __init__(self, max_depth=MAX_DEPTH_M):
        rs = _rs()
        self._max_depth = max_depth
        self._pair: list = []
        self._queue = rs.frame_queue(2, keep_frames=True)
        self._composer = rs.processing_block(self._compose)
        self._composer.start(self._queue)
        self._align = rs.align(rs.stream.color)

    def _compose(self, frame, source):
        source.frame_ready(source.allocate_composite_frame(self._pair))

    def __call__(self, c, d) -> np.ndarray:
        self._pair = [d[0], c[0]]
        self._composer.invoke(d[0])
        frameset = self._queue.wait_for_frame(5000).as_frameset()
        aligned = self._align.process(frameset).get_depth_frame()
        # rs.align keeps the nearest of the depth pixels landing on a colour pixel, so 65535
        # and too-far pixels win only where nothing else lands: dropping them after is exact.
        return depth_to_metres(aligned, aligned.get_units(), self._max_depth)


__all__ = [
    "ALIGN_MODES",
    "BAG_EXTS",
    "RealSenseFrame",
    "Recording",
    "check_bag_path",
    "open_recording",
    "device_rig",
    "list_devices",
    "open_device",
    "rig_from_profiles",
    "stream_profiles",
]
