"""Recordings of every shape (issue 12): depth only, colour only, depth + IR, missing extrinsics,
invalid depth stored as 65535 or beyond the range, low frame rates, and the real D435 recording
end to end. Recordings the shared data lacks are written here by pyrealsense2's own recorder
(``rigkit.io.realsense_record.write_bag``)."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import yaml

from rigkit import _deps, cli
from rigkit import synthetic as syn
from rigkit.camera import Camera
from rigkit.errors import RigkitError
from rigkit.io import read_depth, write_depth, write_image
from rigkit.io import realsense_frames as rsf
from rigkit.io.realsense import Recording
from rigkit.io.realsense_record import write_bag
from rigkit.rig import Rig

_deps.realsense("the RealSense tests")
f32 = np.float32
REAL_BAG = "realsense/single_depth_color_640x480.bag"


@functools.lru_cache(maxsize=1)
def _scene():  # building the scene takes seconds on a busy machine: once per module
    return syn.default_scene()


def _cam(w, h, f):
    return Camera(w, h, [[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]], [])


CAM = _cam(80, 60, 60.0)


def _frames(n, seed=0, ir=False):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        fr = {
            "color": rng.integers(0, 256, (60, 80, 3), dtype=np.uint8),
            "depth": rng.uniform(0.5, 2.0, (60, 80)).astype(f32),
            "timestamp": 1000.0 + 33.4 * i,
        }
        if ir:
            fr["ir1"] = fr["ir2"] = rng.integers(0, 256, (60, 80), dtype=np.uint8)
        out.append(fr)
    return out


def _info(capsys, bag, tmp_path):
    out = tmp_path / f"{bag.stem}.yaml"
    code = cli.main(["realsense-info", "--bag", str(bag), "--out", str(out)])
    text = capsys.readouterr()
    return code, (Rig.load(out) if code == 0 else None), text.out + text.err


# -- shapes -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "shape, kwargs, cameras, lacks",
    [
        ("depth", dict(streams=("depth",)), ["realsense_depth"], "no colour stream"),
        ("color", dict(streams=("color",)), ["realsense"], "no depth stream"),
        (
            "depth_ir",  # the crash of issue 12: no extrinsics from depth to the IR imagers
            dict(streams=("depth",), ir=True, extrinsics=False),
            ["realsense_depth"],
            "no extrinsics between realsense_depth and realsense_ir1",
        ),
        ("depth_ir_ext", dict(streams=("depth",), ir=True), None, "no colour stream"),
        (
            "no_ext",
            dict(extrinsics=False),
            ["realsense"],
            "no extrinsics between realsense and realsense_depth",
        ),
    ],
)
def test_every_recording_shape_gives_a_rig_of_what_it_has_and_says_what_it_lacks(
    tmp_path, capsys, shape, kwargs, cameras, lacks
):
    bag = write_bag(
        tmp_path / f"{shape}.db3", _frames(2, ir=kwargs.get("ir", False)), CAM, **kwargs
    )
    code, rig, text = _info(capsys, bag, tmp_path)
    assert code == 0, text
    want = cameras or ["realsense_depth", "realsense_ir1", "realsense_ir2"]
    assert list(rig.cameras) == want
    assert lacks in text and "note:" in text
    if cameras is None:  # with extrinsics, the IR pair comes out 50 mm apart
        assert abs(rig.baseline("realsense_ir1", "realsense_ir2") - 0.05) < 1e-6


def test_a_depth_only_recording_fits_with_the_users_rig_and_refuses_colour_methods(
    tmp_path, capsys
):
    scene = _scene()
    _, z = syn.render(scene, CAM)
    bag = write_bag(
        tmp_path / "d.db3",
        [{"depth": z, "timestamp": 1000.0 + 33.4 * i} for i in range(3)],
        None,
        CAM,
        streams=("depth",),
    )
    mono = _cam(100, 75, 75.0)
    img, truth = syn.render(scene, mono)
    write_image(tmp_path / "1033.4.png", img)
    rig = Rig({"mono": mono, "realsense_depth": CAM}, {}, "mono")
    # the rig's 'realsense' camera is unused on the straight route; the user's rig is read
    # before any factory calibration, which this recording cannot give
    rig = Rig({"mono": mono, "realsense": CAM, "realsense_depth": CAM}, {}, "mono")
    rig.save(tmp_path / "rig.yaml")
    base = ["fit", "--rig", str(tmp_path / "rig.yaml"), "--bag", str(bag)]
    base += ["--image", str(tmp_path / "1033.4.png"), "--out", str(tmp_path / "o.npy")]
    assert cli.main(base + ["--method", "reproject"]) == 0, capsys.readouterr().err
    got = read_depth(tmp_path / "o.npy")
    known = np.isfinite(got) & np.isfinite(truth)
    assert known.mean() > 0.9
    assert np.median(np.abs(got[known] - truth[known])) < 1e-3
    assert cli.main(base + ["--method", "feature"]) == 2
    err = capsys.readouterr().err
    assert "no colour stream" in err and "Traceback" not in err
    # without a realsense_depth camera in the rig, the recording cannot place the depth camera
    Rig({"mono": mono, "realsense": CAM}, {}, "mono").save(tmp_path / "rig2.yaml")
    base[2] = str(tmp_path / "rig2.yaml")
    assert cli.main(base + ["--method", "reproject"]) == 2
    assert "'realsense_depth' camera" in capsys.readouterr().err


def test_recording_without_extrinsics_fits_with_the_users_rig(tmp_path, capsys):
    scene = _scene()
    img, truth = syn.render(scene, CAM)
    frames = [{"color": img, "depth": truth, "timestamp": 1000.0}]
    bag = write_bag(tmp_path / "n.db3", frames, CAM, _cam(80, 60, 50.0), extrinsics=False)
    write_image(tmp_path / "1000.png", img)
    base = [
        "fit",
        "--method",
        "reproject",
        "--bag",
        str(bag),
        "--image",
        str(tmp_path / "1000.png"),
    ]
    base += ["--out", str(tmp_path / "o.npy")]
    Rig({"mono": CAM, "realsense": CAM}, {}, "mono").save(tmp_path / "rig.yaml")
    assert cli.main(base + ["--rig", str(tmp_path / "rig.yaml")]) == 2
    err = capsys.readouterr().err
    assert "no extrinsics between realsense and realsense_depth" in err
    Rig({"mono": CAM, "realsense": CAM, "realsense_depth": _cam(80, 60, 50.0)}, {}, "mono").save(
        tmp_path / "rig.yaml"
    )
    assert cli.main(base + ["--rig", str(tmp_path / "rig.yaml")]) == 0
    got = read_depth(tmp_path / "o.npy")
    known = np.isfinite(got) & np.isfinite(truth)
    assert known.mean() > 0.9 and np.median(np.abs(got[known] - truth[known])) < 1e-3


# -- invalid depth ------------------------------------------------------------------------------
def test_z16_65535_and_depth_beyond_max_depth_are_unknown():
    raw = np.array([[0, 1000, 65535, 25000, 19999]], np.uint16)
    got = rsf.z16_to_metres(raw, 0.001)
    np.testing.assert_array_equal(np.isnan(got), [[True, False, True, True, False]])
    assert got[0, 1] == f32(1.0)
    # 65535 is the invalid marker at any depth unit, also where 65535 units lie within range
    assert np.isnan(rsf.z16_to_metres(raw, 0.0001)[0, 2])
    assert not np.isnan(rsf.z16_to_metres(raw, 0.001, max_depth=None)[0, 3])
    with pytest.raises(RigkitError, match="max_depth"):
        rsf.limit_depth(np.ones((2, 2), f32), 0.0)


@pytest.mark.parametrize(
    "method, align",
    [("reproject", "auto"), ("reproject", "rs"), ("feature", "rs"), ("feature", "rigkit")],
)
def test_65535_and_far_pixels_never_reach_the_output(tmp_path, capsys, method, align):
    """A recording whose invalid pixels hold 65535 (as on some D435 units) and a 30 m band: the
    fit writes them as unknown for both methods and every alignment, and says so in its conf."""
    cam, depth_cam = _cam(320, 240, 240.0), _cam(320, 240, 232.0)  # features need the size
    color, _ = syn.render(_scene(), cam)
    _, z = syn.render(_scene(), depth_cam)
    z = z.copy()
    z[:, :80] = f32(65.535)  # stored as 65535 by the recorder
    z[:, 80:100] = f32(30.0)  # beyond max_depth
    bag = write_bag(tmp_path / "r.db3", [{"color": color, "depth": z}], cam, depth_cam)
    rig = Rig({"mono": cam, "realsense": cam}, {}, "mono")
    if align == "rigkit":
        rig = Rig({"mono": cam, "realsense": cam, "realsense_depth": depth_cam}, {}, "mono")
    rig.save(tmp_path / "rig.yaml")
    write_image(tmp_path / "mono.png", color)
    out = tmp_path / "o.png"
    args = ["fit", "--method", method, "--rig", str(tmp_path / "rig.yaml"), "--bag", str(bag)]
    args += ["--image", str(tmp_path / "mono.png"), "--out", str(out), "--bag-align", align]
    assert cli.main(args) == 0, capsys.readouterr().err
    got = read_depth(out)
    assert np.isfinite(got).mean() > 0.3
    assert np.nanmax(got) < 5.0  # the scene lies within a few metres
    if method == "reproject":  # (feature fills superpixels across holes, with nearby depth)
        assert np.isnan(got[:, :70]).all()  # the 65535 columns, less the reprojection's spread
    conf = yaml.safe_load(out.with_suffix(".conf.yaml").read_text())
    assert conf["max_depth_m"] == 20.0


def test_files_route_applies_max_depth_too(tmp_path):
    scene = _scene()
    color, z = syn.render(scene, CAM)
    z = z.copy()
    z[:, :20] = f32(30.0)
    write_image(tmp_path / "m.png", color)
    write_depth(tmp_path / "d.npy", z)
    Rig({"mono": CAM, "realsense": CAM}, {}, "mono").save(tmp_path / "rig.yaml")
    args = ["fit", "--method", "reproject", "--rig", str(tmp_path / "rig.yaml")]
    args += ["--image", str(tmp_path / "m.png"), "--depth", str(tmp_path / "d.npy")]
    assert cli.main(args + ["--out", str(tmp_path / "o.npy")]) == 0
    got = read_depth(tmp_path / "o.npy")
    assert np.isnan(got[:, :19]).all() and np.nanmax(got) < 5.0
    assert cli.main(args + ["--out", str(tmp_path / "o2.npy"), "--max-depth", "40"]) == 0
    assert np.nanmax(read_depth(tmp_path / "o2.npy")) == pytest.approx(30.0, abs=0.1)
    conf = yaml.safe_load((tmp_path / "o2.conf.yaml").read_text())
    assert conf["max_depth_m"] == 40.0


# -- pairing at low frame rates -----------------------------------------------------------------
def test_pairing_window_follows_the_frame_period_and_misses_name_the_nearest_skew(tmp_path, capsys):
    """6 fps, colour 101.6 ms from the nearest depth (as in the real D435 recording)."""
    scene = _scene()
    color, z = syn.render(scene, CAM)
    frames = [{"color": color, "depth": z, "timestamp": 1000.0 + 166.7 * i} for i in range(3)]
    bag = tmp_path / "slow.db3"
    write_bag(bag, frames, CAM, fps=6)
    with Recording(bag) as rec:
        assert rec.frame_period_ms() == pytest.approx(1000 / 6)
        assert len(list(rec.frames())) == 3
    # pair_nearest's drop report names the nearest depth and the skew
    drops = []
    ev = [("depth", 0.0, "d0"), ("color", 101.6, "c0"), ("depth", 266.7, "d1")]
    assert list(rsf.pair_nearest(ev, 83.3, lambda c, d, s: drops.append((c, d, s)))) == []
    assert drops == [("c0", "d0", pytest.approx(101.6))]


def test_real_d435_recording_colour_101ms_from_depth_fits_with_every_route(
    data_root, tmp_path, capsys
):
    bag = data_root / REAL_BAG
    code, rig, text = _info(capsys, bag, tmp_path)
    assert code == 0, text
    assert list(rig.cameras) == ["realsense", "realsense_depth"]
    assert rig.baseline("realsense", "realsense_depth") == pytest.approx(0.0143, abs=2e-4)
    with Recording(bag) as rec:
        fr = next(rec.frames(align="none"))
        assert abs(fr.skew_ms) == pytest.approx(101.566, abs=0.01)
        stamp = fr.timestamp
    mono = tmp_path / "mono"
    write_image(mono / f"{stamp}.png", fr.color)
    cam = rig["realsense"]
    Rig({"mono": cam, "realsense": cam}, {}, "mono").save(tmp_path / "rig.yaml")
    base = ["fit", "--rig", str(tmp_path / "rig.yaml"), "--bag", str(bag), "--image", str(mono)]
    outs = {}
    for name, extra in {
        "feature": ["--method", "feature"],
        "reproject": ["--method", "reproject"],
        "rs": ["--method", "reproject", "--bag-align", "rs"],
        "feature_rs": ["--method", "feature", "--bag-align", "rs"],
    }.items():
        out = tmp_path / name
        assert cli.main(base + extra + ["--out", str(out)]) == 0, capsys.readouterr().err
        outs[name] = read_depth(out / f"{stamp}.png")
        assert np.isfinite(outs[name]).mean() > 0.5, name
        assert np.nanmax(outs[name]) < 10.0, name
    # straight reprojection and rs.align agree on the real depth (mono = colour camera; rs.align
    # writes the depth camera's z, under 1 % from the colour camera's at a 14 mm baseline)
    a, b = outs["reproject"], outs["rs"]
    both = np.isfinite(a) & np.isfinite(b)
    assert np.median(np.abs(a[both] - b[both]) / b[both]) < 0.01
    # a colour-depth window under the 101.6 ms skew names it, both frames and the flag
    assert (
        cli.main(base + ["--method", "feature", "--depth-skew", "80", "--out", str(tmp_path / "x")])
        == 2
    )
    err = capsys.readouterr().err
    assert "101.6 ms, between colour frame 162 and depth frame 169" in err
    assert "--depth-skew" in err and "mono" not in err
    # a mono frame far from the recording names its own skew and --max-skew
    args = base + ["--method", "feature", "--time-offset", "70", "--out", str(tmp_path / "y")]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert "nearest was 70.0 ms" in err and "--max-skew" in err


def test_max_skew_help_says_what_it_governs(capsys):
    with pytest.raises(SystemExit):
        cli.main(["fit", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert (
        "--max-skew MS with --bag: the largest time between a mono frame and the recorded"
        in help_text
    )
    assert (
        "--depth-skew MS with --bag: the largest time between a recorded colour frame" in help_text
    )
