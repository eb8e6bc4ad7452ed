"""Board files, printable boards, detection variants, pairing, the report, and the CLI of
`rigkit board` / `rigkit calibrate`, including every bad-input message."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from rigkit.calib import BoardDetector, board_from_dict, load_board, write_board
from rigkit.calib.board import board_image
from rigkit.calib.detect import CameraViews, pair_keys, timestamp_keys
from rigkit.calib.solve import projection_difference
from rigkit.calib.views import random_board_poses, render_rig_views
from rigkit.camera import Camera
from rigkit.cli import main
from rigkit.errors import RigkitError
from rigkit.rig import Rig
from rigkit.synthetic import example_rig

REPO = Path(__file__).resolve().parents[2]
SMALL = {
    "type": "charuco",
    "squares": [7, 5],
    "square": 0.03,
    "marker": 0.022,
    "dictionary": "DICT_5X5_100",
}


def _board_file(tmp_path, **changes) -> Path:
    data = {**SMALL, **changes}
    p = tmp_path / ("board" + "".join(f"_{k}{v}" for k, v in changes.items()) + ".yaml")
    p.write_text(yaml.safe_dump(data))
    return p


def _run(capsys, *argv) -> tuple[int, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


# -- board files ------------------------------------------------------------------------------
def test_every_preset_loads_and_renders(tmp_path):
    for preset in sorted((REPO / "calib" / "boards").glob("*.yaml")):
        spec = load_board(preset)
        img = board_image(spec, dpi=72, margin_mm=5)
        assert img.dtype == np.uint8 and img.ndim == 2, preset.name


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"marker": 0.03}, "must be smaller than the square"),
        ({"marker": 0.04}, "must be smaller than the square"),
        ({"dictionary": "DICT_9X9_7"}, "unknown dictionary"),
        ({"squares": [7]}, "squares must be"),
        ({"square": 30}, "did you mean 0.03"),
        ({"type": "circles"}, "type must be"),
        ({"sqaure": 0.03}, "unknown key 'sqaure'"),
        ({"squares": [40, 40], "dictionary": "DICT_4X4_50"}, "holds only 50"),
    ],
)
def test_bad_board_files_get_one_clear_sentence(changes, message):
    with pytest.raises(RigkitError, match=re.escape(message)):
        board_from_dict({**SMALL, **changes})


def test_printable_board_is_true_scale_with_its_parameters_in_the_margin(tmp_path):
    spec = board_from_dict(SMALL)
    img = board_image(spec, dpi=300, margin_mm=10)
    m = round(10 / 25.4 * 300)
    assert img.shape[1] == round(0.21 / 0.0254 * 300) + 2 * m  # 210 mm wide pattern
    # the pattern's first black square starts exactly at the margin
    assert img[m + 5, m - 1] == 255 and img[m + 5, m + 1] == 0
    assert (img[m + round(0.15 / 0.0254 * 300) + 5 :] < 128).any()  # caption in the margin
    # the board detects in its own image with every corner
    assert len(BoardDetector(spec).detect(img)) == spec.n_corners


def test_board_pdf_page_has_the_physical_size(tmp_path):
    spec = board_from_dict(SMALL)
    out = write_board(spec, tmp_path / "b.pdf", dpi=200, margin_mm=10)
    data = out.read_bytes()
    assert data.startswith(b"%PDF")
    box = [float(v) for v in re.search(rb"/MediaBox \[ ([^\]]+)\]", data).group(1).split()]
    assert abs(box[2] / 72 * 25.4 - 230) < 0.5  # 210 mm pattern + 2 x 10 mm margin


def test_rigkit_board_cli_writes_png_and_rejects_bad_boards(tmp_path, capsys):
    out = tmp_path / "board.png"
    rc, text = _run(capsys, "board", "--board", str(_board_file(tmp_path)), "--out", str(out))
    assert rc == 0 and out.is_file() and "210.0 x 150.0 mm" in text
    rc, text = _run(
        capsys, "board", "--board", str(_board_file(tmp_path, marker=0.05)), "--out", str(out)
    )
    assert rc == 2 and "must be smaller than the square" in text


# -- detection --------------------------------------------------------------------------------
def test_legacy_and_inverted_variants_detect_only_with_the_right_flag():
    even = {**SMALL, "squares": [5, 6]}
    old = board_image(board_from_dict({**even, "legacy": True}), dpi=100)
    assert len(BoardDetector(board_from_dict({**even, "legacy": True})).detect(old)) == 20
    assert BoardDetector(board_from_dict(even)).detect(old) is None
    inv = board_from_dict({**SMALL, "inverted": True})
    img = board_image(inv, dpi=100)
    assert len(BoardDetector(inv).detect(img)) == 24
    assert BoardDetector(board_from_dict(SMALL)).detect(img) is None


def test_chessboard_detection_gives_ordered_ids_and_board_points():
    spec = board_from_dict({"type": "chessboard", "squares": [9, 6], "square": 0.025})
    img = board_image(spec, dpi=100, margin_mm=15)
    d = BoardDetector(spec).detect(img)
    assert len(d) == 54 and np.array_equal(d.ids, np.arange(54))
    assert np.allclose(d.object_points[10], [0.025, 0.025, 0])


def test_pairing_by_stem_then_by_trailing_number():
    def cv(name, keys):
        return CameraViews(name, (640, 480), dict.fromkeys(keys), len(keys))

    same = pair_keys({"a": cv("a", ["x1", "x2"]), "b": cv("b", ["x2", "x3"])})
    assert same["a"] == {"x1": "x1", "x2": "x2"}
    num = pair_keys({"l": cv("l", ["left01", "left02"]), "r": cv("r", ["right01", "right02"])})
    assert num["l"]["left02"] == num["r"]["right02"] == "2"


def test_timestamps_csv_pairs_video_frames_by_sync_index(tmp_path):
    csv = tmp_path / "timestamps.csv"
    csv.write_text(
        "sync_index,cam_id,frame_index,frame_time\n5,0,10,1.0\n5,1,20,1.0\n6,0,11,1.1\n6,1,21,1.1\n"
    )
    views = {
        "a": CameraViews("a", (8, 8), dict.fromkeys(["0", "1"]), 2),
        "b": CameraViews("b", (8, 8), dict.fromkeys(["1"]), 2),
    }
    keys = timestamp_keys(csv, views, {"a": "cam_0.mp4", "b": "cam_1.mp4"})
    assert keys == {"a": {"0": "5", "1": "6"}, "b": {"1": "6"}}


def test_projection_difference_is_zero_for_one_model_and_sees_a_principal_point_shift():
    cam = Camera(640, 480, [[500, 0, 320], [0, 500, 240], [0, 0, 1]], [-0.1, 0.01, 0, 0, 0])
    assert projection_difference(cam, cam)["max_px"] < 1e-6
    K = cam.K.copy()
    K[0, 0] *= 1.01
    d = projection_difference(cam, Camera(640, 480, K, cam.dist))
    assert 1.0 < d["max_px"] < 5.0


# -- the calibrate command, end to end --------------------------------------------------------
@pytest.fixture(scope="module")
def small_rig_images(tmp_path_factory):
    """A 640x480 + 480x360 rig, 14 board poses, written as a/NN.png and b/NN.png."""
    root = tmp_path_factory.mktemp("captures")
    spec = board_from_dict(SMALL)
    rig = example_rig(mono_size=(640, 480), rs_size=(480, 360), mono_dist=[-0.1, 0.01, 0, 0, 0])
    poses = random_board_poses(spec, rig["mono"], 14, seed=5, distance=(0.35, 0.6))
    imgs = render_rig_views(spec, rig, poses)
    for name, folder in (("mono", "a"), ("realsense", "b")):
        (root / folder).mkdir()
        for i, img in enumerate(imgs[name]):
            cv2.imwrite(str(root / folder / f"{i:02d}.png"), img)
    return root, rig


def test_calibrate_cli_writes_a_loadable_rig_and_a_report(small_rig_images, tmp_path, capsys):
    root, truth = small_rig_images
    board = _board_file(tmp_path)
    out, rep = tmp_path / "rig.yaml", tmp_path / "report.json"
    rc, text = _run(
        capsys, "calibrate", "--board", str(board), "--camera", f"mono={root / 'a'}",
        "--camera", f"realsense={root / 'b' / '*.png'}", "--out", str(out), "--report", str(rep),
    )  # fmt: skip
    assert rc == 0, text
    rig = Rig.load(out)
    assert rig.reference == "mono" and set(rig.cameras) == {"mono", "realsense"}
    assert abs(rig.baseline("mono", "realsense") / 0.05 - 1) < 0.02
    assert np.allclose(rig.poses["realsense"][1], truth.poses["realsense"][1], atol=0.002)
    report = json.loads(rep.read_text())
    assert set(report["cameras"]) == {"mono", "realsense"}
    cam = report["cameras"]["mono"]
    for key in ("rms_px", "per_view_rms_px", "rejected_views", "std", "coverage"):
        assert key in cam
    assert "max_px" in cam["cross_validation"]
    assert report["pairs"][0]["baseline_m"] > 0 and "rotation_deg" in report["pairs"][0]
    assert cv2.imread(str(rep.with_suffix(".png"))) is not None
    assert "baseline" in text


def test_calibrate_cli_fix_intrinsics_from_an_opencv_yml(small_rig_images, tmp_path, capsys):
    from rigkit.io import write_opencv_camera

    root, truth = small_rig_images
    yml = write_opencv_camera(tmp_path / "rs.yml", truth["realsense"])
    out = tmp_path / "rig.yaml"
    rc, text = _run(
        capsys, "calibrate", "--board", str(_board_file(tmp_path)), "--camera",
        f"mono={root / 'a'}", "--camera", f"realsense={root / 'b'}",
        "--fix-intrinsics", f"realsense={yml}", "--out", str(out),
    )  # fmt: skip
    assert rc == 0, text
    assert np.allclose(Rig.load(out)["realsense"].K, truth["realsense"].K)


def _calibrate(capsys, tmp_path, board, *cams):
    args = ["calibrate", "--board", str(board), "--out", str(tmp_path / "r.yaml")]
    for c in cams:
        args += ["--camera", c]
    return _run(capsys, *args)


def test_bad_input_gets_a_clear_message_and_a_nonzero_exit(small_rig_images, tmp_path, capsys):
    root, _ = small_rig_images
    board = _board_file(tmp_path)
    noise = tmp_path / "noise"
    noise.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(noise / f"{i}.png"), rng.integers(0, 255, (120, 160), np.uint8))
    few = tmp_path / "few"
    few.mkdir()
    for i in range(2):
        (few / f"{i:02d}.png").write_bytes((root / "a" / f"{i:02d}.png").read_bytes())
    disjoint = tmp_path / "late"
    disjoint.mkdir()
    for i in range(7, 14):
        (disjoint / f"x{i + 20}.png").write_bytes((root / "b" / f"{i:02d}.png").read_bytes())
    early = tmp_path / "early"
    early.mkdir()
    for i in range(7):
        (early / f"y{i}.png").write_bytes((root / "a" / f"{i:02d}.png").read_bytes())
    cases = [
        ((board, f"mono={noise}"), "was not found in any of its 3 frames"),
        ((board, f"mono={few}"), "only 2 views show enough of the board"),
        ((board, f"mono={early}", f"rs={disjoint}"), "has no common view of the board"),
        ((_board_file(tmp_path, marker=0.05), f"mono={root / 'a'}"), "smaller than the square"),
        ((_board_file(tmp_path, dictionary="DICT_7X7_7"), f"mono={root}"), "unknown dictionary"),
        ((board, f"mono={tmp_path / 'missing'}"), "does not exist"),
        ((board, "mono"), "expects NAME=VALUE"),
    ]
    for args, message in cases:
        rc, text = _calibrate(capsys, tmp_path, *args)
        assert rc == 2, (message, text)
        assert message in text, (message, text)
        assert "Traceback" not in text


def test_a_board_never_found_suggests_the_inverted_or_legacy_flag(
    small_rig_images, tmp_path, capsys
):
    root, _ = small_rig_images
    rc, text = _calibrate(capsys, tmp_path, _board_file(tmp_path, inverted=True), f"m={root / 'a'}")
    assert rc == 2 and "inverted: False" in text


def test_coverage_flags_the_edges_no_corner_reached():
    from rigkit.calib.report import coverage

    centre = np.array([[300.0, 200.0], [340.0, 260.0], [320.0, 240.0]])
    cov = coverage(centre, (640, 480))
    assert cov["edges_covered"] == {"left": False, "right": False, "top": False, "bottom": False}
    assert 0 < cov["covered_fraction"] < 0.1
    rim = np.array([[5.0, 240.0], [635.0, 240.0], [320.0, 3.0], [320.0, 477.0]])
    assert all(coverage(rim, (640, 480))["edges_covered"].values())


# -- caliscope's workflow ---------------------------------------------------------------------
def _tiny_video(path: Path, frames: int) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (64, 48))
    for i in range(frames):
        w.write(np.full((48, 64, 3), 10 * i, np.uint8))
    w.release()
    return path


def test_older_timestamps_csv_maps_frame_times_to_video_frames(tmp_path):
    a = _tiny_video(tmp_path / "cam_0.mp4", 3)
    b = _tiny_video(tmp_path / "cam_1.mp4", 3)
    assert cv2.VideoCapture(str(a)).get(cv2.CAP_PROP_FRAME_COUNT) == 3
    csv = tmp_path / "timestamps.csv"
    # caliscope's older file: no frame_index; rows out of order; sync 7 has no cam_1 frame
    csv.write_text(
        "sync_index,cam_id,frame_time\n"
        "6,0,100.20\n5,0,100.10\n5,1,100.11\n7,0,100.30\n6,1,100.21\n8,1,100.41\n"
    )
    views = {
        "a": CameraViews("a", (64, 48), dict.fromkeys(["0", "1", "2"]), 3),
        "b": CameraViews("b", (64, 48), dict.fromkeys(["0", "2"]), 3),
    }
    keys = timestamp_keys(csv, views, {"a": str(a), "b": str(b)})
    assert keys == {"a": {"0": "5", "1": "6", "2": "7"}, "b": {"0": "5", "2": "8"}}
    # one frame time too few for cam_1: they cannot be matched, and it says so in one sentence
    csv.write_text("sync_index,cam_id,frame_time\n5,0,1.0\n6,0,1.1\n7,0,1.2\n5,1,1.0\n6,1,1.1\n")
    with pytest.raises(RigkitError, match="frame times cannot be matched to video frames"):
        timestamp_keys(csv, views, {"a": str(a), "b": str(b)})


def test_caliscope_camera_array_round_trips(tmp_path):
    from rigkit.calib.caliscope import read_caliscope_array, write_caliscope_array

    base = example_rig(mono_size=(640, 480), mono_dist=[-0.1, 0.01, 0.001, -0.002, 0.003])
    rig = Rig({"cam0": base["mono"], "cam2": base["realsense"]},
              {"cam2": base.poses["realsense"]}, "cam0")  # fmt: skip
    path = write_caliscope_array(rig, tmp_path / "camera_array.toml", {"cam0": 0.2})
    text = path.read_text()
    assert "[cameras.0]" in text and "[cameras.2]" in text and "error = 0.2" in text
    back = read_caliscope_array(path)
    assert set(back.cameras) == {"cam0", "cam2"}
    for n in rig.cameras:
        assert np.allclose(back[n].K, rig[n].K) and back[n].size == rig[n].size, n
        assert np.allclose(back[n].dist[:5], np.r_[rig[n].dist, np.zeros(5)][:5]), n
        assert np.allclose(back.poses[n][0], rig.poses[n][0], atol=1e-12), n
        assert np.allclose(back.poses[n][1], rig.poses[n][1], atol=1e-12), n
    # and caliscope's own file survives a read, a write and a read unchanged
    theirs = REPO.parent / "shared" / "data" / "calib" / "caliscope_4cam" / "camera_array.toml"
    if theirs.is_file():
        one = read_caliscope_array(theirs)
        two = read_caliscope_array(write_caliscope_array(one, tmp_path / "again.toml"))
        for n in one.cameras:
            assert np.allclose(one[n].K, two[n].K) and np.allclose(one[n].dist, two[n].dist)
            assert np.allclose(one.poses[n][1], two.poses[n][1], atol=1e-12)


def test_calibrate_cli_caliscope_workflow(small_rig_images, tmp_path, capsys):
    """--intrinsics-from a separate capture, --fix-intrinsics from a caliscope file by camera
    number, and --caliscope-out."""
    from rigkit.calib.caliscope import read_caliscope_array, write_caliscope_array

    root, truth = small_rig_images
    board = str(_board_file(tmp_path))
    out, toml = tmp_path / "rig.yaml", tmp_path / "camera_array.toml"
    rc, text = _run(
        capsys, "calibrate", "--board", board, "--camera", f"mono={root / 'a'}",
        "--camera", f"realsense={root / 'b'}", "--intrinsics-from", f"realsense={root / 'b'}",
        "--out", str(out), "--caliscope-out", str(toml),
    )  # fmt: skip
    assert rc == 0, text
    rig = Rig.load(out)
    caps = rig.extra["calibration"]["intrinsics_from_captures"]
    assert caps["realsense"]["views"] >= 10
    assert abs(rig["realsense"].fx / truth["realsense"].fx - 1) < 0.03  # 14 views of 480x360
    assert str(toml) in text
    back = read_caliscope_array(toml)
    assert np.allclose(back["cam1"].K, rig["realsense"].K)
    assert np.allclose(back.poses["cam1"][1], rig.poses["realsense"][1])
    # a caliscope file fixes the cameras whose names end with its cam_ids
    given = Rig({"x0": truth["mono"], "x1": truth["realsense"]}, {}, "x0")
    array = write_caliscope_array(given, tmp_path / "given.toml")
    rc, text = _run(
        capsys, "calibrate", "--board", board, "--camera", f"m0={root / 'a'}",
        "--camera", f"rs1={root / 'b'}", "--fix-intrinsics", str(array), "--out", str(out),
    )  # fmt: skip
    assert rc == 0, text
    rig = Rig.load(out)
    assert np.allclose(rig["rs1"].K, truth["realsense"].K)
    assert np.allclose(rig["m0"].K, truth["mono"].K)
    rc, text = _run(
        capsys, "calibrate", "--board", board, "--camera", f"m={root / 'a'}",
        "--fix-intrinsics", str(array), "--out", str(out),
    )  # fmt: skip
    assert rc == 2 and "none of which is one of m" in text
