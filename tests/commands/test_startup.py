"""A single-frame `rigkit fit` imports only what it uses (docs/startup.md): no open3d without a
point cloud, no numba for feature, no scipy.linalg for numba's BLAS check, no tqdm for one
frame. Checked in a fresh process, by the modules it ends with (not by timing)."""

import json
import subprocess
import sys

import pytest

from rigkit import io
from rigkit.synthetic import default_scene, example_rig, render

HEAVY = ("open3d", "pyrealsense2", "numba", "scipy.linalg", "tqdm", "PIL", "rerun")
PROBE = """
import json, sys
from rigkit.cli import main
rc = main(sys.argv[1:])
print(json.dumps([rc, sorted(m for m in sys.modules if m in {heavy})]))
"""


@pytest.fixture(scope="module")
def frame(tmp_path_factory):
    d = tmp_path_factory.mktemp("frame")
    rig = example_rig(mono_size=(160, 120), rs_size=(160, 120))
    rig.save(d / "rig.yaml")
    # a scene the two cameras share, the RealSense at 160x120 so feature finds its matches:
    # it refuses a pair it cannot match (issue 14, case 6)
    scene = default_scene()
    io.write_image(d / "mono.png", render(scene, rig["mono"])[0])
    color, depth = render(scene, rig["realsense"], *rig.poses["realsense"])
    io.write_image(d / "color.png", color)
    io.write_depth(d / "depth.png", depth)
    return d


def _loaded(args) -> tuple[int, list[str]]:
    code = PROBE.format(heavy=repr(set(HEAVY)))
    r = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return tuple(json.loads(r.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("method", ["reproject", "feature"])
def test_single_frame_fit_imports_only_what_it_uses(frame, method):
    d = frame
    args = ["fit", "--method", method, "--rig", str(d / "rig.yaml"), "--image", str(d / "mono.png")]
    args += ["--color", str(d / "color.png"), "--depth", str(d / "depth.png")]
    # the first run in a fresh clone compiles the kernels, and numba's compiler refreshes its
    # registries (which imports scipy.linalg, rigkit/fit/_jit.py): the claim is about the runs
    # after that, so one run warms the cache first
    _loaded([*args, "--out", str(d / f"warm_{method}.png")])
    rc, heavy = _loaded([*args, "--out", str(d / f"out_{method}.png")])
    # reproject runs numba's kernels; nothing else heavy, and never scipy.linalg (see _jit)
    assert rc == 0 and heavy == (["numba"] if method == "reproject" else [])
