"""The reference z-buffer: every cell through the scalar float64 path (private module).

``rasterise0`` is ``_raster.rasterise`` with K = 0: no vector cell rows, every cell drawn one at
a time by ``_raster_scalar.cell`` in float64. It is the reference the tests compare the vector
path with (``ReprojectPlan(..., reference=True)``, 4-5x slower), and the fallback for a band or
image too small for a K x K block. Its own module, so a process that never needs it never loads
its compiled code (start-up, issue 17).
"""

from __future__ import annotations

from numba import njit

from ._jit import light_caches
from ._raster import rasterise_body


@njit(cache=True, nogil=True)
def _no_cells(g, band, lim, i, starts, stops, nr, row, check):
    """The ``cell_rowsK`` of K = 0: every cell goes through ``_raster_scalar.cell``."""


@njit(cache=True, nogil=True)
def rasterise0(g, fp, lim, band):
    """``_raster.rasterise`` with every cell on the scalar float64 path."""
    rasterise_body(g, fp, lim, band, _no_cells, 0)


light_caches(globals())  # cache loads without numba's registry refresh (see _jit)
