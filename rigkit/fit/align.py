"""rigkit's own depth-to-colour alignment, for the recordings of ``rigkit.io``.

``rigkit.io`` plays recordings and never runs a method: a recording's ``frames(align="rigkit")``
calls the aligner it is given, and this is the one that reprojects with ``reproject`` (the
z-buffer of ``rigkit.fit.reproject``: the colour camera's z, its full lens model).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..rig import Rig

Aligner = Callable[[np.ndarray, np.ndarray, Rig], np.ndarray]


def depth_aligner(**options) -> Aligner:
    """A function ``(color, depth, pair) -> aligned depth`` for ``Recording.frames(aligner=)``.

    color: h x w x 3 uint8 BGR of the colour camera; depth: the depth camera's float32 metres
    (NaN unknown); pair: ``rig.pair(mono=colour camera, realsense=depth camera)``. Returns the
    depth on the colour camera's pixels (h x w float32 metres, NaN unknown). options: the
    ``reproject`` method's options. The fitter (and its caches) is built once and kept.
    """
    from . import FITTERS

    fitter = FITTERS["reproject"](**options)

    def align(color: np.ndarray, depth: np.ndarray, pair: Rig) -> np.ndarray:
        return fitter.fit(color, None, depth, pair).depth

    return align
