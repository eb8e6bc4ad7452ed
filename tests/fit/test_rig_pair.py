"""Fitters take any two cameras of a rig by name (``Rig.pair``), not the literal names
``mono`` and ``realsense``: the same frame through a rig whose cameras are called ``a`` and
``b`` (and a third camera beside them) gives the same depth, and it matches the ray-cast truth."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from rigkit import synthetic as syn
from rigkit.errors import InputError
from rigkit.evaluate import depth_metrics
from rigkit.fit import FITTERS
from rigkit.rig import Rig


@functools.cache
def _frame():
    """A small mono + RealSense frame of the default scene, its truth, and the rig with the
    cameras renamed to a (mono) and b (RealSense), plus an unrelated camera c as reference."""
    rig = syn.example_rig(mono_size=(320, 240), rs_size=(160, 120))
    scene = syn.default_scene()
    mono, truth = syn.render(scene, rig["mono"])
    R, t = rig.poses["realsense"]
    color, depth = syn.render(scene, rig["realsense"], R, t)
    # reference c: X_a = X_c + up (c sits 10 cm from a); b keeps its pose relative to a
    up = np.array([0.0, 0.1, 0.0])
    R_b, t_b = rig.poses["realsense"]
    named = Rig(
        {"c": rig["mono"], "a": rig["mono"], "b": rig["realsense"]},
        {"a": (np.eye(3), up), "b": (R_b, R_b @ up + t_b)},
        reference="c",
    )
    return rig, named, mono, color, depth, truth


def test_reproject_works_on_a_rig_whose_cameras_are_named_a_and_b():
    rig, named, mono, _, depth, truth = _frame()
    pair = named.pair(mono="a", realsense="b")
    assert pair.reference == "a" and set(pair.cameras) == {"a", "b"}
    np.testing.assert_allclose(pair.transform("a", "b"), rig.transform("mono", "realsense"))
    got = FITTERS["reproject"]().fit(mono, None, depth, pair)
    ref = FITTERS["reproject"]().fit(mono, None, depth, rig)
    np.testing.assert_array_equal(got.depth, ref.depth)  # the names change nothing
    np.testing.assert_array_equal(got.support, ref.support)
    m = depth_metrics(got.depth, truth, np.isfinite(truth))
    assert m["coverage"] > 0.8 and m["median_rel"] < 0.005


def test_feature_and_auto_accept_a_pair_with_other_names():
    rig, named, mono, color, depth, truth = _frame()
    pair = named.pair(mono="a", realsense="b")
    got = FITTERS["feature"]().fit(mono, color, depth, pair)
    ref = FITTERS["feature"]().fit(mono, color, depth, rig)
    np.testing.assert_array_equal(got.depth, ref.depth)
    m = depth_metrics(got.depth, truth, np.isfinite(truth))
    assert m["coverage"] > 0.5 and m["median_rel"] < 0.05
    # auto with a full pair reprojects with it (no self-calibration): reproject's result
    auto = FITTERS["auto"](fill=False).fit(mono, color, depth, pair)
    np.testing.assert_array_equal(
        auto.depth, FITTERS["reproject"]().fit(mono, None, depth, rig).depth
    )
    assert auto.info["rig_source"] == {"source": "rig"}


def test_pair_refuses_one_camera_twice_and_a_rig_without_roles_says_how_to_name_them():
    _, named, mono, _, depth, _ = _frame()
    with pytest.raises(InputError, match="two different cameras"):
        named.pair(mono="a", realsense="a")
    with pytest.raises(InputError, match="no camera named 'x'"):
        named.pair(mono="x", realsense="b")
    with pytest.raises(InputError, match=r"rig\.pair\(mono=NAME, realsense=NAME\)"):
        FITTERS["reproject"]().fit(mono, None, depth, named)  # a, b, c: which is which?


def test_fitter_protocol_declares_what_the_cli_reads():
    from rigkit.fit.base import DepthFitter

    assert {"needs_rig", "needs_color"} <= set(DepthFitter.__annotations__)
    for cls in FITTERS.values():
        assert isinstance(cls.needs_rig, bool) and isinstance(cls.needs_color, bool)
    assert FITTERS["reproject"].needs_rig and not FITTERS["reproject"].needs_color
    assert FITTERS["feature"].needs_color and not FITTERS["feature"].needs_rig


def test_the_outlier_tests_feature_declares_are_those_the_matching_layer_runs():
    # feature_options stays stdlib-only (fast --help), so it cannot import rigkit.matching
    from rigkit.fit.feature_options import OUTLIER_TESTS as declared
    from rigkit.matching import OUTLIER_TESTS as run

    assert declared == run
