"""Live capture: a RealSense pipeline and a mono VideoCapture, paired by host arrival time.

Untested on hardware (no RealSense or webcam is attached to the machines rigkit is built on):
the tests drive these classes with a fake pyrealsense2 module and a fake VideoCapture that
follow the documented APIs. Both streams are stamped with the host clock when a frame reaches
rigkit, because a webcam offers no clock shared with the RealSense; the RealSense's own
timestamps are written beside them.
"""

from __future__ import annotations

import csv
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import RigkitError
from .realsense_device import CAMERA_NAMES, _rs, open_device, rig_from_profiles
from .realsense_frames import RealSenseFrame, color_to_bgr, depth_to_metres, enum_name


def _now_ms() -> float:
    return time.time() * 1000.0


class LiveRealSense:
    """A connected RealSense streaming colour (bgr8) and depth (z16), depth aligned by rs.align.

    serial: the device (default: the only one connected); size: (width, height) of both streams;
    rs: the pyrealsense2 module (tests pass a stand-in); clock: host time in ms.
    """

    def __init__(self, serial=None, size=(640, 480), fps: int = 30, rs=None, clock=_now_ms):
        self._rs = rs = rs or _rs("capturing from a RealSense")
        self._clock = clock
        dev = open_device(serial, rs)
        self.serial = dev.get_info(rs.camera_info.serial_number)
        cfg = rs.config()
        cfg.enable_device(self.serial)
        w, h = size
        cfg.enable_stream(rs.stream.color, w, h, rs.format.bgr8, fps)
        cfg.enable_stream(rs.stream.depth, w, h, rs.format.z16, fps)
        self._pipe = rs.pipeline()
        try:
            self._profile = self._pipe.start(cfg)
        except RuntimeError as exc:
            raise RigkitError(
                f"the RealSense {self.serial} cannot stream colour and depth at {w}x{h} "
                f"{fps} fps: {exc}"
            ) from None
        self.depth_units = float(self._profile.get_device().first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color)

    def __enter__(self) -> LiveRealSense:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._pipe is not None:
            self._pipe.stop()
            self._pipe = None

    def rig(self):
        """Factory calibration of the streams being captured, as a Rig."""
        profiles = {}
        for prof in self._profile.get_streams():
            name = CAMERA_NAMES.get((enum_name(prof.stream_type()), prof.stream_index()))
            if name and prof.is_video_stream_profile():
                profiles[name] = prof.as_video_stream_profile()
        source = {"serial": self.serial, "depth_units": self.depth_units}
        return rig_from_profiles(profiles, {"source": source})

    def read(self, timeout_ms: int = 5000) -> RealSenseFrame:
        """The next frameset with both streams, depth aligned to colour (rs.align)."""
        for _ in range(100):  # the first framesets can hold colour only
            try:
                fs = self._pipe.wait_for_frames(timeout_ms)
            except RuntimeError:
                raise RigkitError(
                    f"the RealSense {self.serial} sent no frames for {timeout_ms / 1000:g} s"
                ) from None
            host = self._clock()
            fs = self._align.process(fs)
            c, d = fs.get_color_frame(), fs.get_depth_frame()
            if not c or not d:
                continue
            return RealSenseFrame(
                color=color_to_bgr(c),
                depth=depth_to_metres(d, d.get_units() or self.depth_units),
                timestamp=float(c.get_timestamp()),
                frame_number=int(c.get_frame_number()),
                depth_timestamp=float(d.get_timestamp()),
                depth_frame_number=int(d.get_frame_number()),
                depth_units=float(d.get_units() or self.depth_units),
                domain=enum_name(c.get_frame_timestamp_domain()),
                host_time=host,
            )
        raise RigkitError(f"the RealSense {self.serial} never sent colour and depth together")


class MonoCamera:
    """An OpenCV VideoCapture read continuously on a thread, each frame stamped on arrival.

    source: a device index or a URL / file; capture: the VideoCapture class (tests pass a fake).
    Keeps the last ``keep`` frames; :meth:`take_nearest` hands each frame out at most once.
    """

    def __init__(self, source, capture=None, keep: int = 64, clock=_now_ms):
        if capture is None:
            import cv2

            capture = cv2.VideoCapture
        self.source = source
        self._cap = capture(source)
        if not self._cap.isOpened():
            raise RigkitError(f"cannot open the mono camera {source!r} with OpenCV VideoCapture")
        self._clock = clock
        self._frames: deque = deque(maxlen=keep)
        self._cond = threading.Condition()
        self._running = True
        self.failed = False
        self._thread = threading.Thread(target=self._loop, name="rigkit-mono", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        misses = 0
        while self._running:
            ok, img = self._cap.read()
            if not ok or img is None:
                misses += 1
                if misses > 50:  # a finished file or a dead stream
                    self.failed = True
                    break
                time.sleep(0.01)
                continue
            misses = 0
            with self._cond:
                self._frames.append((self._clock(), img))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def take_nearest(self, t_ms: float, wait_ms: float) -> tuple[float, np.ndarray] | None:
        """The buffered frame nearest to ``t_ms``, waiting up to ``wait_ms`` for one at or after
        it; that frame and all older ones leave the buffer. None when no frame came."""
        deadline = time.monotonic() + wait_ms / 1000.0
        with self._cond:
            while not (self._frames and self._frames[-1][0] >= t_ms) and not self.failed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            if not self._frames:
                return None
            best = min(range(len(self._frames)), key=lambda i: abs(self._frames[i][0] - t_ms))
            got = self._frames[best]
            for _ in range(best + 1):
                self._frames.popleft()
            return got

    def __enter__(self) -> MonoCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=2.0)
        self._cap.release()


@dataclass
class CaptureSession:
    """What :func:`capture` wrote: the output folder, one row per pair, pairs skipped."""

    out: Path
    rows: list[dict] = field(default_factory=list)
    skipped: int = 0

    def skews(self) -> np.ndarray:
        return np.array([r["skew_ms"] for r in self.rows], dtype=np.float64)

    def summary(self) -> str:
        s = np.abs(self.skews())
        return (
            f"wrote {len(self.rows)} mono + RealSense pairs to {self.out} (mono/, color/, "
            f"depth/, pairs.csv, realsense.yaml); pairing skew |mono - RealSense| median "
            f"{np.median(s):.1f} ms, max {s.max():.1f} ms; {self.skipped} frame(s) skipped"
        )


def capture(
    realsense,
    mono: MonoCamera,
    out,
    frames: int,
    max_skew_ms: float = 20.0,
    every: int = 1,
    bar=None,
) -> CaptureSession:
    """Record ``frames`` pairs: each RealSense frame with the mono frame nearest in host time.

    realsense: a :class:`LiveRealSense` (or anything with ``read()`` and ``rig()``); mono: a
    :class:`MonoCamera`. Writes OUT/mono, OUT/color, OUT/depth (16-bit mm PNG), OUT/pairs.csv,
    OUT/mono/timestamps.csv and OUT/realsense.yaml, each file atomically.
    """
    from . import atomic_write_text, write_depth, write_image

    out = Path(out)
    session = CaptureSession(out)
    realsense.rig().save(out / "realsense.yaml")

    def pairs():
        seen = 0
        while len(session.rows) < frames:
            fr = realsense.read()
            seen += 1
            if (seen - 1) % every:
                continue
            got = mono.take_nearest(fr.host_time, wait_ms=max(200.0, 2 * max_skew_ms))
            if got is None and mono.failed:
                raise RigkitError(f"the mono camera {mono.source!r} stopped delivering frames")
            if got is None or abs(got[0] - fr.host_time) > max_skew_ms:
                session.skipped += 1
                if session.skipped > 10 * frames + 30:
                    raise RigkitError(
                        f"mono and RealSense frames never came within {max_skew_ms:g} ms of "
                        "each other; is the mono camera streaming? (raise --max-skew)"
                    )
                continue
            stem = f"{len(session.rows):06d}"
            write_image(out / "mono" / f"{stem}.png", got[1])
            write_image(out / "color" / f"{stem}.png", fr.color)
            write_depth(out / "depth" / f"{stem}.png", fr.depth, scale=0.001)
            session.rows.append(
                {
                    "file": f"{stem}.png",
                    "mono_ms": got[0],
                    "realsense_ms": fr.host_time,
                    "skew_ms": got[0] - fr.host_time,
                    "realsense_timestamp": fr.timestamp,
                    "realsense_domain": fr.domain,
                    "color_frame": fr.frame_number,
                    "depth_frame": fr.depth_frame_number,
                }
            )
            yield stem

    for _ in (bar or (lambda it: it))(pairs()):
        pass
    _write_csv(out / "pairs.csv", session.rows, atomic_write_text)
    mono_rows = [{"file": r["file"], "timestamp_ms": r["mono_ms"]} for r in session.rows]
    _write_csv(out / "mono" / "timestamps.csv", mono_rows, atomic_write_text)
    return session


def _write_csv(path: Path, rows: list[dict], write) -> None:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.3f}" if isinstance(v, float) else v) for k, v in r.items()})
    write(path, buf.getvalue())
