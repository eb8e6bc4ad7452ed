"""Issue 14, case 4, and the files a hostile tester hands rigkit: truncated or damaged images,
empty files, text named .png, 8-bit depth, all-zero or NaN-only depth, a folder where a file is
wanted, a glob that matches nothing. Each is one sentence naming the flag and the path, exit 2,
no raw libpng / libjpeg line, and no output written."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rigkit.io import write_depth


@pytest.fixture
def refused(rigkit, snapshot, unchanged_but_manifest):
    """``refused(folder, argv, *needles)``: exit 2 with each needle in the sentence; on disk
    nothing new but, where the frame failed while the batch ran, its manifest row giving the
    same sentence."""

    def run(root, argv, *needles):
        before = snapshot(root)
        r = rigkit(*argv)
        assert r.rc == 2, r.err
        for needle in needles:
            assert needle in r.sentence(), r.sentence()
        for row in unchanged_but_manifest(root, before):  # failed while the batch ran
            assert row["reason"] in r.sentence()
        return r

    return run


def test_case4_a_jpeg_cut_to_its_first_third_is_refused(frames, refused):
    f = frames(1)
    mono = cv2.imread(str(f.mono / "000.png"))
    (f.mono / "000.png").unlink()
    data = cv2.imencode(".jpg", mono)[1].tobytes()
    cut = f.mono / "000.jpg"
    cut.write_bytes(data[: len(data) // 3])
    refused(f.root, f.fit(out=f.root / "o.png"),
             f"--image: image {cut} is cut short", "it cannot be used")  # fmt: skip


@pytest.mark.parametrize("flag", ["color", "depth"])
def test_a_png_cut_short_or_with_a_flipped_byte_names_its_flag(frames, refused, flag):
    f = frames(1)
    target = (f.color if flag == "color" else f.depth) / "000.png"
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    refused(f.root, f.fit("feature", out=f.root / "o.png"),
             f"--{flag}:", str(target), "is damaged")  # fmt: skip
    target.write_bytes(bytes(data[: len(data) // 2]))
    refused(f.root, f.fit("feature", out=f.root / "o.png"),
             f"--{flag}:", str(target), "is cut short")  # fmt: skip


def test_an_empty_file_and_text_named_png(frames, refused):
    f = frames(1)
    (f.mono / "000.png").write_bytes(b"")
    refused(f.root, f.fit(out=f.root / "o.png"),
             f"--image: image {f.mono / '000.png'} is empty (0 bytes)")  # fmt: skip
    g = frames(1, f.root / "t")  # a fresh set; its depth becomes text
    (g.depth / "000.png").write_text("not an image at all")
    want = f"--depth: cannot read depth file {g.depth / '000.png'} (corrupt or unsupported"
    refused(f.root, g.fit(out=g.root / "o.png"), want)


def test_an_8bit_depth_png_is_refused(frames, refused, scene):
    f = frames(1)
    cv2.imwrite(str(f.depth / "000.png"), (np.nan_to_num(scene[3]) * 50).astype(np.uint8))
    refused(f.root, f.fit(out=f.root / "o.png"),
             f"--depth: {f.depth / '000.png'} is a uint8 image",
             "a depth PNG must be single-channel 16-bit")  # fmt: skip


@pytest.mark.parametrize("kind", ["zero_png", "nan_npy"])
def test_depth_without_one_valid_pixel_is_refused(frames, refused, scene, kind):
    f = frames(1)
    (f.depth / "000.png").unlink()
    if kind == "zero_png":
        path = f.depth / "000.png"
        write_depth(path, np.zeros_like(scene[3]))
    else:
        path = f.depth / "000.npy"
        np.save(path, np.full(scene[3].shape, np.nan, np.float32))
    refused(f.root, f.fit(out=f.root / "o.png"),
             f"--depth {path} holds no valid depth", "--depth-scale")  # fmt: skip


def test_a_folder_given_for_a_rig_file_and_a_glob_matching_nothing(frames, refused):
    f = frames(1)
    argv = f.fit(out=f.root / "o.png")
    argv[argv.index("--rig") + 1] = str(f.mono)
    refused(
        f.root,
        argv,
        f"--rig: rig file {f.mono} is a folder, not a file",
    )
    argv = f.fit(out=f.root / "o.png")
    argv[argv.index("--image") + 1] = str(f.mono / "zz*.png")
    refused(
        f.root,
        argv,
        f"--image: no file matches {f.mono / 'zz*.png'}",
    )
    argv = f.fit(out=f.root / "o.png")
    argv[argv.index("--image") + 1] = str(f.root / "nope.png")
    refused(
        f.root,
        argv,
        f"--image: {f.root / 'nope.png'} does not exist",
    )
    (f.root / "empty").mkdir()
    argv[argv.index("--image") + 1] = str(f.root / "empty")
    refused(
        f.root,
        argv,
        f"--image: folder {f.root / 'empty'} holds no files",
    )
