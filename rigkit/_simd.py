"""numba's vector width on AVX-512 machines: 512-bit vectors instead of LLVM's default 256.

LLVM's tuning for recent Intel cores (``prefer-256-bit``, on for every AVX-512 core since
Skylake-SP, because early ones lowered their clock on 512-bit instructions) makes its loop
vectoriser use 256-bit vectors even where 512-bit ones are legal: rigkit's float32 kernels ran
8 lanes, not 16 (``<8 x float>`` in their IR). Without it, on this project's machines, one thread
of ``reproject`` took 9.2 instead of 10.8 ms for the real D435 frame into 1080p, 68 instead of
74 ms for the doubled frame into 4K, the same or a little less elsewhere (docs/reproject.md,
round 7; docs/decisions.md says why this is process-wide).

:func:`prefer_wide_vectors` sets numba's CPU features to the host's without that tuning, before
numba builds its code generator (its first compile or cache load in the process). It changes
nothing when numba has already built it (another library compiled first), when the user chose
features or a CPU (``NUMBA_CPU_FEATURES``, ``NUMBA_CPU_NAME``), when ``RIGKIT_VECTOR_WIDTH=256``,
or on a CPU without AVX-512. numba keys its on-disk cache by the features, so kernels compiled
either way never mix.
"""

from __future__ import annotations

import os


def prefer_wide_vectors() -> bool:
    """Let numba's code generator use 512-bit vectors (see the module docstring); returns
    whether the features it will use are now the wide ones."""
    from numba.core import config

    wide = ",-prefer-256-bit"
    if config.CPU_FEATURES is not None:
        return config.CPU_FEATURES.endswith(wide)
    if config.CPU_NAME is not None or os.environ.get("RIGKIT_VECTOR_WIDTH") == "256":
        return False
    from numba.core import codegen, registry

    # numba's private names: where another numba version lacks them, change nothing
    target = getattr(registry, "cpu_target", None)
    get_host_cpu_features = getattr(codegen, "get_host_cpu_features", None)
    if target is None or get_host_cpu_features is None:
        return False
    if "_toplevel_target_context" in vars(target):  # the code generator is built
        return False

    features = get_host_cpu_features()
    if "+avx512f" not in features.split(","):
        return False
    config.CPU_FEATURES = features + wide
    return True
