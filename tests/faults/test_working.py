"""Bad inputs that rigkit already refused well before issue 14, kept so by this catalogue:
across fit, stereo, eval, calibrate, selfcal, realsense-info and board, each is one sentence
naming the flag and the path (exit 2, no traceback, no raw library line) and writes nothing.
(The file faults, truncated, empty, 8-bit, all-zero, NaN-only, a folder or a glob where a
file is wanted, are in test_files.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from rigkit.io import write_depth, write_image

BOARD = Path(__file__).resolve().parents[2] / "calib" / "boards" / "charuco_a4.yaml"


def _rig_variant(f, name, text=None, version=None):
    p = f.root / name
    if version is not None:
        data = yaml.safe_load(f.rig.read_text())
        data["version"] = version
        text = yaml.safe_dump(data)
    p.write_text(text)
    return p


def _with(argv, flag, value):
    argv = list(argv)
    argv[argv.index(flag) + 1] = str(value)
    return argv


def _stereo(f, left=None, right=None, *extra):
    return ["stereo", "--rig", f.rig, "--left-camera", "mono", "--right-camera", "realsense",
            "--left", left or f.mono / "000.png", "--right", right or f.color / "000.png",
            "--out-depth", f.root / "s.png", *extra]  # fmt: skip


def _blank(f, name, size):
    p = f.root / name
    write_image(p, np.zeros((size[1], size[0], 3), np.uint8))
    return p


# (case id, argv from the Frames fixture, what the one sentence must hold; {root} and {m},
# {d}, {c} stand for the frame's folder and its mono, depth and colour files)
CASES = [
    ("fit: depth of another size than the rig's RealSense",
     lambda f: _with(_with(f.fit(out=f.root / "o.png"), "--image", f.mono / "000.png"),
                     "--depth", _small_depth(f)),
     "--depth {root}/small.png is 40x30 but the rig's realsense camera is 80x60"),
    ("fit: an empty rig file",
     lambda f: _with(f.fit(out=f.root / "o.png"), "--rig", _rig_variant(f, "e.yaml", "")),
     "--rig: rig file {root}/e.yaml is empty or not a YAML mapping"),
    ("fit: a rig file that is not YAML",
     lambda f: _with(f.fit(out=f.root / "o.png"), "--rig", _rig_variant(f, "b.yaml", "a: [")),
     "--rig: rig file {root}/b.yaml is not valid YAML"),
    ("fit: a rig of another version",
     lambda f: _with(f.fit(out=f.root / "o.png"), "--rig", _rig_variant(f, "v.yaml", version=99)),
     "--rig: rig file {root}/v.yaml: unknown version 99; this rigkit reads version 1"),
    ("fit: a rig file that does not exist",
     lambda f: _with(f.fit(out=f.root / "o.png"), "--rig", f.root / "none.yaml"),
     "--rig: rig file {root}/none.yaml does not exist"),
    ("fit: --mono names a camera the rig lacks",
     lambda f: [*f.fit(out=f.root / "o.png"), "--mono", "left"],
     "--rig: the rig has no camera named 'left'; it has mono, realsense"),
    ("fit: feature without --color",
     lambda f: [a for a in f.fit("feature", out=f.root / "o.png") if a != str(f.color)
                and a != "--color"],
     "method 'feature' needs --color"),
    ("fit: an unknown --set key",
     lambda f: [*f.fit(out=f.root / "o.png"), "--set", "nokey=3"],
     "unknown option(s) nokey for method 'reproject'; known:"),
    ("fit: --set without =",
     lambda f: [*f.fit(out=f.root / "o.png"), "--set", "nokey"],
     "--set expects KEY=VALUE, got 'nokey'"),
    ("stereo: a right image that does not exist",
     lambda f: _stereo(f, right=f.root / "nope.png"),
     "--right: {root}/nope.png does not exist"),
    ("stereo: a right image of another size than its camera",
     lambda f: _stereo(f, right=f.mono / "000.png"),
     "--right {m} is 160x120 but the rig's camera realsense is 80x60"),
    ("stereo: --left-camera not in the rig",
     lambda f: _with(_stereo(f), "--left-camera", "x"),
     "--left-camera x: the rig has no camera of that name; it has mono, realsense"),
    ("eval: a prediction that does not exist",
     lambda f: ["eval", "--pred", f.root / "nope.png", "--gt", f.depth / "000.png"],
     "--pred: {root}/nope.png does not exist"),
    ("eval: prediction and ground truth of different sizes",
     lambda f: ["eval", "--pred", _small_depth(f), "--gt", f.depth / "000.png"],
     "--pred {root}/small.png is 40x30 but its ground truth --gt {d} is 80x60"),
    ("eval: a mask of another size",
     lambda f: ["eval", "--pred", f.depth / "000.png", "--gt", f.depth / "000.png",
                "--mask", f.mono / "000.png"],
     "--mask {m} is 160x120 but the depth maps are 80x60"),
    ("eval: ground truth with no known pixel (exit 0 with NaN metrics before)",
     lambda f: ["eval", "--pred", f.depth / "000.png", "--gt", _nan_npy(f), "--json",
                f.root / "m.json"],
     "--gt holds no known depth in any of its 1 frame(s)"),
    ("calibrate: the board is not in view",
     lambda f: ["calibrate", "--board", BOARD, "--camera", f"mono={_blank(f, 'w.png', (160, 120))}",
                "--out", f.root / "cal.yaml"],
     "camera mono: the board (charuco"),
    ("calibrate: a board file that is not YAML",
     lambda f: ["calibrate", "--board", _rig_variant(f, "board.yaml", "a: ["),
                "--camera", f"mono={f.mono}", "--out", f.root / "cal.yaml"],
     "--board: board file {root}/board.yaml is not valid YAML"),
    ("calibrate: --camera images matching nothing",
     lambda f: ["calibrate", "--board", BOARD, "--camera", f"mono={f.root}/zz*.png",
                "--out", f.root / "cal.yaml"],
     "no file matches {root}/zz*.png"),
    ("selfcal: a blank, textureless frame",
     lambda f: ["selfcal", "--image", _blank(f, "bm.png", (160, 120)),
                "--color", _blank(f, "bc.png", (80, 60)), "--depth", f.depth / "000.png",
                "--rig", f.rig, "--out", f.root / "sc.yaml"],
     "only 0 matched points with depth survived in 1 frame(s)"),
    ("selfcal: a depth file that does not exist",
     lambda f: ["selfcal", "--image", f.mono / "000.png", "--color", f.color / "000.png",
                "--depth", f.root / "nope.png", "--rig", f.rig, "--out", f.root / "sc.yaml"],
     "--depth: {root}/nope.png does not exist"),
    ("realsense-info: a recording that does not exist",
     lambda f: ["realsense-info", "--bag", f.root / "nope.bag", "--out", f.root / "r.yaml"],
     "--bag: recording {root}/nope.bag does not exist"),
    ("realsense-info: a file that is no recording",
     lambda f: ["realsense-info", "--bag", f.rig, "--out", f.root / "r.yaml"],
     "--bag: {root}/rig.yaml is not a RealSense recording"),
    ("realsense-info: text named .bag",
     lambda f: ["realsense-info", "--bag", _rig_variant(f, "t.bag", "not a bag"),
                "--out", f.root / "r.yaml"],
     "--bag: pyrealsense2 cannot open recording {root}/t.bag, which may be damaged"),
    ("board: an output extension without a writer",
     lambda f: ["board", "--board", BOARD, "--out", f.root / "b.txt"],
     "cannot write a board as .txt; use .png or .pdf"),
    ("board: --dpi 0",
     lambda f: ["board", "--board", BOARD, "--out", f.root / "b.png", "--dpi", "0"],
     "the dpi must be positive"),
    ("board: a board file that does not exist",
     lambda f: ["board", "--board", f.root / "none.yaml", "--out", f.root / "b.png"],
     "--board: board file {root}/none.yaml does not exist"),
]  # fmt: skip


def _small_depth(f):
    p = f.root / "small.png"
    write_depth(p, np.full((30, 40), 1.5, np.float32))
    return p


def _nan_npy(f):
    p = f.root / "nan.npy"
    np.save(p, np.full((60, 80), np.nan, np.float32))
    return p


@pytest.mark.parametrize(("argv", "needle"), [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_a_bad_input_is_one_sentence_and_writes_nothing(
    frames, rigkit, snapshot, unchanged_but_manifest, argv, needle
):
    f = frames(1)
    args = argv(f)  # builds its own bad files first
    before = snapshot(f.root)
    r = rigkit(*args)
    assert r.rc == 2, r.err
    want = needle.format(root=f.root, m=f.mono / "000.png", d=f.depth / "000.png",
                         c=f.color / "000.png")  # fmt: skip
    assert want in r.sentence()
    for row in unchanged_but_manifest(f.root, before):  # failed while the batch ran
        assert row["reason"] in r.sentence()
