"""Frames from librealsense into rigkit arrays, and the nearest-timestamp pairing of two streams.

Pure helpers shared by bag playback (``rigkit.io.realsense``) and live capture
(``rigkit.io.realsense_live``). They touch a librealsense frame only through ``get_data()``,
``get_profile().format()`` and the timestamp accessors, so tests can hand them stand-ins.
"""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import RigkitError

COLOR_FORMATS = ("bgr8", "rgb8", "bgra8", "rgba8", "yuyv", "uyvy", "y8")
DEPTH_FORMATS = ("z16",)
# Depth past this is beyond every RealSense's range (D4xx: about 10 m) and so not a measurement.
MAX_DEPTH_M = 20.0
Z16_INVALID = 65535  # the z16 maximum: what some D4xx units store where they measured nothing


@dataclass
class RealSenseFrame:
    """One RealSense colour frame with the depth paired to it.

    color: H x W x 3 uint8 BGR (None when the source has no colour stream).
    depth: float32 metres, NaN unknown; H x W aligned to ``color`` when ``aligned``, else in the
        depth camera's own pixel grid.
    timestamp, frame_number: the colour frame's (milliseconds, in ``domain``'s clock).
    depth_timestamp, depth_frame_number: those of the depth frame paired with it.
    depth_units: metres per raw z16 unit of the depth stream.
    domain: librealsense's timestamp domain ("hardware_clock", "system_time", "global_time").
    host_time: milliseconds since the epoch when the frame reached rigkit (live capture only).
    """

    color: np.ndarray | None
    depth: np.ndarray
    timestamp: float
    frame_number: int
    depth_timestamp: float
    depth_frame_number: int
    depth_units: float
    domain: str = "hardware_clock"
    aligned: bool = True
    host_time: float | None = None

    @property
    def skew_ms(self) -> float:
        """Colour timestamp minus depth timestamp, milliseconds."""
        return float(self.timestamp - self.depth_timestamp)


class RecordingBase:
    """What every recording reader shares (``realsense.Recording``, ``ros_bag.RosRecording``):
    file-like use, the factory rig with its deferred error, and the report of the colour
    frame that came nearest to pairing. A subclass sets ``path``, ``_rig``, ``_rig_error`` and
    ``stats`` and defines ``_frame_number(payload)``."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Nothing stays open between calls; kept so a recording reads like a file."""

    def rig(self):
        """The recording's own calibration of its streams, as a Rig. Streams without a pose
        relative to the reference are left out; ``lacks`` says so."""
        if self._rig_error is not None:
            raise RigkitError(f"{self.path.name}: {self._rig_error}")
        if self._rig is None:
            raise RigkitError(f"{self.path.name} has no colour, depth or infrared stream")
        return self._rig

    # frames per kind ("color", "depth") that the file says it holds, where the container
    # counts them (rosbag2 .db3, rosbags' index); a subclass fills it in
    recorded: dict = {}

    def shortfall(self, kinds=("color", "depth")) -> str | None:
        """After a playback that ran to its end (``stats["ended"]``): what played, as
        "0 of its 10 colour frames and 1 of its 10 depth frames", when a stream played fewer
        frames than the file holds, or none at all; None when every frame played. The readers
        drop frames that do not decode, so a shortfall means damaged frame data."""
        parts, short = [], False
        for kind in kinds:
            played, held = self.stats.get(kind, 0), self.recorded.get(kind)
            what = "colour" if kind == "color" else kind
            if held is None:
                parts.append(f"{played} {what} frames")
                short |= played == 0
            else:
                parts.append(f"{played} of its {held} {what} frames")
                short |= played < held
        return " and ".join(parts) if short else None

    def verify(self) -> str | None:
        """Play every frame once, without alignment, and return :meth:`shortfall` (None when
        each recorded frame decodes). A recording without a depth stream plays nothing here."""
        if "realsense_depth" not in self.streams:
            return None
        both = "realsense" in self.streams
        frames = self.frames(align="none", color=both)
        for _ in frames:
            pass
        return self.shortfall(("color", "depth") if both else ("depth",))

    def _note_drop(self, c, d, skew) -> None:
        """pair_nearest's on_drop: keep the colour frame that came nearest to a depth frame."""
        best = self.stats.get("nearest_unpaired")
        if skew is not None and (best is None or abs(skew) < abs(best["skew_ms"])):
            self.stats["nearest_unpaired"] = {
                "skew_ms": float(skew),
                "color_frame": self._frame_number(c),
                "depth_frame": self._frame_number(d),
            }


@contextmanager
def captured_stderr():
    """Route the process's file descriptor 2 into a buffer while the block runs, and yield a
    list that holds the captured text afterwards: librealsense's C++ prints its own lines
    ("Error: Received an invalid TCPROS header ...") straight to fd 2, beside rigkit's one
    sentence. Use only around calls made while no other thread writes to stderr."""
    import os
    import sys
    import tempfile

    sys.stderr.flush()
    out: list[str] = []
    with tempfile.TemporaryFile() as buf:
        saved = os.dup(2)
        os.dup2(buf.fileno(), 2)
        try:
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            buf.seek(0)
            out.append(buf.read().decode(errors="replace"))


def enum_name(value) -> str:
    """``rs.format.bgr8`` -> ``"bgr8"`` (works on librealsense enums and plain strings)."""
    return str(value).rsplit(".", 1)[-1]


def color_to_bgr(frame) -> np.ndarray:
    """A librealsense colour (or y8) video frame as a new H x W x 3 uint8 BGR array."""
    fmt = enum_name(frame.get_profile().format())
    data = np.asanyarray(frame.get_data())
    if fmt == "bgr8":
        return np.array(data, dtype=np.uint8, copy=True)
    conv = {
        "rgb8": cv2.COLOR_RGB2BGR,
        "bgra8": cv2.COLOR_BGRA2BGR,
        "rgba8": cv2.COLOR_RGBA2BGR,
        "yuyv": cv2.COLOR_YUV2BGR_YUYV,
        "uyvy": cv2.COLOR_YUV2BGR_UYVY,
        "y8": cv2.COLOR_GRAY2BGR,
    }.get(fmt)
    if conv is None:
        raise RigkitError(
            f"the colour stream has format {fmt}, which rigkit cannot read "
            f"(readable: {', '.join(COLOR_FORMATS)})"
        )
    if fmt in ("yuyv", "uyvy"):  # 2 bytes per pixel, which librealsense hands over as H x W x 2
        h, w = frame.get_height(), frame.get_width()
        data = np.ascontiguousarray(data, dtype=np.uint8).reshape(h, w, 2)
    return cv2.cvtColor(np.ascontiguousarray(data, dtype=np.uint8), conv)


def frame_depth_units(frame, fallback: float | None) -> float | None:
    """Metres per z16 unit of one depth frame (its own ``get_units``), else ``fallback``.

    frame: an ``rs.frame`` as a callback or frameset hands it out: only its ``rs.depth_frame``
    view (``as_depth_frame()``) has ``get_units``, so a plain frame is viewed as one first.
    """
    view = frame if hasattr(frame, "get_units") else frame.as_depth_frame()
    units = view.get_units() if view else None
    return float(units) if units else fallback


def depth_to_metres(frame, units: float, max_depth: float | None = MAX_DEPTH_M) -> np.ndarray:
    """A z16 depth frame as a new H x W float32 array in metres (see :func:`z16_to_metres`)."""
    fmt = enum_name(frame.get_profile().format())
    if fmt not in DEPTH_FORMATS:
        raise RigkitError(f"the depth stream has format {fmt}, which rigkit cannot read (only z16)")
    return z16_to_metres(np.asanyarray(frame.get_data()), units, max_depth)


def z16_to_metres(
    raw: np.ndarray, units: float, max_depth: float | None = MAX_DEPTH_M
) -> np.ndarray:
    """H x W uint16 raw depth times ``units`` metres, as float32 with NaN unknown.

    Unknown: raw 0 (nothing measured), raw 65535 (the z16 maximum, which some D4xx units write
    where they could not measure) and anything farther than ``max_depth`` metres (None: no
    limit), beyond any RealSense's range.
    """
    depth = raw.astype(np.float32) * np.float32(units)
    depth[(raw == 0) | (raw == Z16_INVALID)] = np.nan
    return limit_depth(depth, max_depth)


def limit_depth(depth: np.ndarray, max_depth: float | None = MAX_DEPTH_M) -> np.ndarray:
    """``depth`` (float32 metres, NaN unknown) with every pixel beyond ``max_depth`` metres set
    to NaN, in place; None leaves it unchanged."""
    if max_depth is not None:
        if not max_depth > 0:
            raise RigkitError(f"max_depth must be a positive number of metres, got {max_depth!r}")
        with np.errstate(invalid="ignore"):
            depth[depth > np.float32(max_depth)] = np.nan
    return depth


def metres_to_z16(depth: np.ndarray, units: float) -> np.ndarray:
    """H x W float32 metres (NaN unknown) as uint16 raw units; out of range becomes 0."""
    raw = np.round(np.nan_to_num(depth, nan=0.0) / units)
    raw[(raw < 0) | (raw > 65535)] = 0
    return raw.astype(np.uint16)


def pair_nearest(
    events: Iterable[tuple[str, float, object]],
    max_skew_ms: float | None = None,
    on_drop=None,
) -> Iterator[tuple[object, object, float]]:
    """Pair each "color" event with the "depth" event nearest in time, streaming.

    events: ("color" | "depth", timestamp ms, payload) in arrival order (timestamps of each kind
    increasing). Yields (color payload, depth payload, skew ms = t_color - t_depth) in colour
    order, as soon as no later depth can be nearer. A depth may serve several colour frames.
    Colour frames with no depth within ``max_skew_ms`` are skipped, each reported to
    ``on_drop(color payload, nearest depth payload or None, skew ms or None)`` when given.
    """
    colors: deque = deque()
    depths: deque = deque()
    for kind, t, payload in events:
        (colors if kind == "color" else depths).append((float(t), payload))
        yield from _drain(colors, depths, max_skew_ms, False, on_drop)
    yield from _drain(colors, depths, max_skew_ms, True, on_drop)


def _drain(colors: deque, depths: deque, max_skew_ms, final: bool, on_drop):
    while colors:
        tc, c = colors[0]
        # drop depths that a nearer later depth beats: they cannot serve this or later colours
        while len(depths) >= 2 and abs(depths[1][0] - tc) <= abs(depths[0][0] - tc):
            depths.popleft()
        if not depths or (depths[-1][0] < tc and not final):
            if final:
                colors.popleft()
                if on_drop is not None:
                    on_drop(c, None, None)
                continue
            return  # a nearer depth may still arrive
        colors.popleft()
        td, d = depths[0]
        if max_skew_ms is None or abs(tc - td) <= max_skew_ms:
            yield c, d, tc - td
        elif on_drop is not None:
            on_drop(c, d, tc - td)


def pair_sorted(times_a, times_b, max_skew_ms: float | None = None) -> list[tuple[int, int, float]]:
    """For each time in ``times_a``, the index of the nearest time in sorted ``times_b``.

    Returns (index into a, index into b, skew ms = a - b) for the pairs within ``max_skew_ms``.
    """
    a = np.asarray(times_a, dtype=np.float64)
    b = np.asarray(times_b, dtype=np.float64)
    if b.size == 0:
        return []
    j = np.clip(np.searchsorted(b, a), 1, max(b.size - 1, 1))
    if b.size > 1:
        j = np.where(np.abs(a - b[j - 1]) <= np.abs(a - b[j]), j - 1, j)
    else:
        j = np.zeros_like(j)
    out = []
    for i, k in enumerate(j):
        skew = float(a[i] - b[k])
        if max_skew_ms is None or abs(skew) <= max_skew_ms:
            out.append((i, int(k), skew))
    return out


def assign_nearest(
    times, items: Iterable, key, max_skew_ms: float | None = None, on_skip=None
) -> Iterator[tuple[int, object, float]]:
    """Give each of the sorted ``times`` the item of the stream ``items`` nearest in time.

    times: increasing milliseconds (e.g. mono frames); items: iterated once, in increasing
    ``key(item)`` order (e.g. a recording's frames). Yields (index into times, item, skew ms =
    time - key(item)) as soon as each is decided, keeping only two items in memory. Times
    farther than ``max_skew_ms`` from every item are skipped, each reported to
    ``on_skip(index, nearest item, skew ms)`` when given.
    """
    times = [float(t) for t in times]
    i, prev = 0, None
    for item in items:
        if prev is not None:
            mid = (key(prev) + key(item)) / 2.0
            while i < len(times) and times[i] <= mid:
                yield from _assigned(i, times[i], prev, key, max_skew_ms, on_skip)
                i += 1
        prev = item
        if i >= len(times):
            return
    if prev is not None:
        for j in range(i, len(times)):
            yield from _assigned(j, times[j], prev, key, max_skew_ms, on_skip)


def _assigned(i, t, item, key, max_skew_ms, on_skip):
    skew = t - key(item)
    if max_skew_ms is None or abs(skew) <= max_skew_ms:
        yield i, item, skew
    elif on_skip is not None:
        on_skip(i, item, skew)


# A file name is a time in ms only when it looks like one: at least 4 digits before an optional
# decimal part and no leading zero (1702563456123.5, 45231.112, 1000). Zero-padded or short
# numbers (000001, 0042, 7) are frame numbers, as capture tools write them, not 1 ms, 42 ms, 7 ms
# (docs/decisions.md).
_TIME_STEM = re.compile(r"[1-9][0-9]{3,}(\.[0-9]+)?")


def stem_time_ms(stem: str) -> float | None:
    """The time (ms) a file stem gives, or None when the stem does not look like a time."""
    return float(stem) if _TIME_STEM.fullmatch(stem) else None


def read_timestamps(files, folder=None) -> list[float] | None:
    """Capture times (ms) of image ``files``: from ``timestamps.csv`` beside them (columns
    ``file,timestamp_ms``, as ``rigkit capture`` writes), else from stems that look like times
    (:func:`stem_time_ms`: ``1702563456123.5.png``, not ``000001.png``); None when neither
    gives every file a time."""
    import csv
    from pathlib import Path

    files = [Path(f) for f in files]
    where = Path(folder) if folder is not None and Path(folder).is_dir() else files[0].parent
    table = where / "timestamps.csv"
    if table.is_file():
        with open(table, newline="") as fh:
            rows = {r["file"]: r["timestamp_ms"] for r in csv.DictReader(fh) if "file" in r}
        missing = [f.name for f in files if f.name not in rows]
        if missing:
            raise RigkitError(f"{table} has no timestamp_ms for {missing[0]}")
        try:
            return [float(rows[f.name]) for f in files]
        except ValueError as exc:
            raise RigkitError(f"{table}: a timestamp is not a number ({exc})") from None
    times = [stem_time_ms(f.stem) for f in files]
    return None if None in times else times
