"""The kernels' cache key covers every kernel file (rigkit/fit/_jit.py): numba alone keys a
kernel by its own bytecode and file, so a changed callee in another file loaded stale code."""

import shutil

from numba.core import caching

from rigkit.fit import _jit, _raster


def test_a_change_to_any_kernel_file_changes_the_digest(tmp_path):
    src = _jit.Path(_jit.__file__).parent
    for f in src.glob(_jit.KERNEL_FILES):
        shutil.copy(f, tmp_path / f.name)
    assert _jit.kernel_digest(tmp_path) == _jit.kernel_digest()
    with open(tmp_path / "_raster_cells.py", "a") as fh:
        fh.write("# a callee changed\n")
    assert _jit.kernel_digest(tmp_path) != _jit.kernel_digest()


def test_the_light_cache_keys_kernels_by_that_digest():
    cache = _raster._rasterise2._cache
    light = _jit._light_cache_class(caching)
    assert type(cache) is light  # _raster's kernels use the light cache
    codegen = _raster._rasterise2.targetctx.codegen()
    key = cache._index_key((), codegen)
    plain = caching.FunctionCache._index_key(cache, (), codegen)
    assert key == (*plain, _jit.kernel_digest())
