"""numba's start-up for rigkit's kernels, without the part they never use.

Private module. numba's first compile or cache load in a process imports every implementation
module it has (``BaseContext.refresh``). One of them, ``numba.np.arraymath``, checks for a BLAS
by importing ``scipy.linalg``: 0.2-0.5 s of a single-frame ``rigkit fit`` (measured by
benchmarks/startup.py). rigkit's kernels call no BLAS (no ``np.dot`` or ``np.linalg`` inside
``@njit``), so :func:`load_registries` runs that refresh with ``scipy.linalg`` hidden: numba
records "no BLAS" and the kernels load from the cache as before. ``scipy.linalg`` stays
importable afterwards. A kernel that needs BLAS would fail to compile with numba's "scipy 0.16+
is required for linear algebra"; the tests compile every kernel, so that cannot go unnoticed.
"""

from __future__ import annotations

import sys


def load_registries() -> None:
    """Run numba's one-off registry refresh now, skipping its BLAS check (see above)."""
    if "numba.np.arraymath" in sys.modules:  # refreshed already (or someone compiled first)
        return
    hide = "scipy.linalg" not in sys.modules
    if hide:
        sys.modules["scipy.linalg"] = None  # import scipy.linalg now raises ImportError
    try:
        from numba.core.registry import cpu_target

        cpu_target.target_context.refresh()
    finally:
        if hide and sys.modules.get("scipy.linalg", False) is None:
            del sys.modules["scipy.linalg"]
