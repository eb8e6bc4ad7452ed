"""Depth from two cameras of a rig: rectify, match (StereoSGBM), check, filter, depth, clouds.

The package has the shape of ``fit/`` and ``calib/``:

- ``rectify``: ``cv2.stereoRectify`` + remap tables (:class:`Rectification`), cached per camera
  pair (:class:`RectificationCache`); input that is already rectified keeps its own pixel grid.
- ``match``: StereoSGBM (``MODE_SGBM_3WAY`` by default, the only mode that uses every core) or
  StereoBM, a left-right check and a filter (the module explains each choice).
- ``pipeline``: presets and options (``PRESETS``, ``DEFAULT_CONF``, :func:`resolve_conf`),
  :func:`match`/:func:`disparity` on a rectified pair, :func:`disparity_to_depth` and
  :func:`point_cloud` through Q, and :class:`StereoPipeline` for a sequence of pairs.

The public names below are re-exported here. The functions :func:`match` and :func:`rectify`
share their names with the submodules ``match`` and ``rectify``: ``rigkit.stereo.match`` is the
function, ``from rigkit.stereo.match import fill_invalid`` still reaches the module.
"""

from __future__ import annotations

from .pipeline import (
    DEFAULT_CONF,
    PRESETS,
    StereoFrame,
    StereoPipeline,
    StereoResult,
    disparity,
    disparity_range,
    disparity_to_depth,
    match,
    point_cloud,
    resolve_conf,
)
from .rectify import Rectification, RectificationCache, q_matrix, rectify

__all__ = [
    "DEFAULT_CONF",
    "PRESETS",
    "Rectification",
    "RectificationCache",
    "StereoFrame",
    "StereoPipeline",
    "StereoResult",
    "disparity",
    "disparity_range",
    "disparity_to_depth",
    "match",
    "point_cloud",
    "q_matrix",
    "rectify",
    "resolve_conf",
]
