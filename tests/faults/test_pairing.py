"""Issue 14, case 3: frames pair by file-name stem, for every input of fit, stereo, eval and
selfcal. A stem one input lacks is an error naming the input and the stems (or, with
--skip-missing, a skip named in the summary); a folder of other names pairs with nothing; a
single file is never spread over a folder's frames, except eval's shared --mask."""

from __future__ import annotations

import numpy as np

from rigkit.io import write_depth


def test_case3_one_depth_file_missing_from_ten_frames(frames, rigkit, snapshot):
    f = frames(10)
    (f.depth / "004.png").unlink()
    before = snapshot(f.root)
    r = rigkit(*f.fit(out=f.root / "o"))
    assert r.rc == 2
    assert r.sentence().endswith(
        "--depth has no file for 1 frame(s) that the other inputs have (004); add them, or pass "
        "--skip-missing to leave those frames out"
    )
    assert snapshot(f.root) == before
    r = rigkit(*f.fit(out=f.root / "o"), "--skip-missing")
    assert r.rc == 0 and "skipped 1 frame(s) that --depth lacks: 004" in r.err
    assert "wrote 9 depth map(s)" in r.out
    assert sorted(p.stem for p in (f.root / "o").glob("*.png")) == [
        f"{i:03d}" for i in range(10) if i != 4
    ]


def test_case3_a_depth_folder_of_one_other_name_pairs_with_nothing(frames, scene, rigkit, snapshot):
    f = frames(10)
    for p in f.depth.iterdir():
        p.unlink()
    write_depth(f.depth / "zzz_other_name.png", scene[3])
    before = snapshot(f.root)
    r = rigkit(*f.fit(out=f.root / "o"))
    assert r.rc == 2 and "no file names match between --image and --depth" in r.sentence()
    assert snapshot(f.root) == before


def test_case3_a_single_depth_file_is_not_spread_over_a_mono_folder(frames, rigkit, snapshot):
    f = frames(3)
    before = snapshot(f.root)
    r = rigkit(*f.fit(out=f.root / "o")[:-2], "--depth", f.depth / "000.png", "--out", f.root / "o")
    assert r.rc == 2
    assert "--depth is one file but --image holds several frames" in r.sentence()
    assert snapshot(f.root) == before


def _eval_folders(tmp_path, n=3):
    """pred/ and gt/ folders of n depth maps each (f0, f1, ...), pred 1% off the truth."""
    rng = np.random.default_rng(0)
    for d in ("pred", "gt"):
        (tmp_path / d).mkdir()
    for i in range(n):
        gt = rng.uniform(1.0, 3.0, (12, 16)).astype(np.float32)
        write_depth(tmp_path / "gt" / f"f{i}.png", gt)
        write_depth(tmp_path / "pred" / f"f{i}.png", gt * np.float32(1.01))
    return tmp_path / "pred", tmp_path / "gt"


def test_case3_eval_refuses_a_prediction_without_ground_truth(tmp_path, rigkit, snapshot):
    pred, gt = _eval_folders(tmp_path)
    (gt / "f2.png").unlink()
    before = snapshot(tmp_path)
    r = rigkit("eval", "--pred", pred, "--gt", gt, "--json", tmp_path / "m.json")
    assert (
        r.rc == 2 and "--gt has no file for 1 frame(s)" in r.sentence() and "(f2)" in r.sentence()
    )
    assert snapshot(tmp_path) == before
    r = rigkit("eval", "--pred", pred, "--gt", gt, "--skip-missing")
    assert r.rc == 0 and "skipped 1 frame(s) that --gt lacks: f2" in r.err
    assert "f0" in r.out and "f1" in r.out and "f2" not in r.out


def test_case3_eval_refuses_a_gt_folder_of_one_file_against_many_predictions(tmp_path, rigkit):
    pred, gt = _eval_folders(tmp_path)
    r = rigkit("eval", "--pred", pred, "--gt", gt / "f0.png")
    assert r.rc == 2 and "--gt is one file but --pred holds several frames" in r.sentence()


def test_case3_eval_pairs_a_mask_folder_by_stem_and_shares_one_mask(tmp_path, rigkit):
    from rigkit.io import write_image

    pred, gt = _eval_folders(tmp_path)
    masks = tmp_path / "masks"
    masks.mkdir()
    for i in range(2):  # f2 has no mask
        write_image(masks / f"f{i}.png", np.full((12, 16), 255, np.uint8))
    r = rigkit("eval", "--pred", pred, "--gt", gt, "--mask", masks)
    assert r.rc == 2 and "--mask has no file for 1 frame(s)" in r.sentence()
    assert "(f2)" in r.sentence()
    r = rigkit("eval", "--pred", pred, "--gt", gt, "--mask", masks / "f0.png")
    assert r.rc == 0, r.err  # one mask for every frame: the shared role eval documents


def test_case3_stereo_refuses_a_left_frame_without_its_right(frames, rigkit, snapshot):
    f = frames(3)
    (f.color / "001.png").unlink()
    before = snapshot(f.root)
    r = rigkit("stereo", "--rig", f.rig, "--left-camera", "mono", "--right-camera", "realsense",
               "--left", f.mono, "--right", f.color, "--out-depth", f.root / "s")  # fmt: skip
    assert r.rc == 2 and "--right has no file for 1 frame(s)" in r.sentence()
    assert "(001)" in r.sentence()
    assert snapshot(f.root) == before


def test_case3_selfcal_pairs_by_stem_like_every_batch(frames, rigkit, snapshot):
    f = frames(3)
    (f.color / "002.png").rename(f.color / "999.png")
    before = snapshot(f.root)
    r = rigkit("selfcal", "--image", f.mono, "--color", f.color, "--depth", f.depth,
               "--rig", f.rig, "--out", f.root / "sc.yaml")  # fmt: skip
    assert r.rc == 2 and "--image has no file for 1 frame(s) that the other inputs have (999)" in (
        r.sentence()
    )
    assert snapshot(f.root) == before
