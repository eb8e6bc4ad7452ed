"""ROS bags of the ``realsense2_camera`` node, read with ``rosbags`` (pure Python, no ROS install).

(Over the ~400-line guide, at about 460: topic discovery, the factory rig from CameraInfo and
/tf_static, and the frame reader all walk the same connection list of one open reader; split,
each module would reopen the bag or pass the reader's internals around.)

Formats: ROS1 ``.bag``; ROS2 ``.db3`` (SQLite) and ``.mcap``, as a rosbag2 folder (with its
``metadata.yaml``) or one storage file. Messages: ``sensor_msgs/Image`` (depth ``16UC1`` in mm
as REP 118 and the node publish it, or ``32FC1`` metres; colour ``rgb8``, ``bgr8``, ``rgba8``,
``bgra8``, ``mono8``), ``sensor_msgs/CameraInfo`` (``plumb_bob`` / ``rational_polynomial``, the
OpenCV models) and ``tf2_msgs/TFMessage`` on ``/tf_static``.

Topics are found by the node's names (``.../color/image_raw``, ``.../depth/image_rect_raw``,
``.../aligned_depth_to_color/image_raw``, ``.../infra1/...``) and message types; ``topics``
overrides them. A stream's CameraInfo is the ``camera_info`` topic beside its image topic. The
factory rig comes from the CameraInfo of each stream and the poses between their optical
frames (``header.frame_id``) chained through ``/tf_static`` (a TF transform maps child-frame
points into the parent frame). Frame times are the header stamps, in milliseconds.

Which depth a fit gets: the straight route (``color=False``) takes the raw depth when the bag
has it (one resampling), else the aligned depth; the colour route takes ``aligned_depth_to_color``
when the bag has it (it *is* librealsense's rs.align, run by the node), else the raw depth
reprojected by rigkit with the bag's own calibration.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from ..camera import Camera
from ..errors import RigkitError
from ..rig import Rig
from .realsense_frames import (
    MAX_DEPTH_M,
    RealSenseFrame,
    RecordingBase,
    limit_depth,
    pair_nearest,
    z16_to_metres,
)

ROS_EXTS = (".bag", ".db3", ".mcap")
KINDS = ("color", "depth", "color_info", "depth_info")
_IMAGE = "sensor_msgs/msg/Image"
_INFO = "sensor_msgs/msg/CameraInfo"
_TF = "tf2_msgs/msg/TFMessage"
# rig camera name of each stream the node publishes, by a word of its topic
_STREAM_WORDS = (
    ("aligned", "aligned_depth_to_color"),
    ("realsense_ir1", "infra1"),
    ("realsense_ir2", "infra2"),
    ("realsense_depth", "depth"),
    ("realsense", "color"),
)
_COLOR_CODES = {
    "rgb8": cv2.COLOR_RGB2BGR,
    "rgba8": cv2.COLOR_RGBA2BGR,
    "bgra8": cv2.COLOR_BGRA2BGR,
    "mono8": cv2.COLOR_GRAY2BGR,
}


def is_ros_path(path) -> bool:
    """True for a rosbag2 folder (with metadata.yaml) or an .mcap file: only rosbags reads them."""
    p = Path(path)
    return (p.is_dir() and (p / "metadata.yaml").is_file()) or p.suffix.lower() == ".mcap"


@contextmanager
def open_bag(path):
    """(connections, messages(connections) -> (conn, ns, raw), deserialize(raw, conn)) of a bag.

    A single .db3/.mcap file is opened as its rosbag2 folder when the folder's metadata.yaml
    lists it, else through its storage reader alone (with the ROS2 Humble message types for
    bags that carry no definitions).
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    p = Path(path)
    if not p.exists():
        raise RigkitError(f"recording {p} does not exist")
    store = get_typestore(Stores.ROS2_HUMBLE)
    folder = p.parent if p.is_file() and (p.parent / "metadata.yaml").is_file() else None
    if folder is not None and p.name not in (folder / "metadata.yaml").read_text():
        folder = None
    try:
        if p.is_dir() or folder is not None or p.suffix.lower() == ".bag":
            with AnyReader([folder or p], default_typestore=store) as reader:
                yield (
                    reader.connections,
                    lambda conns: reader.messages(connections=conns),
                    lambda raw, conn: reader.deserialize(raw, conn.msgtype),
                )
            return
        if p.suffix.lower() == ".db3":
            from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader as Storage
        elif p.suffix.lower() == ".mcap":
            from rosbags.rosbag2.storage_mcap import McapReader as Storage
        else:
            raise RigkitError(
                f"{p} is not a recording rigkit reads: .bag, .db3, .mcap or a rosbag2 folder"
            )
        storage = Storage(p)
        storage.open()
        try:
            yield (
                storage.connections,
                lambda conns: storage.messages(connections=conns),
                lambda raw, conn: store.deserialize_cdr(raw, conn.msgtype),
            )
        finally:
            storage.close()
    except RigkitError:
        raise
    except Exception as exc:  # rosbags raises its own error types, and KeyError on odd files
        raise RigkitError(
            f"recording {p} cannot be read, it may be damaged: rosbags says "
            f"{type(exc).__name__}: {exc}"
        ) from None


def _depth_name(topics: dict) -> str | None:
    """The depth stream a playback reads: raw depth when the bag has it, else aligned."""
    for name in ("realsense_depth", "aligned"):
        if topics.get(name, {}).get("image"):
            return name
    return None


def librealsense_topics(names) -> bool:
    """Whether topic names are librealsense's own (``/device_N/...``): a file to play with
    pyrealsense2."""
    return any(t.startswith("/device_") for t in names)


def bag_flavour(path) -> str:
    """ "librealsense" (``/device_N/...`` topics, written by librealsense: play with
    pyrealsense2), "ros" (sensor_msgs/Image topics, e.g. realsense2_camera) or "unreadable"
    (rosbags cannot open it); one sentence when it is a bag of neither kind."""
    try:
        with open_bag(path) as (conns, _, _):
            topics = sorted({(c.topic, c.msgtype) for c in conns})
    except RigkitError:
        return "unreadable"
    if librealsense_topics(t for t, _ in topics):
        return "librealsense"
    if any(m == _IMAGE for _, m in topics):
        return "ros"
    shown = ", ".join(f"{t} ({m})" for t, m in topics[:6]) or "none"
    raise RigkitError(
        f"{Path(path).name} is neither a librealsense recording (/device_N/... topics) nor a "
        f"ROS recording with sensor_msgs/Image topics (its topics: {shown})"
    )


def _stream_of(topic: str) -> str | None:
    parts = topic.lower().split("/")
    for name, word in _STREAM_WORDS:
        if word in parts:
            return name
    return None


def find_topics(connections, overrides: dict | None = None) -> dict:
    """{stream: {"image": topic or None, "info": topic or None}} for the node's streams
    (realsense, realsense_depth, aligned, realsense_ir1, realsense_ir2), with ``overrides``
    ({color|depth|color_info|depth_info: topic}) applied; a wrong override is one sentence."""
    types = {c.topic: c.msgtype for c in connections}
    found: dict = {}
    for topic in sorted(types):
        stream = _stream_of(topic)
        kind = {_IMAGE: "image", _INFO: "info"}.get(types[topic])
        if stream is None or kind is None:
            continue
        slot = found.setdefault(stream, {"image": None, "info": None})
        # several image topics per stream (image_raw, image_rect_raw, ...): the first name
        if slot[kind] is None:
            slot[kind] = topic
    for kind, topic in (overrides or {}).items():
        want = _INFO if kind.endswith("_info") else _IMAGE
        if types.get(topic) != want:
            have = types.get(topic)
            raise RigkitError(
                f"--topic {kind}={topic}: the bag has no {want} topic of that name"
                + (f" (it is {have})" if have else "")
            )
        stream = "realsense" if kind.startswith("color") else "realsense_depth"
        if kind == "depth" and _stream_of(topic) == "aligned":
            stream = "aligned"
        if kind == "depth":  # the given depth replaces both kinds the bag may hold
            found.pop("aligned", None)
            found.pop("realsense_depth", None)
        slot = found.setdefault(stream, {"image": None, "info": None})
        slot["info" if kind.endswith("_info") else "image"] = topic
    for slot in found.values():  # CameraInfo beside the image topic
        if slot["info"] is None and slot["image"]:
            beside = slot["image"].rsplit("/", 1)[0] + "/camera_info"
            if types.get(beside) == _INFO:
                slot["info"] = beside
    return found


def camera_from_info(msg) -> Camera:
    """A Camera from a sensor_msgs/CameraInfo (ROS1 ``K``/``D`` or ROS2 ``k``/``d``)."""
    K = np.asarray(getattr(msg, "k", None) if hasattr(msg, "k") else msg.K, np.float64)
    D = np.asarray(getattr(msg, "d", None) if hasattr(msg, "d") else msg.D, np.float64)
    model = msg.distortion_model or "plumb_bob"
    if model not in ("plumb_bob", "rational_polynomial", "none") and np.any(D):
        raise RigkitError(
            f"the CameraInfo distortion model {model!r} has no OpenCV equivalent in rigkit "
            "(readable: plumb_bob, rational_polynomial)"
        )
    if not np.any(D):
        D = np.zeros(0)
    return Camera(int(msg.width), int(msg.height), K.reshape(3, 3), D)


def _matrix(tr) -> np.ndarray:
    """4x4 from a geometry_msgs/Transform (child-frame points into the parent frame)."""
    q, t = tr.rotation, tr.translation
    x, y, z, w = q.x, q.y, q.z, q.w
    n = np.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def pose_between(edges: dict, src: str, dst: str) -> np.ndarray | None:
    """4x4 T with ``X_dst = T @ X_src`` through the TF tree ``edges`` {(parent, child): T}, or
    None when the two frames are not connected."""
    if src == dst:
        return np.eye(4)
    graph: dict = {}
    for (parent, child), T in edges.items():
        graph.setdefault(child, []).append((parent, T))  # child -> parent
        graph.setdefault(parent, []).append((child, np.linalg.inv(T)))
    seen, todo = {src: np.eye(4)}, [src]  # seen[f]: X_f = seen[f] @ X_src
    while todo:
        f = todo.pop()
        for g, T in graph.get(f, []):
            if g not in seen:
                seen[g] = T @ seen[f]
                todo.append(g)
    return seen.get(dst)


def image_to_bgr(msg) -> np.ndarray:
    """A colour sensor_msgs/Image as a new H x W x 3 uint8 BGR array."""
    enc = msg.encoding.lower()
    ch = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}.get(enc)
    if ch is None:
        raise RigkitError(
            f"the colour topic has encoding {msg.encoding}, which rigkit cannot read "
            "(readable: rgb8, bgr8, rgba8, bgra8, mono8)"
        )
    rows = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.step)
    img = rows[:, : msg.width * ch].reshape(msg.height, msg.width, ch)
    if enc == "bgr8":
        return img.copy()
    return cv2.cvtColor(img if ch > 1 else img[:, :, 0], _COLOR_CODES[enc])


def image_to_depth(msg, max_depth: float | None = MAX_DEPTH_M) -> np.ndarray:
    """A depth sensor_msgs/Image (16UC1 mm or 32FC1 m) as new H x W float32 metres, NaN unknown
    (0, 65535, non-finite and beyond ``max_depth``)."""
    enc = msg.encoding.upper()
    dtype = {"16UC1": np.uint16, "MONO16": np.uint16, "32FC1": np.float32}.get(enc)
    if dtype is None:
        raise RigkitError(
            f"the depth topic has encoding {msg.encoding}, which rigkit cannot read "
            "(readable: 16UC1 millimetres, 32FC1 metres)"
        )
    dt = np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<")
    rows = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.step)
    raw = rows[:, : msg.width * dt.itemsize].copy().view(dt).reshape(msg.height, msg.width)
    if dtype is np.uint16:
        return z16_to_metres(raw.astype(np.uint16), 0.001, max_depth)
    depth = raw.astype(np.float32)
    depth[~np.isfinite(depth) | (depth <= 0)] = np.nan
    return limit_depth(depth, max_depth)


def _stamp_ms(header) -> float:
    return header.stamp.sec * 1e3 + header.stamp.nanosec * 1e-6


class RosRecording(RecordingBase):
    """A ROS bag of the realsense2_camera node, with the interface of ``realsense.Recording``:
    ``streams``, ``fps``, ``lacks``, ``rig()``, ``frame_period_ms()``, ``depth_registered()``,
    ``frames()`` and ``stats``."""

    def __init__(self, path, topics: dict | None = None):
        self.path = Path(path)
        self.info: dict = {}
        self.depth_units = 0.001
        self.lacks: list[str] = []
        self.stats: dict = {}
        with open_bag(self.path) as (conns, messages, deser):
            self.topics = find_topics(conns, topics)
            held = {c.topic: getattr(c, "msgcount", None) for c in conns}
            self.recorded = {
                kind: held.get(self.topics[name]["image"])
                for kind, name in (("color", "realsense"), ("depth", _depth_name(self.topics)))
                if name and self.topics.get(name, {}).get("image") in held
            }
            want = {s["info"]: n for n, s in self.topics.items() if s["info"]}
            info_conns = [c for c in conns if c.topic in want]
            tf_conns = [c for c in conns if c.topic == "/tf_static" and c.msgtype == _TF]
            infos, stamps, edges = {}, {}, {}
            for conn, _, raw in messages(info_conns + tf_conns):
                msg = deser(raw, conn)
                if conn.msgtype == _TF:
                    for tr in msg.transforms:
                        edges[(tr.header.frame_id, tr.child_frame_id)] = _matrix(tr.transform)
                    continue
                name = want[conn.topic]
                infos.setdefault(name, msg)
                stamps.setdefault(name, []).append(_stamp_ms(msg.header))
        self.fps = {}
        for name, slot in self.topics.items():
            if name in ("realsense", "realsense_depth", "aligned") and slot["image"]:
                gaps = np.diff(sorted(stamps.get(name, [])))
                gaps = gaps[gaps > 0]
                self.fps[name] = float(1000.0 / np.median(gaps)) if gaps.size else 30.0
        self._infos, self._edges = infos, edges
        self._rig, self._rig_error = None, None
        try:
            self._rig = self._build_rig()
        except RigkitError as exc:
            self._rig_error = str(exc)
        for name, what in (("realsense", "colour"), ("realsense_depth", "depth")):
            if name not in self.streams:
                self.lacks.append(f"it has no {what} image topic")

    @property
    def streams(self) -> list[str]:
        """Rig camera names of the image streams ("realsense", "realsense_depth"); aligned
        depth counts as depth."""
        have = [n for n, s in self.topics.items() if s["image"] and n in self.fps]
        out = [n for n in ("realsense", "realsense_depth") if n in have]
        if "aligned" in have and "realsense_depth" not in out:
            out.append("realsense_depth")
        return out

    def _build_rig(self) -> Rig:
        for name, slot in self.topics.items():
            if slot["image"] and name not in self._infos:
                self.lacks.append(f"it has no CameraInfo for {slot['image']}")
        cams, frames = {}, {}
        for name, msg in self._infos.items():
            if name != "aligned":
                cams[name], frames[name] = camera_from_info(msg), msg.header.frame_id
        aligned_only = "aligned" in self._infos and "realsense_depth" not in cams
        if aligned_only and "realsense" in cams:  # registered depth: the colour camera itself
            cams["realsense_depth"], frames["realsense_depth"] = cams["realsense"], None
        if not cams:
            raise RigkitError("it holds no CameraInfo for a colour, depth or infrared stream")
        ref = "realsense" if "realsense" in cams else sorted(cams)[0]
        poses = {}
        for name in sorted(cams):
            if name == ref:
                continue
            if frames[name] is None:
                poses[name] = (np.eye(3), np.zeros(3))
                continue
            T = pose_between(self._edges, frames[ref], frames[name])
            if T is None:
                self.lacks.append(
                    f"its /tf_static holds no transform between {frames[ref]} and "
                    f"{frames[name]}, so {name} is left out of the rig"
                )
                continue
            poses[name] = (T[:3, :3], T[:3, 3])
        keep = [ref] + sorted(poses)
        source = {"recording": self.path.name, "ros_topics": {}}
        for name, slot in self.topics.items():
            source["ros_topics"][name] = {k: v for k, v in slot.items() if v}
        return Rig({n: cams[n] for n in keep}, poses, reference=ref, extra={"source": source})

    def frame_period_ms(self) -> float:
        """The longest frame period among the colour and depth topics, milliseconds."""
        return 1000.0 / min(self.fps.values()) if self.fps else 1000.0 / 30

    def _has(self, name) -> bool:
        return bool(self.topics.get(name, {}).get("image"))

    def depth_registered(self, tol: float = 1e-9) -> bool:
        """True when the only depth is already in the colour camera's grid (aligned)."""
        return self._has("aligned") and not self._has("realsense_depth") and self._has("realsense")

    def frames(
        self,
        align: str = "auto",
        rig: Rig | None = None,
        max_skew_ms: float | None = None,
        color: bool = True,
        max_depth: float | None = MAX_DEPTH_M,
        aligner=None,
    ) -> Iterator[RealSenseFrame]:
        """Play the bag once, as ``realsense.Recording.frames`` does (same arguments).

        align "auto"/"rs"/"none": the aligned_depth_to_color topic when the bag has one
        (librealsense's rs.align, run by the node); "rigkit", or "auto" without an aligned
        topic: the raw depth reprojected by rigkit; "none" without one: raw depth, unaligned.
        """
        from .realsense import ALIGN_MODES, _make_aligner

        if align not in ALIGN_MODES:
            raise RigkitError(f"align must be one of {', '.join(ALIGN_MODES)}, got {align!r}")
        raw_depth = "realsense_depth" if self._has("realsense_depth") else "aligned"
        if not self._has(raw_depth):
            raise RigkitError(f"{self.path.name} has no depth image topic")
        self.stats = {"color": 0, "depth": 0, "pairs": 0, "dropped": 0, "max_skew_ms": 0.0}
        if not color:
            self.stats["align"] = "none"
            for _, t, (n, depth) in self._events(None, raw_depth, max_depth):
                self.stats["pairs"] += 1
                yield RealSenseFrame(
                    None, depth, t, n, t, n, 0.001, "ros_header", raw_depth == "aligned"
                )
            return
        if not self._has("realsense"):
            raise RigkitError(
                f"{self.path.name} has no colour image topic (it has: "
                f"{', '.join(self.streams)}); rigkit needs colour and depth"
            )
        if align == "rigkit" and self._has("realsense_depth"):
            depth_topic, mode = "realsense_depth", "rigkit"
        elif self._has("aligned"):
            depth_topic, mode = "aligned", "none (aligned_depth_to_color)"
        elif align == "rs":
            raise RigkitError(
                f"{self.path.name} has no aligned_depth_to_color topic, and rs.align needs a "
                "librealsense recording; use --bag-align rigkit"
            )
        else:
            depth_topic, mode = "realsense_depth", "rigkit" if align != "none" else "none"
        aligned = mode != "none"
        aligner = _make_aligner("rigkit", self, rig, aligner=aligner) if mode == "rigkit" else None
        if max_skew_ms is None:
            max_skew_ms = self.frame_period_ms()
        self.stats.update(align=mode, window_ms=float(max_skew_ms))
        events = self._events("realsense", depth_topic, max_depth)
        for c, d, skew in pair_nearest(events, max_skew_ms, self._note_drop):
            self.stats["pairs"] += 1
            self.stats["max_skew_ms"] = max(self.stats["max_skew_ms"], abs(skew))
            depth = aligner((c[0], c[2]), (d[0], d[2])) if aligner else d[2]
            yield RealSenseFrame(c[2], depth, c[1], c[0], d[1], d[0], 0.001, "ros_header", aligned)
        self.stats["dropped"] = self.stats["color"] - self.stats["pairs"]

    @staticmethod
    def _frame_number(payload) -> int:
        return int(payload[0])

    def _events(self, color_stream, depth_stream, max_depth):
        """("color"|"depth", ms, payload) in bag order; payload (frame number, ms, array) for
        pair_nearest, or (number, array) for the depth-only playback."""
        topics = {self.topics[depth_stream]["image"]: "depth"}
        if color_stream:
            topics[self.topics[color_stream]["image"]] = "color"
        count = {"color": 0, "depth": 0}
        with open_bag(self.path) as (conns, messages, deser):
            for conn, _, raw in messages([c for c in conns if c.topic in topics]):
                kind = topics[conn.topic]
                msg = deser(raw, conn)
                t = _stamp_ms(msg.header)
                count[kind] += 1
                self.stats[kind] += 1
                n = count[kind]
                if kind == "color":
                    yield kind, t, (n, t, image_to_bgr(msg))
                elif color_stream:
                    yield kind, t, (n, t, image_to_depth(msg, max_depth))
                else:
                    yield kind, t, (n, image_to_depth(msg, max_depth))
        self.stats["ended"] = True  # played to the end
