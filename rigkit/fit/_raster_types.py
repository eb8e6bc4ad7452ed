"""The argument groups of the reprojection kernels (private module).

The numba kernels of ``_raster*.py`` take these named tuples instead of long positional lists:
numba passes a named tuple of arrays and scalars by value and reads its fields as cheaply as
separate arguments (the compiled loops are the same), and a call site names what it passes.
The classes live at module level, so numba's on-disk cache can key the kernels by them.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

# Reason codes for pixels without depth (kept in a uint8 buffer; the larger code wins).
REASON_NONE, REASON_HOLE, REASON_OCCLUDED = 0, 1, 2


class Rays(NamedTuple):
    """The source camera's undistorted rays (``reproject_plan.source_rays``)."""

    rx: np.ndarray  # h x w float32 x/z of the pixel centres (1 x w when it follows the column)
    ry: np.ndarray  # h x w float32 y/z (h x 1 when it follows the row)
    corners: np.ndarray  # (h+1) x (w+1) x 2 float32 x/z, y/z of the pixel corners


class Grid(NamedTuple):
    """The source grid, h x w, and where it lands in the target (``project_grid``)."""

    depth: np.ndarray  # h x w float32 metres, NaN unknown
    fill: np.ndarray  # h x w float32 stand-in depth of unknown pixels (``row_fill``)
    U: np.ndarray  # h x w float32 target column of each pixel centre, NaN not placed
    V: np.ndarray  # h x w float32 target row
    IZ: np.ndarray  # h x w float32 1 / target z, 0 where the pixel has no usable depth
    full: np.ndarray  # (h+1) x (w+1) bool: cell (i, j) is full[i+1, j+1] (``full_cells``)
    lo: np.ndarray  # h float64: the smallest target row each source row reaches (``row_span``)
    hi: np.ndarray  # h float64: the largest (+inf / -inf for a row with none)


class Footprints(NamedTuple):
    """The border pixels' footprints, a list per source row (``border_footprints``)."""

    count: np.ndarray  # h int64: row i's are the first count[i] entries
    boxes: np.ndarray  # h x w x 4 int32: xmin, xmax, ymin, ymax in the target
    izs: np.ndarray  # h x w float64: their 1/z, pushed back by the jump ratio


class Limits(NamedTuple):
    """The scalar tolerances of one call (float64)."""

    ratio: float  # 1 + max_jump: corners farther apart in depth span an edge
    max_side: float  # target px: a larger triangle is a wrap, never a surface
    min_open: float  # doubled target area (px²) a jump triangle needs to mark OCCLUDED
    reach: float  # target rows a footprint may lie beyond its source row's span


class Band(NamedTuple):
    """Target rows [ylo, yhi] of the output buffers, which one task owns."""

    buf: np.ndarray  # H x W float32 1/z (0 empty; footprints negative)
    reason: np.ndarray  # H x W uint8 REASON_* codes
    ylo: int
    yhi: int


class CellRow(NamedTuple):
    """What the vector pass computes for one cell row (``_raster_cells``), per cell j."""

    val: np.ndarray  # (K*K) x (w-1) float32: the 1/z of the K x K pixels from (x0, y0), 0 none
    at: np.ndarray  # 2 x (w-1) int32: x0, y0, the K x K block's corner in the target
    state: np.ndarray  # (w-1) uint8: CELL_SCALAR, CELL_DONE or CELL_IDLE


# ``CellRow.state``: the cell needs the scalar path (``_raster_scalar.cell``); the vector pass
# computed it (paint ``val``); it would draw and mark nothing (``idle_cells``): skip it.
CELL_SCALAR, CELL_DONE, CELL_IDLE = 0, 1, 2
