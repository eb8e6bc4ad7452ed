"""numba's start-up for rigkit's kernels, without the part they never use.

Private module. Before numba loads a compiled kernel from its on-disk cache, it refreshes its
registries (``Cache.load_overload`` calls ``BaseContext.refresh``), which imports every
implementation module it has: typed containers, jitclass, np.random, polynomials, cffi, and
``numba.np.arraymath``, which checks for a BLAS by importing ``scipy.linalg``. A kernel loaded
from the cache needs none of that: its machine code is in the cache file, and rebuilding it
imports the few implementation modules its code refers to. It needs numba's runtime (NRT),
which the refresh starts first. :func:`light_caches` gives rigkit's kernels a cache that starts
the runtime and loads, without the refresh: 0.18 s of CPU less in a single-frame ``rigkit fit
--method reproject`` (benchmarks/startup.py; docs/startup.md). Compiling a kernel (a cache
miss) still refreshes everything first, in numba's compiler, as it must.

numba keys a cached kernel by its own bytecode and checks only its own file's time stamp, so a
kernel whose callee in another file changed (``_rasterise2`` inlines ``_raster_cells``) would
load its stale machine code. The light cache adds a digest of every kernel file
(``_raster*.py``) to the key: any change to any of them recompiles every kernel once.

numba's cache classes are not public API; where they differ from what this expects (another
numba version), the kernels keep numba's own cache and behaviour.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from .._simd import prefer_wide_vectors

prefer_wide_vectors()  # before any kernel compiles or loads (rigkit/_simd.py)

KERNEL_FILES = "_raster*.py"  # the files whose kernels call each other (inlined across files)


def light_caches(namespace: dict) -> None:
    """Give every cached numba kernel in ``namespace`` (a module's ``globals()``) the cache
    described above."""
    from numba.core import caching
    from numba.core.dispatcher import Dispatcher

    light = _light_cache_class(caching)
    if light is None:
        return
    for obj in list(namespace.values()):
        if isinstance(obj, Dispatcher) and type(getattr(obj, "_cache", None)) is light.__base__:
            obj._cache.__class__ = light


_LIGHT = []


def _light_cache_class(caching):
    if _LIGHT:
        return _LIGHT[0]
    base = getattr(caching, "FunctionCache", None)
    ok = base is not None and all(
        hasattr(base, name)
        for name in ("_guard_against_spurious_io_errors", "_load_overload", "_index_key")
    )
    if not ok:
        _LIGHT.append(None)
        return None

    class LightFunctionCache(base):
        """``FunctionCache`` whose loads start the runtime instead of a full refresh."""

        def load_overload(self, sig, target_context):
            from numba.core.runtime import rtsys

            rtsys.initialize(target_context)  # what the loaded code calls into (NRT)
            with self._guard_against_spurious_io_errors():
                return self._load_overload(sig, target_context)

        def _index_key(self, sig, codegen):
            return (*super()._index_key(sig, codegen), kernel_digest())

    _LIGHT.append(LightFunctionCache)
    return LightFunctionCache


_DIGEST = []


def kernel_digest(folder: Path | None = None) -> str:
    """sha256 (hex) of the bytes of every kernel file in ``folder`` (default: this package),
    in name order; computed once per process for the package."""
    if folder is not None:
        return _digest(folder)
    if not _DIGEST:
        _DIGEST.append(_digest(Path(__file__).parent))
    return _DIGEST[0]


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(folder.glob(KERNEL_FILES)):
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()
