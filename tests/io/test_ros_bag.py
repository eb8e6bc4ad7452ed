"""ROS bags in the layout of the realsense2_camera node (issue 12), written here with rosbags' own
writers (independent of pyrealsense2's recorder): ROS1 .bag, ROS2 .db3 and .mcap, raw depth and
aligned_depth_to_color. `rigkit fit --bag` must give exactly what the same frames give as files,
and `rigkit realsense-info` the calibration the bag was written with."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from rigkit import cli
from rigkit import synthetic as syn
from rigkit.camera import Camera
from rigkit.errors import RigkitError
from rigkit.fit.align import depth_aligner
from rigkit.io import read_depth, write_depth, write_image
from rigkit.io.realsense import open_recording
from rigkit.io.ros_bag import RosRecording, find_topics, pose_between
from rigkit.rig import Rig

f32 = np.float32


def _cam(w, h, f, cx, cy, dist=()):
    return Camera(w, h, [[f, 0, cx], [0, f, cy], [0, 0, 1]], list(dist))


COLOR = _cam(96, 72, 80.2, 47.9, 35.1, [0.05, -0.02, 0.001, -0.0005, 0.004])
DEPTH = _cam(80, 60, 60.5, 39.3, 30.2)
R_DC = Rotation.from_euler("xyz", [0.4, -1.1, 0.3], degrees=True).as_matrix()
T_DC = np.array([-0.015, 0.0004, 0.0002])  # X_depth = R_DC @ X_color + T_DC
MONO = _cam(120, 90, 100.0, 59.5, 44.5)
R_CM = Rotation.from_euler("y", 1.5, degrees=True).as_matrix()
T_CM = np.array([-0.04, 0.0, 0.001])  # X_color = R_CM @ X_mono + T_CM
STAMPS = [1000.0, 1033.3, 1066.6]
# ROS optical frame (z forward) inside the body frame (x forward): the node's fixed rotation
OPT = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=np.float64)


@functools.lru_cache(maxsize=1)
def _scene_frames():
    """Per frame: mono image, colour image, raw depth (depth camera), aligned depth (colour),
    and the colour camera's exact depth."""
    scene = syn.default_scene()
    out = []
    for i, _ in enumerate(STAMPS):
        shift = np.array([0.03 * i, 0.0, 0.0])  # the rig moves between frames
        mono, _ = syn.render(scene, MONO, np.eye(3), -shift)
        Rc, tc = R_CM, T_CM - R_CM @ shift
        color, truth = syn.render(scene, COLOR, Rc, tc)
        _, zd = syn.render(scene, DEPTH, R_DC @ Rc, R_DC @ tc + T_DC)
        zd, zc = (np.round(syn.degrade_depth(z, seed=i) * 1000) / f32(1000) for z in (zd, truth))
        out.append((mono, color, zd.astype(f32), zc.astype(f32), truth))
    return out


def _store(ros1):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if ros1:  # Noetic's store lacks tf2_msgs, which the node's ROS1 /tf_static uses
        from rosbags.typesys import get_types_from_msg

        tf = "geometry_msgs/TransformStamped[] transforms"
        ts.register(get_types_from_msg(tf, "tf2_msgs/msg/TFMessage"))
    return ts


def _header(ts, ros1, ms, frame):
    sec, nsec = int(ms // 1000), int(round((ms % 1000) * 1e6))
    stamp = ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    H = ts.types["std_msgs/msg/Header"]
    return H(seq=0, stamp=stamp, frame_id=frame) if ros1 else H(stamp=stamp, frame_id=frame)


def _info_msg(ts, ros1, cam, ms, frame):
    CI = ts.types["sensor_msgs/msg/CameraInfo"]
    roi = ts.types["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False)
    d = np.zeros(5) if cam.dist.size == 0 else np.asarray(cam.dist, np.float64)
    P = np.zeros((3, 4))
    P[:, :3] = cam.K
    args = (
        _header(ts, ros1, ms, frame),
        cam.height,
        cam.width,
        "plumb_bob",
        d,
        cam.K.ravel().astype(np.float64),
        np.eye(3).ravel(),
        P.ravel(),
        0,
        0,
        roi,
    )
    return CI(*args)


def _image_msg(ts, ros1, ms, frame, arr, encoding):
    data = np.ascontiguousarray(arr)
    Img = ts.types["sensor_msgs/msg/Image"]
    step = data.shape[1] * data.itemsize * (data.shape[2] if data.ndim == 3 else 1)
    raw = data.view(np.uint8).ravel()
    return Img(_header(ts, ros1, ms, frame), data.shape[0], data.shape[1], encoding, 0, step, raw)


def _tf_msg(ts, ros1, parent, child, T):
    geo = ts.types
    q = Rotation.from_matrix(T[:3, :3]).as_quat()  # x, y, z, w
    tr = geo["geometry_msgs/msg/Transform"](
        geo["geometry_msgs/msg/Vector3"](*T[:3, 3]),
        geo["geometry_msgs/msg/Quaternion"](*q),
    )
    stamped = geo["geometry_msgs/msg/TransformStamped"](_header(ts, ros1, 0.0, parent), child, tr)
    return geo["tf2_msgs/msg/TFMessage"]([stamped])


def _mat(R, t):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def write_ros_bag(path, fmt, raw=True, aligned=True, ns="/camera"):
    """A realsense2_camera-style bag: colour rgb8, raw depth and/or aligned depth (16UC1 mm),
    their CameraInfo, and /tf_static camera_link -> colour / depth (optical) frames."""
    ros1 = fmt == "ros1"
    ts = _store(ros1)
    if ros1:
        from rosbags.rosbag1 import Writer

        writer, ser = Writer(path), ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        writer, ser = Writer(path, version=9, storage_plugin=plugin), ts.serialize_cdr
    cf, df = "camera_color_optical_frame", "camera_depth_optical_frame"
    # X_link = T_link_color @ OPT @ X_color_opt and X_link = OPT @ X_depth_opt, so that
    # X_depth_opt = R_DC X_color_opt + T_DC
    T_link_color = _mat(OPT, 0) @ _mat(R_DC, T_DC) @ np.linalg.inv(_mat(OPT, 0))
    msgs = [
        ("/tf_static", _tf_msg(ts, ros1, "camera_link", "camera_color_frame", T_link_color)),
        ("/tf_static", _tf_msg(ts, ros1, "camera_color_frame", cf, _mat(OPT, 0))),
        ("/tf_static", _tf_msg(ts, ros1, "camera_link", "camera_depth_frame", np.eye(4))),
        ("/tf_static", _tf_msg(ts, ros1, "camera_depth_frame", df, _mat(OPT, 0))),
    ]
    for ms, (_, color, zd, zc, _) in zip(STAMPS, _scene_frames(), strict=True):
        rgb = color[:, :, ::-1]
        msgs.append((f"{ns}/color/image_raw", _image_msg(ts, ros1, ms, cf, rgb, "rgb8")))
        msgs.append((f"{ns}/color/camera_info", _info_msg(ts, ros1, COLOR, ms, cf)))
        if raw:
            mm = np.nan_to_num(zd * 1000).round().astype(np.uint16)
            msgs.append((f"{ns}/depth/image_rect_raw", _image_msg(ts, ros1, ms, df, mm, "16UC1")))
            msgs.append((f"{ns}/depth/camera_info", _info_msg(ts, ros1, DEPTH, ms, df)))
        if aligned:
            mm = np.nan_to_num(zc * 1000).round().astype(np.uint16)
            topic = f"{ns}/aligned_depth_to_color"
            msgs.append((f"{topic}/image_raw", _image_msg(ts, ros1, ms, cf, mm, "16UC1")))
            msgs.append((f"{topic}/camera_info", _info_msg(ts, ros1, COLOR, ms, cf)))
    with writer:
        conns = {}
        for i, (topic, msg) in enumerate(msgs):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=ts)
            writer.write(conns[topic], 1_000_000_000 + i * 1000, ser(msg, msg.__msgtype__))
    return path


def _bag_path(tmp_path, fmt, **kw):
    if fmt == "ros1":
        return write_ros_bag(tmp_path / "rs.bag", fmt, **kw)
    folder = write_ros_bag(tmp_path / "rs_ros2", fmt, ns="/camera/camera", **kw)
    ext = ".mcap" if fmt == "mcap" else ".db3"
    files = sorted(folder.glob(f"*{ext}"))
    assert files
    return files[0] if fmt == "mcap" else folder  # the storage file itself, or the folder


def _write_files(tmp_path):
    """The same frames as files: mono (with timestamps.csv), colour, raw and aligned depth."""
    dirs = {k: tmp_path / k for k in ("mono", "color", "raw", "aligned")}
    rows = ["file,timestamp_ms"]
    for i, (ms, (mono, color, zd, zc, _)) in enumerate(zip(STAMPS, _scene_frames(), strict=True)):
        write_image(dirs["mono"] / f"m{i}.png", mono)
        write_image(dirs["color"] / f"m{i}.png", color)
        write_depth(dirs["raw"] / f"m{i}.png", zd)
        write_depth(dirs["aligned"] / f"m{i}.png", zc)
        rows.append(f"m{i}.png,{ms + 2.0}")
    (dirs["mono"] / "timestamps.csv").write_text("\n".join(rows) + "\n")
    T_DM = _mat(R_DC, T_DC) @ _mat(R_CM, T_CM)
    rig = Rig(
        {"mono": MONO, "realsense": COLOR, "realsense_depth": DEPTH},
        {"realsense": (R_CM, T_CM), "realsense_depth": (T_DM[:3, :3], T_DM[:3, 3])},
        "mono",
    )
    rig.save(tmp_path / "rig.yaml")
    return dirs


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
@pytest.mark.parametrize("layout", ["raw", "aligned", "both"])
def test_fit_bag_on_ros_bags_equals_the_same_frames_as_files(tmp_path, capsys, fmt, layout):
    bag = _bag_path(tmp_path, fmt, raw=layout != "aligned", aligned=layout != "raw")
    dirs = _write_files(tmp_path)
    base = ["fit", "--method", "reproject", "--rig", str(tmp_path / "rig.yaml")]
    base += ["--image", str(dirs["mono"])]
    assert cli.main(base + ["--bag", str(bag), "--out", str(tmp_path / "bag")]) == 0, (
        capsys.readouterr().err
    )
    # raw depth (alone or beside aligned) goes straight from the depth camera; aligned alone
    # is the colour camera's
    if layout == "aligned":
        files = ["--depth", str(dirs["aligned"])]
    else:
        files = ["--depth", str(dirs["raw"]), "--realsense", "realsense_depth"]
    assert cli.main(base + files + ["--out", str(tmp_path / "files")]) == 0
    for i in range(len(STAMPS)):
        a = read_depth(tmp_path / "bag" / f"m{i}.png")
        b = read_depth(tmp_path / "files" / f"m{i}.png")
        assert np.isfinite(a).mean() > 0.5
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fmt", ["ros1", "db3", "mcap"])
def test_realsense_info_reads_camera_info_and_tf_static(tmp_path, capsys, fmt):
    bag = _bag_path(tmp_path, fmt)
    out = tmp_path / "f.yaml"
    assert cli.main(["realsense-info", "--bag", str(bag), "--out", str(out)]) == 0
    rig = Rig.load(out)
    assert list(rig.cameras) == ["realsense", "realsense_depth"]
    for name, cam in (("realsense", COLOR), ("realsense_depth", DEPTH)):
        np.testing.assert_allclose(rig[name].K, cam.K, atol=1e-12)
        np.testing.assert_allclose(rig[name].dist, cam.dist, atol=1e-12)
    T = rig.transform("realsense", "realsense_depth")
    np.testing.assert_allclose(T[:3, :3], R_DC, atol=1e-9)
    np.testing.assert_allclose(T[:3, 3], T_DC, atol=1e-9)


def test_colour_route_uses_aligned_depth_or_rigkit_alignment_and_topics_override(tmp_path):
    both = _bag_path(tmp_path / "a", "db3")
    frames = _scene_frames()
    with open_recording(both) as rec:
        assert isinstance(rec, RosRecording)
        got = list(rec.frames())
        assert rec.stats["align"].startswith("none (aligned")
        write_depth(tmp_path / "z.png", frames[1][3])  # what the same depth gives as a file
        np.testing.assert_array_equal(got[1].depth, read_depth(tmp_path / "z.png"))
        np.testing.assert_array_equal(got[1].color, frames[1][1])
        assert got[1].timestamp == pytest.approx(STAMPS[1], abs=1e-6)
        # rigkit's own alignment of the raw depth, with the bag's calibration, is the colour
        # camera's depth within the noise degrade_depth added (0.34 %; 0.8 % with the depth
        # camera placed at colour, 1.5 % with the pose inverted)
        rk = list(rec.frames(align="rigkit", aligner=depth_aligner()))
        assert rec.stats["align"] == "rigkit"
        a, truth = rk[1].depth, frames[1][4]
        ok = np.isfinite(a) & np.isfinite(truth)
        assert ok.mean() > 0.5 and np.median(np.abs(a[ok] - truth[ok]) / truth[ok]) < 0.005
    topic = "/camera/camera/depth/image_rect_raw"
    with open_recording(both, topics={"depth": topic}) as rec:
        assert not rec._has("aligned") and rec._has("realsense_depth")
    with pytest.raises(RigkitError, match="no sensor_msgs/msg/Image topic of that name"):
        open_recording(both, topics={"depth": "/nope"})


def test_a_bag_of_neither_kind_and_the_topic_finder(tmp_path):
    from rosbags.rosbag1 import Writer

    ts = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path / "chatter.bag"
    with Writer(path) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=ts)
        msg = ts.types["std_msgs/msg/String"]("hi")
        w.write(c, 1000, ts.serialize_ros1(msg, "std_msgs/msg/String"))
    with pytest.raises(RigkitError, match="neither a librealsense recording.*/chatter"):
        open_recording(path)
    conns = [
        type("C", (), {"topic": t, "msgtype": m})
        for t, m in [
            ("/camera/color/image_raw", "sensor_msgs/msg/Image"),
            ("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
            ("/camera/depth/image_rect_raw", "sensor_msgs/msg/Image"),
            ("/camera/depth/color/points", "sensor_msgs/msg/PointCloud2"),
            ("/camera/extrinsics/depth_to_color", "realsense2_camera_msgs/msg/Extrinsics"),
        ]
    ]
    found = find_topics(conns)
    assert found["realsense"] == {
        "image": "/camera/color/image_raw",
        "info": "/camera/color/camera_info",
    }
    assert found["realsense_depth"] == {"image": "/camera/depth/image_rect_raw", "info": None}


def test_pose_between_chains_tf_both_ways():
    A = _mat(Rotation.from_euler("z", 30, degrees=True).as_matrix(), [1.0, 2.0, 3.0])
    B = _mat(OPT, [0.0, 0.1, 0.0])
    edges = {("root", "a"): A, ("root", "b"): B}  # X_root = A X_a = B X_b
    T = pose_between(edges, "a", "b")
    np.testing.assert_allclose(T, np.linalg.inv(B) @ A, atol=1e-12)
    assert pose_between(edges, "a", "elsewhere") is None


def test_topic_flag_picks_the_depth_topic_of_fit_and_refuses_unknown_ones(tmp_path, capsys):
    bag = _bag_path(tmp_path, "ros1")  # raw and aligned depth: raw goes straight by default
    dirs = _write_files(tmp_path)
    base = ["fit", "--method", "reproject", "--rig", str(tmp_path / "rig.yaml")]
    base += ["--image", str(dirs["mono"])]
    topic = ["--topic", "depth=/camera/aligned_depth_to_color/image_raw"]
    assert cli.main(base + ["--bag", str(bag), "--out", str(tmp_path / "bag")] + topic) == 0
    assert cli.main(base + ["--depth", str(dirs["aligned"]), "--out", str(tmp_path / "f")]) == 0
    for i in range(len(STAMPS)):
        a = read_depth(tmp_path / "bag" / f"m{i}.png")
        np.testing.assert_array_equal(a, read_depth(tmp_path / "f" / f"m{i}.png"))
    capsys.readouterr()
    bad = ["--topic", "depth=/camera/nothing"]
    assert cli.main(base + ["--bag", str(bag), "--out", str(tmp_path / "x")] + bad) == 2
    assert "--topic depth=/camera/nothing: the bag has no" in capsys.readouterr().err
    assert cli.main(base + ["--bag", str(bag), "--out", str(tmp_path / "x"), "--topic", "x"]) == 2
    assert "--topic expects KIND=TOPIC" in capsys.readouterr().err
