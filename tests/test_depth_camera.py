"""The camera recorded beside a depth map (NAME.rig.yaml), and `rigkit eval` refusing a map that
lies on another camera than its ground truth; stereo and reproject depth on the demo's grid."""

import json

import numpy as np
import pytest

from rigkit import io
from rigkit.camera import Camera
from rigkit.cli import main
from rigkit.compare import realsense_view
from rigkit.datasets import bundled_scene
from rigkit.evaluate import camera_offset_px
from rigkit.rig import Rig

K = [[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]]


def _maps(tmp_path, pred_cam, gt_cam):
    gt = np.full((48, 64), 2.0, np.float32)
    io.write_depth(tmp_path / "gt.png", gt, camera=gt_cam)
    io.write_depth(tmp_path / "pred.png", gt * 1.01, camera=pred_cam)
    return ["eval", "--pred", str(tmp_path / "pred.png"), "--gt", str(tmp_path / "gt.png")]


def test_write_depth_records_the_camera_and_reads_it_back(tmp_path):
    cam = Camera(64, 48, K, [0.1, 0, 0, 0])
    io.write_depth(tmp_path / "z.npy", np.ones((48, 64), np.float32), camera=cam)
    assert io.depth_camera_path(tmp_path / "z.npy") == tmp_path / "z.rig.yaml"
    assert io.read_depth_camera(tmp_path / "z.npy") == cam
    # written again without a camera, the stale record goes: it would describe another map
    io.write_depth(tmp_path / "z.npy", np.ones((48, 64), np.float32))
    assert io.read_depth_camera(tmp_path / "z.npy") is None
    with pytest.raises(ValueError, match="camera is 64x48 but the depth map is 32x24"):
        io.write_depth(tmp_path / "w.png", np.ones((24, 32), np.float32), camera=cam)


def test_eval_refuses_a_map_on_another_camera(tmp_path, capsys):
    other = Camera(64, 48, [[106.0, 0, 33.0], [0, 106.0, 23.5], [0, 0, 1]])
    assert main(_maps(tmp_path, other, Camera(64, 48, K))) == 2
    err = capsys.readouterr().err
    assert "lies on another camera than its ground truth" in err and "fx 106.0" in err
    assert err.count("\n") == 1  # one sentence, no traceback


def test_eval_scores_maps_on_one_camera_or_with_no_record(tmp_path, capsys):
    nearly = Camera(64, 48, [[100.0, 0, 31.6], [0, 100.0, 23.5], [0, 0, 1]])  # 0.1 px off
    assert main(_maps(tmp_path, nearly, Camera(64, 48, K))) == 0
    assert "pred" in capsys.readouterr().out
    assert main(_maps(tmp_path, None, Camera(64, 48, K))) == 0  # unknown: nothing to check


def test_camera_offset_sees_distortion_and_size():
    a = Camera(64, 48, K)
    assert camera_offset_px(a, a) < 1e-9
    assert camera_offset_px(a, Camera(64, 48, K, [-0.2, 0, 0, 0])) > 0.5
    assert camera_offset_px(a, Camera(63, 48, K)) == np.inf


def test_guide_stereo_and_reproject_score_on_the_ground_truths_grid(tmp_path, capsys):
    # the files `rigkit demo` writes, and guide sections 4-6 run on them
    frame = realsense_view(bundled_scene(), scale=0.5, degrade=True, seed=0)
    d = tmp_path
    frame.rig.save(d / "rig.yaml")
    io.write_image(d / "mono.png", frame.mono)
    io.write_image(d / "realsense_color.png", frame.rs_color)
    io.write_depth(d / "realsense_depth.png", frame.rs_depth)
    io.write_depth(d / "gt_depth.png", frame.gt, camera=Rig({"mono": frame.rig["mono"]}))
    rig = ["--rig", str(d / "rig.yaml")]
    fit = ["fit", "--method", "reproject", *rig, "--image", str(d / "mono.png")]
    assert main([*fit, "--depth", str(d / "realsense_depth.png"), "--out", str(d / "rep.png")]) == 0
    stereo = ["stereo", *rig, "--left-camera", "mono", "--right-camera", "realsense"]
    stereo += ["--left", str(d / "mono.png"), "--right", str(d / "realsense_color.png")]
    assert main([*stereo, "--out-depth", str(d / "st.png")]) == 0
    assert main([*stereo, "--out-depth", str(d / "st_rect.png"), "--rectified-grid"]) == 0
    cams = [io.read_depth_camera(d / f) for f in ("rep.png", "st.png", "gt_depth.png")]
    assert cams[0] == cams[1] == cams[2] == frame.rig["mono"]
    capsys.readouterr()
    medrel = {}
    for name in ("rep", "st"):
        js = d / f"{name}.json"
        ev = ["eval", "--pred", str(d / f"{name}.png"), "--gt", str(d / "gt_depth.png")]
        assert main([*ev, "--json", str(js)]) == 0
        medrel[name] = json.loads(js.read_text())["overall"]["median_rel"]
    # on one grid stereo is as accurate as reprojection (0.0041 measured); on the rectified grid
    # (fx 1055 against 999) it scored 0.0198 before eval learnt to refuse it
    assert medrel["rep"] < 0.01 and medrel["st"] < 0.01
    assert main(["eval", "--pred", str(d / "st_rect.png"), "--gt", str(d / "gt_depth.png")]) == 2
    assert "lies on another camera" in capsys.readouterr().err
