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


# -- the compact listing (issue 16: the client's memory stays flat) ---------------------------

_NAMED = {
    "zero-padded": ([f"{i:06d}.png" for i in range(60)], [f"{i:06d}.png" for i in range(60)]),
    "a frame missing each side": (
        [f"{i:06d}.png" for i in range(60) if i != 7],
        [f"{i:06d}.png" for i in range(3, 70)],
    ),
    "unpadded": ([f"f{i}.png" for i in range(1, 40)], [f"f{i}.png" for i in range(1, 40)]),
    "timestamps": (
        [f"{1000 + i * 1000 / 30:.3f}.png" for i in range(40)],
        [f"{1000 + i * 1000 / 30:.3f}.png" for i in range(2, 40)],
    ),
    "nanoseconds": (
        [f"{1700000000000000000 + i * 33333333}.png" for i in range(20)],
        [f"{1700000000000000000 + i * 33333333}.png" for i in range(20)],
    ),
    "strays": (
        [f"frame_{i:04d}.png" for i in range(30)] + ["calib.png", "frame_x.png", "frame_10000.png"],
        [f"frame_{i:04d}.png" for i in range(30)] + ["calib.png", "frame_10000.png"],
    ),
    "past the padding": ([f"{i:03d}.png" for i in range(990, 1010)],) * 2,
    "two extensions": ([f"{i:03d}.png" for i in range(20)] + [f"{i}.jpg" for i in range(20, 30)],
                       [f"{i:03d}.png" for i in range(30)]),
    "names that sort oddly": (["a.png", "a-b.png", "a_1.png", "a_2.png", "a_10.png"],
                              ["a.png", "a-b.png", "a_1.png", "a_10.png"]),
    "no numbers": ([f"{b}.png" for b in ("x", "yy", "zz", "b0a", "ac")],
                   [f"{b}.png" for b in ("x", "yy", "b0a", "ac")]),
    "a number inside": ([f"cam0_{i:04d}_left.png" for i in range(30)],
                        [f"cam0_{i:04d}_left.png" for i in range(30)]),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(_NAMED))
def test_a_compact_listing_pairs_exactly_as_the_names_do(tmp_path, case):
    # the numbered columns must give every frame, its order and the missing stems exactly as
    # sorting the names themselves does (the old representation, and the reference here)
    import os

    from rigkit.io import pair_listings, scan_files

    names = dict(zip(("image", "depth"), _NAMED[case], strict=True))
    folders = {}
    for role, files in names.items():
        d = tmp_path / role
        d.mkdir()
        for f in files:
            (d / f).write_bytes(b"x")
        folders[role] = d
    exts = (".png", ".jpg")
    listings = {role: scan_files(d, exts) for role, d in folders.items()}
    for role, ls in listings.items():
        assert [p.name for p in ls] == sorted(names[role], key=os.fsencode)
    by_stem = {r: {os.path.splitext(f)[0]: folders[r] / f for f in fs} for r, fs in names.items()}
    every = set(by_stem["image"]) | set(by_stem["depth"])
    both = sorted(set(by_stem["image"]) & set(by_stem["depth"]), key=os.fsencode)
    missing = {r: sorted(every - set(s), key=os.fsencode) for r, s in by_stem.items()}
    p = pair_listings(listings, skip_missing=True)
    assert list(p.frames) == [{r: by_stem[r][s] for r in names} for s in both]
    assert p.missing == {r: m for r, m in missing.items() if m}
    assert list(p.frames.stems) == both and p.frames.stems[-1] == both[-1]
    assert all(s in p.frames.stems for s in both)
    assert not any(s in p.frames.stems for s in every - set(both) | {"nope", "000000.5"})


def test_a_numbered_folder_is_held_in_a_few_integers_whatever_its_length(tmp_path):
    from rigkit.io import compact, pair_listings, scan_files

    held = {}
    for n in (10, 1000):
        for role in ("m", "d"):
            d = tmp_path / f"{role}{n}"
            d.mkdir()
            for i in range(n):
                (d / f"frame_{i:06d}.png").touch()
        ls = {r: scan_files(tmp_path / f"{r}{n}", EXTS) for r in ("m", "d")}
        p = pair_listings(ls)
        stems, roles = p.frames.stems.arr, p.frames.roles
        assert isinstance(stems, compact.Numbered) and isinstance(stems.nums, compact.Arith)
        assert all(isinstance(idx, compact.Arith) for _, idx in roles.values())
        assert all(isinstance(x.stems.nums, compact.Arith) for x in ls.values())
        held[n] = sum(x.stems.nums.n for x in ls.values())
        assert p.frames[n - 1]["m"].name == f"frame_{n - 1:06d}.png"
    assert held == {10: 20, 1000: 2000}


def test_a_name_template_gives_back_every_name_it_takes_and_no_other():
    from rigkit.io.compact import Template

    t = Template.of(b"frame_000123")
    assert t.parse(b"frame_000123") == 123 and t.format(123) == b"frame_000123"
    assert t.parse(b"frame_1234567") == 1234567  # past the padding: still one number a name
    for other in (b"frame_123", b"frame_0000123", b"frame_x", b"frame_000123a", b"Frame_000123"):
        assert t.parse(other) is None, other
    ts = Template.of(b"1033.367")
    assert ts.parse(b"1066.700") == 1066700 and ts.parse(b"1066.7") is None
    assert ts.format(1066700) == b"1066.700"
    assert Template.of(b"calib") is None
    big = Template.of(b"9223372036854775807")
    assert (
        big.parse(b"9223372036854775807") == 2**63 - 1 and big.parse(b"9223372036854775808") is None
    )
