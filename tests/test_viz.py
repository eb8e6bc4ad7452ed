"""rigkit.viz: every picture carries its key, and the keys agree with the colourings."""

import numpy as np

from rigkit import viz
from rigkit.fit import FITTERS
from rigkit.fit.base import Support


def test_support_legend_covers_every_support_code():
    assert set(viz.SUPPORT_COLOURS) == set(viz.SUPPORT_NAMES) == {int(s) for s in Support}
    for s in Support:
        assert viz.SUPPORT_NAMES[int(s)].split()[0] == s.name.lower()


def _ramp(bar):
    """The colour ramp row of a key drawn by viz._bar (rows 20-35), without the white margin."""
    row = bar[28]
    coloured = np.nonzero(np.any(row != 255, axis=1))[0]
    return row, coloured


def test_depth_colorbar_ends_are_the_colours_of_near_and_far():
    near, far = 1.5, 6.0
    bar = viz.depth_colorbar(near, far, 400)
    row, xs = _ramp(bar)
    probe = viz.colorize_depth(np.array([[near, far]], np.float32), near, far)[0]
    assert np.abs(row[xs[0]].astype(int) - probe[0]).max() <= 8  # near: red end, left
    # the last coloured pixels are the black "unknown" swatch; far sits just before its gap
    ramp_end = xs[np.nonzero(np.diff(xs) > 1)[0][0]]
    assert np.abs(row[ramp_end].astype(int) - probe[1]).max() <= 8
    assert (row[ramp_end + 1 :] == 0).all(axis=1).any()  # the "unknown" swatch: black


def test_tick_values_are_round_and_inside_the_range():
    ticks = viz._nice_ticks(2.13, 4.37)
    assert ticks == [2.5, 3.0, 3.5, 4.0]
    assert viz._nice_ticks(0, 0.1) == [0.0, 0.02, 0.04, 0.06, 0.08, 0.1]


def test_error_colorbar_shows_the_missing_and_no_truth_colours():
    bar = viz.error_colorbar(600)
    colours = {tuple(int(v) for v in px) for px in bar[28]}
    assert viz.MISSING_COLOUR in colours and viz.NO_TRUTH_COLOUR in colours


def test_with_key_puts_keys_under_the_picture_side_by_side_or_stacked():
    img = np.zeros((100, 900, 3), np.uint8)
    wide = viz.with_key(img, [lambda w: viz.depth_colorbar(1, 2, w), viz.support_legend])
    legend_h = viz.support_legend(450).shape[0]
    assert wide.shape[1] == 900 and wide.shape[0] == 100 + max(58, legend_h)  # keys in one row
    narrow = viz.with_key(img[:, :300], [lambda w: viz.depth_colorbar(1, 2, w), viz.support_legend])
    assert narrow.shape[1] == 300 and narrow.shape[0] > 100 + 58 + 40  # one under the other


def test_fit_preview_has_a_depth_bar_and_the_support_legend():
    rng = np.random.default_rng(0)
    mono = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    support = np.repeat(np.arange(5, dtype=np.uint8), 32)[None, :].repeat(120, 0)
    depth = np.where(support == 1, 2.0, np.nan).astype(np.float32)
    res = FITTERS["reproject"]().preview.__func__  # the shared FitterBase preview
    from rigkit.fit.base import DepthResult

    pic = res(FITTERS["reproject"](), DepthResult(depth, support), mono, None, None)
    tiles_h = 28 + 360
    assert pic.shape[0] >= tiles_h + 58
    key = pic[tiles_h:]
    for code, colour in viz.SUPPORT_COLOURS.items():  # every swatch of the legend is drawn
        assert (key == colour).all(axis=2).any(), f"support code {code} missing from the legend"


def test_colorize_uses_a_fixed_range_and_paints_unknown_black():
    d = np.array([[1.0, 2.0, np.nan, 10.0]], np.float32)
    a = viz.colorize_depth(d, near=1.0, far=4.0)
    b = viz.colorize_depth(d * 1, near=1.0, far=4.0)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (1, 4, 3) and a.dtype == np.uint8
    assert np.all(a[0, 2] == 0) and not np.array_equal(a[0, 0], a[0, 1])
    np.testing.assert_array_equal(a[0, 3], viz.colorize_depth(np.float32([[4.0]]), 1.0, 4.0)[0, 0])
