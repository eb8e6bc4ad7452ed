"""Depth, disparity, image and point-cloud I/O round trips, units, unknowns and atomic writes."""

import cv2
import numpy as np
import pytest

from rigkit import RigkitError
from rigkit.io import (
    read_depth,
    read_disparity,
    read_image,
    read_pfm,
    write_depth,
    write_disparity,
    write_image,
    write_pfm,
)


def sample_depth():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.3, 8.0, (48, 64)).astype(np.float32)
    d[5:9, 10:20] = np.nan
    return d


def test_png16_round_trip_is_millimetre_exact_and_keeps_unknowns(tmp_path):
    d = sample_depth()
    back = read_depth(write_depth(tmp_path / "d.png", d))
    assert back.dtype == np.float32 and back.shape == d.shape
    np.testing.assert_array_equal(np.isnan(back), np.isnan(d))
    np.testing.assert_allclose(back, d, atol=0.0005 + 1e-6)
    raw = cv2.imread(str(tmp_path / "d.png"), cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint16 and raw[6, 12] == 0


def test_png16_honours_a_depth_scale(tmp_path):
    raw = np.array([[0, 1000, 4000]], np.uint16)
    cv2.imwrite(str(tmp_path / "rs.png"), raw)
    d = read_depth(tmp_path / "rs.png", scale=0.000125)  # a D4xx high-accuracy depth unit
    np.testing.assert_allclose(d[0, 1:], [0.125, 0.5])
    assert np.isnan(d[0, 0])


def test_png16_writes_out_of_range_depth_as_unknown(tmp_path):
    d = np.array([[1.0, 70.0]], np.float32)
    back = read_depth(write_depth(tmp_path / "far.png", d))
    assert back[0, 0] == pytest.approx(1.0) and np.isnan(back[0, 1])


@pytest.mark.parametrize("ext", [".npy", ".pfm"])
def test_float_formats_round_trip_exactly_with_nan(tmp_path, ext):
    d = sample_depth()
    back = read_depth(write_depth(tmp_path / f"d{ext}", d))
    np.testing.assert_array_equal(back, d)  # NaN == NaN for assert_array_equal


def test_pfm_is_bottom_row_first_little_endian(tmp_path):
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    write_pfm(tmp_path / "a.pfm", a)
    raw = (tmp_path / "a.pfm").read_bytes()
    assert raw.startswith(b"Pf\n3 2\n-1.0\n")
    body = np.frombuffer(raw[len(b"Pf\n3 2\n-1.0\n") :], "<f4")
    np.testing.assert_array_equal(body, [3, 4, 5, 0, 1, 2])


def test_middlebury_pfm_is_read_without_opencvs_255_scaling(data_root):
    path = data_root / "middlebury2014q/motorcycle/disp0GT.pfm"
    ours = read_pfm(path)
    theirs = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    finite = np.isfinite(ours) & np.isfinite(theirs)
    assert ours.shape == (497, 741)
    np.testing.assert_allclose(theirs[finite], ours[finite] * 255, rtol=2e-4)
    assert 5 < np.nanmedian(read_disparity(path)) < 80  # plausible quarter-size disparities


def test_disparity_round_trip(tmp_path):
    disp = np.full((4, 5), 12.25, np.float32)
    disp[0, 0] = np.nan
    for ext in (".npy", ".pfm"):
        np.testing.assert_array_equal(
            read_disparity(write_disparity(tmp_path / f"x{ext}", disp)), disp
        )


def test_reading_bad_inputs_gives_one_sentence(tmp_path):
    with pytest.raises(RigkitError, match="does not exist"):
        read_depth(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(RigkitError, match="cannot read"):
        read_depth(tmp_path / "junk.png")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(RigkitError, match="16-bit"):
        read_depth(tmp_path / "rgb.png")
    with pytest.raises(RigkitError, match="unknown depth format"):
        write_depth(tmp_path / "d.tif", sample_depth())
    with pytest.raises(RigkitError, match="cannot read"):
        read_image(tmp_path / "junk.png")


def test_write_depth_rejects_non_float32_naming_the_argument(tmp_path):
    with pytest.raises(ValueError, match="depth must be float32"):
        write_depth(tmp_path / "d.png", np.ones((3, 3)))


def test_failed_write_leaves_no_file_behind(tmp_path):
    with pytest.raises(RigkitError):
        write_depth(tmp_path / "d.xyz", sample_depth())
    assert list(tmp_path.iterdir()) == []
    # an exception inside the writer removes the temporary file too
    from rigkit.io import atomic_write

    def boom(p):
        p.write_text("partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "out.txt", boom)
    assert list(tmp_path.iterdir()) == []


def test_image_round_trip(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (10, 12, 3), dtype=np.uint8)
    np.testing.assert_array_equal(read_image(write_image(tmp_path / "i.png", img)), img)


def test_point_cloud_ply_round_trip_keeps_metres_and_colours(tmp_path):
    from rigkit.io.cloud import read_ply, write_ply

    pts = np.array([[0.1, 0.2, 1.5], [np.nan, 0, 1], [-1.0, 0.5, 3.25]])
    cols = np.array([[255, 0, 0], [0, 0, 0], [0, 128, 255]], np.uint8)  # BGR
    p, c = read_ply(write_ply(tmp_path / "c.ply", pts, cols))
    np.testing.assert_allclose(p, pts[[0, 2]], atol=1e-6)
    np.testing.assert_array_equal(c, cols[[0, 2]])


def test_written_files_get_the_usual_permissions(tmp_path):
    import os
    import stat

    path = write_depth(tmp_path / "d.png", sample_depth())
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
