"""Self-calibration (``rigkit.calib.selfcal``, ``rigkit selfcal``) and ``fit --method auto``.

Synthetic rigs with exact ground truth (a textured room, a distorted mono camera beside a
RealSense with degraded depth), small images so the suite stays fast; the bad-input cases each
give one sentence and exit 2; one Middlebury scene checks auto against the true calibration.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from rigkit import io
from rigkit import synthetic as sy
from rigkit.calib import selfcal_synthetic as ss
from rigkit.calib.selfcal import SelfCalError, self_calibrate
from rigkit.calib.selfcal_boot import angle_deg
from rigkit.cli import main
from rigkit.errors import RigkitError
from rigkit.fit import FITTERS
from rigkit.rig import Rig

MONO = (512, 320)
RS = (320, 240)


@pytest.fixture(scope="module")
def rig():
    return ss.true_rig(MONO, RS, k1=-0.06, seed=3)


@pytest.fixture(scope="module")
def frames(rig):
    return ss.rig_frames(rig, 3, seed=3, scene=ss.room(3, boxes=3))


@pytest.fixture(scope="module")
def mono_rays(rig):
    return ss._CachedRays(rig["mono"])  # undistorting every pixel is the slow part of a render


def pose_errors(true: Rig, est: Rig):
    T0, T1 = true.transform("mono", "realsense"), est.transform("mono", "realsense")
    return angle_deg(T1[:3, :3], T0[:3, :3]), np.linalg.norm(T1[:3, 3] - T0[:3, 3]) * 1000


def moved(rig: Rig, degrees: float, mm: float) -> Rig:
    dR = cv2.Rodrigues(np.array([1.0, 1.0, 0.0]) / np.sqrt(2) * np.deg2rad(degrees))[0]
    R, t = rig.poses["realsense"]
    return Rig(dict(rig.cameras), {"realsense": (dR @ R, t + np.array([mm, 0, 0]) / 1000)})


def test_known_intrinsics_recover_the_pose_with_an_honest_sigma(rig, frames):
    res = self_calibrate(frames, rig["realsense"], MONO, rig["mono"])
    rot, tr = pose_errors(rig, res.rig)
    assert res.mode == "known" and res.n_frames == 3 and res.n_points > 100
    assert rot < 0.3 and tr < 5.0
    assert res.rms_px < 2.5  # matched at 350x219: a pixel there is 1.8 here
    # the uncertainty is neither zero nor absurd, and within a few sigma of the true error
    s = res.sigma
    assert 0 < s["rotation_deg"] < 0.3 and 0 < s["translation_mm"] < 5
    assert rot < 5 * s["rotation_deg"] + 0.01 and tr < 5 * s["translation_mm"] + 0.2
    assert res.rig["mono"] == rig["mono"] and res.rig["realsense"] == rig["realsense"]


def test_unknown_intrinsics_recover_focal_length_and_distortion(rig, frames):
    res = self_calibrate(frames, rig["realsense"], MONO)
    mono = res.rig["mono"]
    assert res.mode == "unknown"
    assert abs(mono.fx / rig["mono"].fx - 1) < 0.01
    assert abs(mono.fy / rig["mono"].fy - 1) < 0.01
    assert abs(mono.dist[0] - rig["mono"].dist[0]) < 0.02  # k1 = -0.06
    rot, tr = pose_errors(rig, res.rig)
    assert rot < 1.0 and tr < 15  # small images: rotation trades against cx, cy
    assert rot < 4 * res.sigma["rotation_deg"] + 0.05
    assert {"fx", "fy", "k1"} <= set(res.free)
    assert 0 < res.sigma["fx_pct"] < 1


def test_the_three_uncertainty_estimators_agree_and_mean_what_they_say(rig, frames):
    got = {
        how: self_calibrate(frames, rig["realsense"], MONO, rig["mono"], conf={"uncertainty": how})
        for how in ("jackknife", "sandwich", "bootstrap")
    }
    # the same fit: only the standard deviations differ
    poses = [r.rig.transform("mono", "realsense") for r in got.values()]
    assert all(np.allclose(p, poses[0]) for p in poses)
    jk = got["jackknife"].sigma
    for how in ("sandwich", "bootstrap"):
        for k in ("rotation_deg", "translation_mm", "px_at_1m", "depth_pct"):
            assert 0.4 < got[how].sigma[k] / jk[k] < 2.5, (how, k)
    # a vector's sigma is the RMS length of its error: the per-axis ones add up to it
    assert np.isclose(np.linalg.norm(jk["translation_mm_xyz"]), jk["translation_mm"])
    with pytest.raises(RigkitError, match="uncertainty must be"):
        self_calibrate(frames, rig["realsense"], MONO, rig["mono"], conf={"uncertainty": "x"})


def test_a_rig_that_carries_depth_too_loosely_is_refused_and_auto_falls_back(rig, frames):
    mono, color, depth = frames[0]
    res = self_calibrate(frames[:1], rig["realsense"], MONO)
    d = res.sigma["depth_pct"]
    assert 0 < d < 1.0  # a well-textured frame: far inside auto's 2%
    strict = {"max_fx_std": 0.10, "max_depth_std": d / 100 / 2}
    with pytest.raises(SelfCalError, match="carry depth to within"):
        self_calibrate(frames[:1], rig["realsense"], MONO, conf=strict)
    only_rs = Rig({"realsense": rig["realsense"]})
    out = FITTERS["auto"](fill=False, selfcal=strict).fit(mono, color, depth, only_rs)
    src = out.info["rig_source"]
    assert src["source"] == "feature robust (fallback)" and "carry depth" in src["reason"]


def test_drift_is_reported_when_the_mount_moved_and_not_on_the_true_rig(rig, frames):
    same = self_calibrate(frames, rig["realsense"], MONO, start=rig).drift
    assert not same["moved"]
    d = self_calibrate(frames, rig["realsense"], MONO, start=moved(rig, 1.0, 10.0)).drift
    assert d["moved"]
    assert abs(d["rotation_deg"] - 1.0) < 0.2 and abs(d["translation_mm"] - 10.0) < 3.0


def test_single_frame_auto_fit_reprojects_with_a_self_calibrated_rig(rig, frames):
    mono, color, depth = frames[0]
    res = FITTERS["auto"](fill=False).fit(mono, color, depth, Rig({"realsense": rig["realsense"]}))
    ref = FITTERS["reproject"]().fit(mono, color, depth, rig)  # the true calibration
    both = np.isfinite(ref.depth) & np.isfinite(res.depth)
    assert both.sum() > 0.9 * np.isfinite(ref.depth).sum()
    rel = np.abs(res.depth[both] / ref.depth[both] - 1)
    assert np.mean(rel < 0.02) > 0.95
    src = res.info["rig_source"]
    assert src["source"] == "selfcal" and src["frames"] == 1 and "rotation_deg" in src["sigma"]
    t = res.info["timings"]  # the shared info schema: the self-calibration is a stage
    assert list(t) == ["selfcal", "reproject", "total"] and t["total"] >= t["selfcal"] > 0
    # with a calibrated rig it is reproject itself
    with_rig = FITTERS["auto"](fill=False).fit(mono, color, depth, rig)
    assert with_rig.info["rig_source"] == {"source": "rig"}
    assert np.array_equal(with_rig.depth, ref.depth, equal_nan=True)


def test_auto_fill_reaches_outside_the_realsense_view_and_is_right_there(rig, frames, mono_rays):
    from rigkit.fit.base import Support

    mono, color, depth = frames[0]
    R, t = ss.world_poses(3, seed=3)[0]
    gt = sy.render(ss.room(3, boxes=3), mono_rays, R, t)[1]  # the mono camera's true depth
    bare = FITTERS["reproject"]().fit(mono, color, depth, rig)
    inside = FITTERS["auto"](fill_outside=False, fill_all=False).fit(mono, color, depth, rig)
    ref = FITTERS["reproject"](fill=True).fit(mono, color, depth, rig)
    assert np.array_equal(inside.depth, ref.depth, equal_nan=True)  # = reproject's own fill
    res = FITTERS["auto"](fill_all=False).fit(mono, color, depth, rig)
    out = bare.support == Support.OUTSIDE
    assert out.sum() > 500  # the rig's blind strip is there to be filled
    got = out & (res.support == Support.FILLED)
    assert got.sum() > 0.5 * out.sum() and np.array_equal(
        res.depth[~out], inside.depth[~out], equal_nan=True
    )
    # extrapolated, not measured: slanted floor and walls run on beyond the view, so about half
    # lands within 5 % (robust's superpixel fill of the same pixels: 54-61 %)
    rel = np.abs(res.depth[got] / gt[got] - 1)
    assert np.median(rel) < 0.06 and np.mean(rel < 0.05) > 0.4 and np.mean(rel < 0.2) > 0.9
    assert res.info["counts"]["outside"] == int(np.sum(res.support == Support.OUTSIDE))
    # the default (fill_all) completes the map: what the reach left takes its row's depth
    # outside the view, else the nearest depth, marked FILLED; every pixel the reach filled
    # stays as it was
    full = FITTERS["auto"]().fit(mono, color, depth, rig)
    left = ~np.isfinite(res.depth)
    assert left.sum() > 500 and np.isfinite(full.depth).all()
    assert np.all(full.support[left] == Support.FILLED)
    assert np.array_equal(full.depth[~left], res.depth[~left])
    assert np.array_equal(full.support[~left], res.support[~left])
    assert full.info["counts"]["unknown"] == full.info["counts"]["outside"] == 0
    # most of them see no surface at all (above the room's walls: depth there is made up,
    # and marked so); those on the walls and floor (a 4 px column at the right border) lie
    # within 20 % (measured: median 12 %, 4 of 50 within 5 %; the nearest depth in 2-D, the
    # rule before the rows: median 7 %, 2 of 50)
    ev = left & np.isfinite(gt)
    rel = np.abs(full.depth[ev] / gt[ev] - 1)
    assert ev.sum() >= 30 and np.median(rel) < 0.15 and np.mean(rel < 0.2) > 0.9


def test_too_few_inliers_after_the_fit_are_refused(rig, frames):
    n = self_calibrate(frames[:1], rig["realsense"], MONO).n_points
    with pytest.raises(SelfCalError, match=f"only {n} matched points fit one rig"):
        self_calibrate(frames[:1], rig["realsense"], MONO, conf={"min_points": n + 1})


def test_single_frame_auto_falls_back_to_robust_when_it_cannot_self_calibrate(rig, frames):
    mono, color, depth = frames[0]
    only_rs = Rig({"realsense": rig["realsense"]})
    never = {"selfcal": {"min_points": 10**6}}  # no frame self-calibrates
    res = FITTERS["auto"](**never).fit(mono, color, depth, only_rs)
    robust = FITTERS["feature"]().fit(mono, color, depth)
    assert np.array_equal(res.depth, robust.depth, equal_nan=True)
    src = res.info["rig_source"]
    assert src["source"] == "feature robust (fallback)" and "matched points" in src["reason"]
    with pytest.raises(SelfCalError):
        FITTERS["auto"](fallback=None, **never).fit(mono, color, depth, only_rs)


def test_textureless_frames_are_refused_in_one_sentence(rig):
    flat = (np.full(MONO[::-1] + (3,), 120, np.uint8), np.full(RS[::-1] + (3,), 120, np.uint8))
    depth = np.full(RS[::-1], 2.0, np.float32)
    with pytest.raises(SelfCalError, match="too little texture"):
        self_calibrate([(*flat, depth)] * 2, rig["realsense"], MONO, rig["mono"])


def test_planar_scene_is_refused(rig, mono_rays):
    wall = [sy.plane([0, 0, 2.5], np.eye(3), 6.0, 4.0, seed=5)]
    T = rig.pose("realsense")
    mono, _ = sy.render(wall, mono_rays)
    color, depth = sy.render(wall, rig["realsense"], T[:3, :3], T[:3, 3])
    for known in (rig["mono"], None):
        with pytest.raises(SelfCalError, match="one plane"):
            self_calibrate([(mono, color, depth)], rig["realsense"], MONO, known)


def test_frames_without_depth_are_refused(rig, frames):
    mono, color, depth = frames[0]
    with pytest.raises(SelfCalError, match="no valid depth"):
        self_calibrate([(mono, color, np.full_like(depth, np.nan))], rig["realsense"], MONO)


@pytest.fixture(scope="module")
def folders(rig, frames, tmp_path_factory):
    root = tmp_path_factory.mktemp("selfcal")
    for sub in ("mono", "color", "depth"):
        (root / sub).mkdir()
    for i, (mono, color, depth) in enumerate(frames):
        io.write_image(root / "mono" / f"{i:03d}.png", mono)
        io.write_image(root / "color" / f"{i:03d}.png", color)
        io.write_depth(root / "depth" / f"{i:03d}.png", depth)
    Rig({"realsense": rig["realsense"]}).save(root / "rs.yaml")
    return root


def _args(root, *extra):
    return [
        "selfcal",
        "--image",
        str(root / "mono"),
        "--color",
        str(root / "color"),
        "--depth",
        str(root / "depth"),
        "--intrinsics",
        f"realsense={root / 'rs.yaml'}",
        *extra,
    ]


def test_cli_selfcal_writes_a_rig_file_and_report(rig, folders, tmp_path, capsys):
    out, rep = tmp_path / "rig.yaml", tmp_path / "report.json"
    assert main(_args(folders, "--out", str(out), "--report", str(rep))) == 0
    got = Rig.load(out)  # the contract: it loads as any rig file
    assert set(got.cameras) == {"mono", "realsense"} and got.reference == "mono"
    assert abs(got["mono"].fx / rig["mono"].fx - 1) < 0.01
    report = json.loads(rep.read_text())
    assert report["frames"] == 3 and report["points"] > 100 and report["rms_px"] < 2.5
    assert report["mono_intrinsics"] == "unknown" and "translation_mm" in report["sigma"]
    assert got.extra["selfcal"]["points"] == report["points"]
    assert "wrote" in capsys.readouterr().out
    # the drift check against the rig it just wrote: no movement
    out2 = tmp_path / "rig2.yaml"
    assert main(_args(folders, "--rig", str(out), "--out", str(out2))) == 0
    assert "no drift beyond the noise" in capsys.readouterr().out


def test_cli_refuses_frames_one_input_lacks_in_one_sentence(folders, tmp_path, capsys):
    """selfcal pairs as every batch does (io.pair_frames): the stems --depth lacks are named."""
    depth = tmp_path / "depth"
    depth.mkdir()
    for f in sorted((folders / "depth").iterdir())[:2]:
        (depth / f.name).write_bytes(f.read_bytes())
    args = _args(folders, "--out", str(tmp_path / "rig.yaml"))
    args[args.index("--depth") + 1] = str(depth)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert "--depth has no file for" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "rig.yaml").exists()


def test_cli_refuses_textureless_and_depthless_frames_with_exit_2(rig, tmp_path, capsys):
    for name, color, depth in (
        ("flat", np.full(RS[::-1] + (3,), 90, np.uint8), np.full(RS[::-1], 2.0, np.float32)),
        ("nodepth", None, np.full(RS[::-1], np.nan, np.float32)),
    ):
        root = tmp_path / name
        for sub in ("mono", "color", "depth"):
            (root / sub).mkdir(parents=True)
        mono = np.full(MONO[::-1] + (3,), 90, np.uint8)
        io.write_image(root / "mono" / "0.png", mono)
        io.write_image(root / "color" / "0.png", color if color is not None else mono[:240, :320])
        io.write_depth(root / "depth" / "0.png", depth)
        Rig({"realsense": rig["realsense"]}).save(root / "rs.yaml")
        assert main(_args(root, "--out", str(root / "rig.yaml"))) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert ("too little texture" if name == "flat" else "no valid depth") in err
        assert not (root / "rig.yaml").exists()


def test_cli_fit_auto_self_calibrates_then_reprojects_every_frame(rig, folders, tmp_path):
    out = tmp_path / "depth"
    args = [
        "fit",
        "--method",
        "auto",
        "--image",
        str(folders / "mono"),
        "--color",
        str(folders / "color"),
        "--depth",
        str(folders / "depth"),
        "--intrinsics",
        f"realsense={folders / 'rs.yaml'}",
        "--out",
        str(out),
        "--set",
        "frames=2",
        "--set",
        "fill=false",  # the hole filling is not what this tests (and costs a JIT compile)
    ]
    assert main(args) == 0
    assert len(list(out.glob("*.png"))) == 3
    import yaml

    rec = yaml.safe_load((out / "rigkit-fit.conf.yaml").read_text())
    assert rec["method"] == "auto" and rec["rig_source"]["frames"] == 2
    assert rec["rig_source"]["sigma"]["rotation_deg"] > 0
    assert rec["routes"] == {"selfcal": ["000", "001", "002"]}
    d = io.read_depth(out / "000.png")
    assert np.isfinite(d).mean() > 0.5


def test_cli_fit_auto_falls_back_to_robust_per_frame_when_selfcal_is_refused(
    folders, tmp_path, caplog
):
    out = tmp_path / "depth"
    args = ["fit", "--method", "auto", "--image", str(folders / "mono"), "--color"]
    args += [str(folders / "color"), "--depth", str(folders / "depth"), "--out", str(out)]
    args += ["--intrinsics", f"realsense={folders / 'rs.yaml'}", "--set", "fill=false"]
    args += ["--set", "selfcal={max_fx_std: 0.10, min_points: 1000000}"]  # always refused
    with caplog.at_level("WARNING"):
        assert main(args) == 0
    # said once (the CLI logs warnings to stderr), not once per frame
    said = [r.getMessage() for r in caplog.records if "falls back to feature" in r.getMessage()]
    assert len(said) == 1 and "refused" in said[0] and "robust" in said[0]
    import yaml

    rec = yaml.safe_load((out / "rigkit-fit.conf.yaml").read_text())
    assert rec["rig_source"]["source"] == "feature robust (fallback)"
    assert "matched points" in rec["rig_source"]["reason"]
    assert rec["routes"] == {"feature robust (fallback)": ["000", "001", "002"]}
    mono, color = (
        io.read_image(folders / "mono" / "001.png"),
        io.read_image(folders / "color" / "001.png"),
    )
    depth = io.read_depth(folders / "depth" / "001.png")
    robust = FITTERS["feature"](fill=False).fit(mono, color, depth).depth  # as auto's fill=false
    got = io.read_depth(out / "001.png")
    assert np.isfinite(got).mean() > 0.3
    assert np.array_equal(np.isfinite(got), np.isfinite(robust))
    assert np.nanmax(np.abs(got - robust)) < 0.001  # the file's millimetres


def test_cli_fit_auto_without_realsense_intrinsics_is_refused(folders, tmp_path, capsys):
    args = ["fit", "--method", "auto", "--image", str(folders / "mono"), "--color"]
    args += [str(folders / "color"), "--depth", str(folders / "depth"), "--out", str(tmp_path)]
    assert main(args) == 2
    assert "RealSense intrinsics" in capsys.readouterr().err


def test_cli_selfcal_on_the_real_recording_recovers_a_rescaled_view(data_root, tmp_path, capsys):
    """Real D435 colour + depth (--bag, factory intrinsics); the 'mono' image is the colour
    frame enlarged 1.5x, so the true rig is known: the same pose and fx 1.5x the RealSense's."""
    from rigkit.io.realsense import open_recording

    bag = data_root / "realsense" / "single_depth_color_640x480.bag"
    with open_recording(bag) as rec:
        rs_cam = rec.rig()["realsense"]
        frame = next(rec.frames(align="auto"))
    (tmp_path / "mono").mkdir()
    big = cv2.resize(frame.color, (960, 720), interpolation=cv2.INTER_CUBIC)
    io.write_image(tmp_path / "mono" / "view.png", big)  # no time in its name: first frame
    out = tmp_path / "rig.yaml"
    args = ["selfcal", "--image", str(tmp_path / "mono"), "--bag", str(bag), "--out", str(out)]
    assert main(args) == 0, capsys.readouterr().err
    got = Rig.load(out)
    true = rs_cam.scaled(960, 720)
    assert abs(got["mono"].fx / true.fx - 1) < 0.005 and abs(got["mono"].cx - true.cx) < 2
    T = got.transform("mono", "realsense")
    assert angle_deg(T[:3, :3], np.eye(3)) < 0.1 and np.linalg.norm(T[:3, 3]) < 0.002
    assert got["realsense"] == rs_cam  # the factory intrinsics, as the recording holds them


def test_cli_fit_auto_on_a_recording_falls_back_when_selfcal_is_refused(data_root, tmp_path):
    """The --bag route of auto's fallback: refused self-calibration, every frame robust."""
    import yaml

    from rigkit.io.realsense import open_recording

    bag = data_root / "realsense" / "single_depth_color_640x480.bag"
    with open_recording(bag) as rec:
        frame = next(rec.frames(align="auto"))
    (tmp_path / "mono").mkdir()
    big = cv2.resize(frame.color, (960, 720), interpolation=cv2.INTER_CUBIC)
    io.write_image(tmp_path / "mono" / "view.png", big)
    out = tmp_path / "depth.png"
    args = ["fit", "--method", "auto", "--image", str(tmp_path / "mono" / "view.png")]
    args += ["--bag", str(bag), "--out", str(out), "--set", "fill=false"]
    args += ["--set", "selfcal={max_fx_std: 0.10, min_points: 1000000}"]  # always refused
    assert main(args) == 0
    rec = yaml.safe_load(out.with_suffix(".conf.yaml").read_text())
    assert rec["rig_source"]["source"] == "feature robust (fallback)"
    assert rec["routes"] == {"feature robust (fallback)": ["view"]}
    assert np.isfinite(io.read_depth(out)).mean() > 0.1
