"""The options of the ``feature`` method, each declared once, and its presets ``paper`` and
``robust`` (the values; docs/feature.md measures each change from ``paper``).

Every option's default is the paper's value (``PAPER``); ``ROBUST``, the method's default
preset, changes the ones that measured better on benchmarks/transfer_middlebury.py.
"""

from __future__ import annotations

from ..options import Option, choice, defaults

# rigkit.matching._detector builds each; sift_default: OpenCV's SIFT without precise
# upscaling (its keypoints 0.25 px off), kept to measure against (docs/selfcal.md)
DETECTORS = ("sift", "orb", "orb_dense", "akaze", "sift_default")
# = rigkit.matching.OUTLIER_TESTS, corroborated_depth's tests (this module is stdlib only;
# tests/fit/test_rig_pair.py ties the two)
OUTLIER_TESTS = ("neighbours", "drop", "median3", "median5", "none")
MAX_DEPTH_M = 20.0  # = rigkit.io.realsense_frames.MAX_DEPTH_M (this module is stdlib only)

OPTIONS: dict[str, Option] = {
    "detector": choice("sift", DETECTORS, "keypoints and descriptors matched between the images"),
    "n_features": Option(0, "most keypoints per image (0: all the detector finds)", int, low=0),
    "ratio": Option(
        0.75,
        "Lowe's ratio test: best distance below ratio x second best",
        low=0,
        high=1,
        low_open=True,
    ),
    "ransac": choice(
        "fundamental",
        ("fundamental", "homography", "none"),
        "model RANSAC fits to the matches (fundamental: a 3-D scene seen from two places)",
    ),
    "ransac_px": Option(3.0, "RANSAC inlier threshold (px)", low=0, low_open=True),
    "unique": Option(False, "keep a RealSense keypoint in one match only", bool),
    "work_scale": Option(
        1.0, "matching size as a multiple of the RealSense colour size", low=0, low_open=True
    ),
    "keep_aspect": Option(
        False, "match at the mono image's own aspect ratio (false: refuse ratios >2% apart)", bool
    ),
    "resize": choice(
        "linear",
        ("linear", "area", "fast"),
        "how the mono image is reduced (fast: linear to twice the size, then area)",
    ),
    "superpixels": Option(50, "number of SLIC regions", int, low=1),
    "slic_algorithm": choice("slico", ("slic", "slico", "mslic"), "cv2.ximgproc SLIC variant"),
    "slic_iterations": Option(10, "SLIC iterations", int, low=1),
    "slic_scale": Option(
        1.0, "SLIC runs at this share of the working size", low=0, high=1, low_open=True
    ),
    "edge_jump": Option(
        None,
        "drop matches whose depth jumps by more than this (relative); none keeps all",
        low=0,
        low_open=True,
        none=True,
    ),
    "aggregate": choice(
        "mean", ("mean", "median", "plane"), "how a superpixel's samples become its depth"
    ),
    "fill_colour": Option(
        None,
        "fill empty superpixels from the most similar neighbour within this Lab "
        "distance; none leaves them empty",
        low=0,
        low_open=True,
        none=True,
    ),
    "transfer": choice(
        "none", ("none", "projective"), "projective: carry every RealSense pixel across"
    ),
    "min_matches": Option(8, "matches with depth a transfer needs", int, low=1),
    "fill_min_matches": Option(
        8, "fewer matches with depth: the result is all unknown", int, low=0
    ),
    "retry": choice(
        None, DETECTORS, "a second detector for low-texture frames (none: no retry)", none=True
    ),
    "retry_below": Option(0, "run the retry when fewer matches than this have depth", int, low=0),
    "resect_min_inliers": Option(
        12, "fewer resection inliers: no projective transfer (a resection needs 6)", int, low=6
    ),
    "fallback": choice(
        None,
        ("paper",),
        "superpixels for the matches when nothing transfers (none: ours)",
        none=True,
    ),
    "transfer_px": Option(2.0, "RANSAC threshold of the resection (px)", low=0, low_open=True),
    "denoise": Option(
        0,
        "median filter size for the carried depth (0: none)",
        int,
        rule=lambda v: v in (0, 3, 5),
        rule_text="0, 3 or 5",
    ),
    "hole_fill": choice(
        "superpixel",
        ("superpixel", "nearest", "background"),
        "how holes in the carried depth are filled",
    ),
    "photo_check": Option(False, "pick among equally good fits by image agreement", bool),
    "upsample": choice(
        "nearest", ("nearest", "edge"), "enlargement to full size (edge: colour-guided at edges)"
    ),
    "max_gap": Option(
        0.1, "widest hole 'background' fills, as a share of the image", low=0, high=1
    ),
    "fill": Option(True, "false: keep only the observed pixels", bool),
    # not in the paper, so in both presets: RealSense depth that is no measurement is never
    # carried (2% random depths: AbsRel x1.00 of clean instead of up to x65; docs/feature.md)
    "max_depth": Option(
        MAX_DEPTH_M,
        "RealSense depth beyond this (m) is unknown (rigkit fit --max-depth sets it)",
        low=0,
        low_open=True,
        none=True,
    ),
    "outlier_test": choice(
        "neighbours",
        OUTLIER_TESTS,
        "RealSense depth its neighbours do not corroborate: replaced by theirs or dropped "
        "(neighbours), dropped (drop), a median filter (median3, median5), kept (none)",
    ),
    "outlier_tol": Option(
        0.05,
        "neighbours within this relative depth corroborate a pixel",
        low=0,
        high=1,
        low_open=True,
    ),
    "outlier_agree": Option(2, "how many of the 8 neighbours must", int, low=0, high=8),
}

PAPER = defaults(OPTIONS)  # section 2.2 of the paper, Steps 1-4

# Each change from PAPER measured on benchmarks/transfer_middlebury.py (docs/feature.md).
ROBUST = {
    **PAPER,
    "detector": "orb",  # SIFT: +0.006 clean, -0.002 degraded, 80 ms slower at 640x480
    "n_features": 2000,
    "keep_aspect": True,  # any aspect ratio: match at the mono's own shape
    "resize": "fast",  # 2 ms instead of 23 for 4384x3288; same accuracy
    "superpixels": 600,  # they only fill holes now: smaller ones follow the image better
    "slic_algorithm": "slic",
    "slic_iterations": 1,  # with slic_scale 0.5: ~5 ms instead of 110, no worse (docs)
    "slic_scale": 0.5,
    "aggregate": "median",
    "fill_colour": 12.0,  # empty superpixels from their most similar neighbour (Lab distance)
    "transfer": "projective",  # the big one: 0.29 -> 0.92 good rate
    "hole_fill": "background",
    "photo_check": True,  # guards against a bad resection when matches are few (art)
    "upsample": "edge",
    "min_matches": 12,  # a resection needs 6; 12 leaves RANSAC something to choose from
    "retry": "sift",
    "retry_below": 70,  # measured: 100 costs art (degraded) 0.011; 12 leaves 3 variants below paper
    "fallback": "paper",
}

PRESETS = {"paper": PAPER, "robust": ROBUST}

# What the superpixel fill of the matches uses when no transfer worked (``fallback``).
FALLBACKS = {
    "paper": {
        k: PAPER[k]
        for k in ("superpixels", "slic_algorithm", "slic_iterations", "slic_scale", "aggregate")
    }
    | {"fill_colour": None},
}
