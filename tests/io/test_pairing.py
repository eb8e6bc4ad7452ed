"""Pairing rules: by stem, all single files or all folders, missing stems named (or skipped and
counted), a single file never spread over a folder except for a shared role (eval's mask)."""

import numpy as np
import pytest

from rigkit import RigkitError
from rigkit.cli import main
from rigkit.io import list_files, pair_frames, write_depth

EXTS = (".png",)


def _folder(root, name, stems):
    d = root / name
    d.mkdir()
    for s in stems:
        (d / f"{s}.png").write_bytes(b"x")
    return d


def test_folders_pair_by_stem_and_single_files_make_one_frame(tmp_path):
    a = _folder(tmp_path, "a", ["f1", "f2", "f3"])
    b = _folder(tmp_path, "b", ["f3", "f1", "f2"])
    p = pair_frames({"image": list_files(a, EXTS), "depth": list_files(b, EXTS)})
    assert [(f["image"].stem, f["depth"].stem) for f in p.frames] == [
        ("f1",) * 2,
        ("f2",) * 2,
        ("f3",) * 2,
    ]
    assert p.missing == {} and p.skipped == []
    one = pair_frames(
        {"image": list_files(a / "f1.png", EXTS), "depth": list_files(b / "f2.png", EXTS)}
    )
    assert one.frames == [{"image": a / "f1.png", "depth": b / "f2.png"}]


def test_one_missing_stem_is_an_error_naming_it_unless_skipped(tmp_path):
    stems = [f"f{i:02d}" for i in range(10)]
    a = _folder(tmp_path, "a", stems)
    b = _folder(tmp_path, "b", [s for s in stems if s != "f04"])
    inputs = {"image": list_files(a, EXTS), "depth": list_files(b, EXTS)}
    with pytest.raises(
        RigkitError, match=r"--depth has no file for 1 frame\(s\) .*\(f04\).*--skip-missing"
    ):
        pair_frames(inputs)
    p = pair_frames(inputs, skip_missing=True)
    assert len(p.frames) == 9 and p.missing == {"depth": ["f04"]} and p.skipped == ["f04"]


def test_a_folder_of_one_other_name_pairs_with_nothing(tmp_path):
    a = _folder(tmp_path, "a", [f"f{i}" for i in range(10)])
    b = _folder(tmp_path, "b", ["zzz_other_name"])
    with pytest.raises(RigkitError, match="no file names match between --image and --depth"):
        pair_frames({"image": list_files(a, EXTS), "depth": list_files(b, EXTS)})


def test_a_single_file_is_not_spread_over_a_folder_except_a_shared_role(tmp_path):
    a = _folder(tmp_path, "a", ["f1", "f2"])
    b = _folder(tmp_path, "b", ["f1", "f2"])
    single = list_files(b / "f1.png", EXTS)
    with pytest.raises(RigkitError, match="--depth is one file but --image holds several frames"):
        pair_frames({"image": list_files(a, EXTS), "depth": single})
    p = pair_frames({"image": list_files(a, EXTS), "mask": single}, shared=("mask",))
    assert [f["mask"] for f in p.frames] == [b / "f1.png"] * 2


def test_two_files_with_one_stem_are_refused(tmp_path):
    a = _folder(tmp_path, "a", ["f1"])
    (a / "f1.PNG").write_bytes(b"x")
    b = _folder(tmp_path, "b", ["f1"])
    with pytest.raises(RigkitError, match="two files for the frame 'f1'"):
        pair_frames({"image": list_files(a, (".png",)), "depth": list_files(b, EXTS)})


def test_eval_refuses_unpaired_frames_and_a_gt_of_one_file(tmp_path, capsys):
    d = np.full((6, 8), 2.0, np.float32)
    for s in ["f1", "f2", "f3"]:
        write_depth(tmp_path / "pred" / f"{s}.png", d)
    for s in ["f1", "f2"]:
        write_depth(tmp_path / "gt" / f"{s}.png", d * 1.01)
    argv = ["eval", "--pred", str(tmp_path / "pred"), "--gt", str(tmp_path / "gt")]
    assert main(argv) == 2
    assert (
        "--gt has no file for 1 frame(s) that the other inputs have (f3)" in capsys.readouterr().err
    )
    assert main([*argv, "--skip-missing", "--json", str(tmp_path / "m.json")]) == 0
    out = capsys.readouterr()
    assert "skipped 1 frame(s) that --gt lacks: f3" in out.err
    assert (
        main(["eval", "--pred", str(tmp_path / "pred"), "--gt", str(tmp_path / "gt" / "f1.png")])
        == 2
    )
    assert "--gt is one file but --pred holds several frames" in capsys.readouterr().err
