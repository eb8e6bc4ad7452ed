"""rigkit._simd: numba's 512-bit vectors on AVX-512 machines, and every way to keep LLVM's
default (round 7 of issue 12, docs/decisions.md). Each case runs in a fresh interpreter, since
the setting only takes effect before numba builds its code generator."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

_PROBE = """
import json, sys
{before}
import rigkit.fit._raster  # imports rigkit.fit._jit, which sets the features
from numba.core import config
from numba.core.codegen import get_host_cpu_features
print(json.dumps({{"features": config.CPU_FEATURES,
                   "avx512": "+avx512f" in get_host_cpu_features().split(",")}}))
"""


def _probe(before: str = "", **env) -> dict:
    full = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CPU", "RIGKIT_VEC"))}
    full.update(env)
    out = subprocess.run(
        [sys.executable, "-c", _PROBE.format(before=before)],
        capture_output=True, text=True, env=full, check=True, timeout=120,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_wide_vectors_on_avx512_and_the_host_features_otherwise_unchanged():
    got = _probe()
    if not got["avx512"]:
        assert got["features"] is None  # nothing to change without AVX-512
        pytest.skip("this CPU has no AVX-512")
    assert got["features"].endswith(",-prefer-256-bit")
    from numba.core.codegen import get_host_cpu_features

    assert got["features"] == get_host_cpu_features() + ",-prefer-256-bit"


def test_the_users_choice_and_an_already_built_code_generator_are_kept():
    assert _probe(RIGKIT_VECTOR_WIDTH="256")["features"] is None
    assert _probe(NUMBA_CPU_FEATURES="+sse2")["features"] == "+sse2"
    assert not (_probe(NUMBA_CPU_NAME="generic")["features"] or "").endswith("256-bit")
    # another library compiled first: numba's code generator exists, and stays as it is
    before = "import numba\nnumba.njit(lambda x: x + 1)(1)"
    assert _probe(before)["features"] is None
