"""Rig and the rig file: round trips, transforms, and one clear message per malformed file."""

import numpy as np
import pytest
import yaml

from rigkit import Camera, Rig, RigkitError
from rigkit.io import read_opencv_camera, write_opencv_camera
from rigkit.synthetic import example_rig


def make_rig():
    return example_rig(
        mono_size=(4384, 3288), mono_dist=[-0.21, 0.07, 0.0004, -0.0002, -0.01], angle_deg=2.0
    )


def test_rig_file_round_trip_keeps_everything(tmp_path):
    rig = make_rig()
    path = rig.save(tmp_path / "rig.yaml")
    back = Rig.load(path)
    assert back.reference == "mono"
    for name in rig.cameras:
        assert back[name] == rig[name]
        np.testing.assert_array_equal(back.pose(name), rig.pose(name))
    data = yaml.safe_load(path.read_text())
    assert data["version"] == 1 and "R" not in data["cameras"]["mono"]


def test_rig_file_round_trip_of_a_scaled_camera(tmp_path):
    rig = make_rig()
    small = rig.with_camera("mono_small", rig["mono"].scaled(1096, 822))
    back = Rig.load(small.save(tmp_path / "r.yaml"))
    np.testing.assert_allclose(back["mono_small"].K, rig["mono"].scaled(1096, 822).K)


def test_transform_maps_points_between_cameras_and_inverts():
    rig = make_rig()
    T = rig.transform("mono", "realsense")
    R, t = rig.poses["realsense"]
    X = np.array([0.3, -0.2, 2.0])
    np.testing.assert_allclose(T[:3, :3] @ X + T[:3, 3], R @ X + t)
    np.testing.assert_allclose(T @ rig.transform("realsense", "mono"), np.eye(4), atol=1e-12)
    assert rig.baseline("mono", "realsense") == pytest.approx(0.05)


GOOD = {
    "version": 1,
    "reference": "mono",
    "cameras": {
        "mono": {"width": 640, "height": 480, "K": [[500, 0, 320], [0, 500, 240], [0, 0, 1]]},
        "realsense": {
            "width": 640,
            "height": 480,
            "K": [[600, 0, 320], [0, 600, 240], [0, 0, 1]],
            "dist": [],
            "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "t": [-0.05, 0, 0],
        },
    },
}


def broken(path, value):
    """A copy of GOOD with the dotted ``path`` set to ``value`` (or deleted when value is ...)."""
    import copy

    d = copy.deepcopy(GOOD)
    keys = path.split(".")
    node = d
    for k in keys[:-1]:
        node = node[k]
    if value is ...:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return yaml.safe_dump(d)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty"),
        ("cameras: [", "not valid YAML"),
        (broken("version", 7), "unknown version 7"),
        (broken("version", ...), "'version' is missing"),
        (broken("cameras", {}), "'cameras' is missing or empty"),
        (broken("cameras.realsense.K", ...), "cameras.realsense.K is missing"),
        (broken("cameras.mono.width", 0), "cameras.mono.width must be a positive integer"),
        (broken("cameras.realsense.R", [[1, 0.2, 0], [0, 1, 0], [0, 0, 1]]), "R is not a rotation"),
        (broken("cameras.realsense.t", [0, 0]), "cameras.realsense.t must be 3"),
        (broken("cameras.realsense.t", ...), "needs R and t"),
        (broken("cameras.realsense.dist", [0.1, 0.2]), "dist must hold"),
        (broken("reference", "left"), "reference 'left' is not one of the cameras"),
        (broken("cameras.mono.K", [[1, 2], [3, 4]]), "cameras.mono: K must be a finite 3x3"),
    ],
)
def test_each_malformed_rig_file_gets_its_own_clear_message(tmp_path, text, message):
    p = tmp_path / "rig.yaml"
    p.write_text(text)
    with pytest.raises(RigkitError, match=message):
        Rig.load(p)


def test_missing_rig_file_says_so(tmp_path):
    with pytest.raises(RigkitError, match="does not exist"):
        Rig.load(tmp_path / "nope.yaml")


def test_unknown_camera_name_lists_the_known_ones():
    with pytest.raises(RigkitError, match="has no camera named 'ir'; it has mono, realsense"):
        make_rig()["ir"]


def test_reads_opencv_filestorage_calibration(data_root):
    cam = read_opencv_camera(data_root / "calib/charuco_photo/tutorial_camera_charuco.yml")
    assert cam.size == (640, 480)
    assert cam.fx == pytest.approx(452.51072219637672)
    assert cam.dist[4] == pytest.approx(2.9542589406810080)


def test_opencv_filestorage_round_trip_and_rig_load(tmp_path):
    cam = Camera(1280, 720, [[910.5, 0, 640.2], [0, 911.0, 359.8], [0, 0, 1]], [0.1, -0.2, 0, 0])
    path = write_opencv_camera(tmp_path / "cam.yml", cam)
    assert read_opencv_camera(path) == cam
    rig = Rig.load(path)  # an OpenCV file loads as a one-camera rig named after the file
    assert rig["cam"] == cam
