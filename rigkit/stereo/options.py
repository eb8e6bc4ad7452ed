"""The options of ``rigkit stereo``, each declared once, and its presets.

``OPTIONS`` declares every key of ``DEFAULT_CONF`` (type, allowed values or range, help);
:func:`resolve_conf` merges a preset and the user's values over it and refuses a bad value in
one sentence, before any work. ``PRESETS`` are measured in docs/stereo.md.
"""

from __future__ import annotations

from ..errors import InputError
from ..options import Option, choice, defaults
from ..options import resolve as _resolve

MATCHERS = ("sgbm", "bm")
MODES = ("sgbm_3way", "sgbm", "hh", "hh4")  # match._MODES maps each to OpenCV's constant


def _positive(default, help: str, **kw) -> Option:
    return Option(default, help, low=0, low_open=True, **kw)


OPTIONS: dict[str, Option] = {
    "matcher": choice("sgbm", MATCHERS, "StereoSGBM or StereoBM"),
    "mode": choice("sgbm_3way", MODES, "SGBM mode (sgbm_3way: the only one using every core)"),
    "block_size": Option(
        3,
        "matched block size (px; bm needs >= 5)",
        int,
        low=1,
        rule=lambda v: v % 2 == 1,
        rule_text="an odd integer",
    ),
    "p1": Option(8, "P1 = p1 * channels * block_size^2 (OpenCV's sample scaling)", low=0),
    "p2": Option(32, "P2 = p2 * channels * block_size^2 (must exceed p1)", low=0),
    "prefilter_cap": Option(63, "pre-filter clip of the image derivative", int, low=1),
    "uniqueness": Option(10, "margin (%) by which the best cost must win", int, low=0),
    "speckle_window": Option(
        100, "largest speckle (px) removed (0: no speckle filter)", int, low=0
    ),
    "speckle_range": Option(2, "disparity variation within a speckle (px)", int, low=0),
    "lr_check": choice(
        "internal",
        ("internal", "right", "none"),
        "left-right check: SGBM's disp12MaxDiff, a right matcher, or none",
    ),
    "lr_max_diff": Option(1.0, "largest left-right disagreement kept (px)", low=0),
    "filter": choice(
        "fill", ("fill", "wls", "none"), "what fills and smooths: fill, OpenCV's WLS, none"
    ),
    "fill_scale": _positive(0.5, "resolution of the fill smoother (1.0 = full)", high=1),
    "fill_lambda": _positive(8000.0, "smoothness of the fill"),
    "fill_sigma": _positive(1.5, "colour sensitivity of the fill"),
    "wls_lambda": _positive(8000.0, "smoothness of the WLS filter"),
    "wls_sigma": _positive(1.5, "colour sensitivity of the WLS filter"),
    "pad": Option(True, "pad on the left so the first columns get the whole range", bool),
    "downscale": Option(1, "match at 1/downscale resolution, then upsample", int, low=1),
    "near": _positive(0.3, "nearest depth searched (m): sets the largest disparity"),
    "far": _positive(10.0, "farthest depth searched (m): sets the smallest disparity"),
    "min_disparity": Option(
        None, "smallest disparity searched (px); none: from near/far and the rig", int, none=True
    ),
    "num_disparities": Option(
        None,
        "disparities searched (px); none: from near/far and the rig",
        int,
        low=16,
        none=True,
        rule=lambda v: v % 16 == 0,
        rule_text="a multiple of 16",
    ),
    "rectify_alpha": Option(
        0.0, "stereoRectify alpha: 0 only valid pixels, 1 all source pixels", low=0, high=1
    ),
    "min_confidence": Option(
        0.0, "unknown where confidence is lower (1.0 keeps only measured pixels)", low=0, high=1
    ),
}

DEFAULT_CONF: dict = defaults(OPTIONS)

PRESETS: dict[str, dict] = {
    # a quarter of the pixels and half the disparities: ~4x cheaper, coarser edges
    "fast": {"downscale": 2, "speckle_window": 50, "fill_scale": 1.0},
    # SGBM 3-way, internal LR check, fill at half resolution (the defaults)
    "balanced": {},
    # a second (right) matcher for the LR check and a full-resolution fill
    "quality": {"lr_check": "right", "fill_scale": 1.0},
}


def resolve_conf(preset: str = "balanced", options: dict | None = None) -> dict:
    """``DEFAULT_CONF`` with preset ``preset`` and then ``options`` merged over it, checked.

    Raises InputError naming an unknown preset, key, a value its declaration in ``OPTIONS``
    refuses, or options that do not go together.
    """
    conf = {**_resolve(OPTIONS, PRESETS, preset, options, "stereo"), "preset": preset}
    if conf["matcher"] == "bm" and conf["block_size"] < 5:
        raise InputError(f"stereo option block_size must be >= 5 for bm, got {conf['block_size']}")
    if conf["matcher"] == "bm" and (conf["filter"] == "wls" or conf["lr_check"] == "right"):
        raise InputError("filter 'wls' and lr_check 'right' need matcher 'sgbm' (a right matcher)")
    if not conf["p2"] > conf["p1"]:
        raise InputError(f"stereo option p2 must exceed p1 ({conf['p1']}), got {conf['p2']}")
    if not conf["far"] > conf["near"]:
        raise InputError(f"stereo option far must exceed near ({conf['near']}), got {conf['far']}")
    return conf
