"""One ``info`` schema for every method (rigkit.fit.base.STAGES): ``timings`` in seconds under
the shared stage names with a ``total``, ``counts``, and ``conf``, the resolved configuration;
stereo's ``StereoResult`` too."""

import numpy as np
import pytest

from rigkit.compare import realsense_view
from rigkit.datasets import bundled_scene
from rigkit.fit import FITTERS
from rigkit.fit.base import STAGES, Support
from rigkit.rig import Rig
from rigkit.stereo import StereoPipeline


@pytest.fixture(scope="module")
def frame():
    return realsense_view(bundled_scene(), scale=0.5, degrade=True, seed=0)


def _check_timings(t: dict, stages: set[str]) -> None:
    assert set(t) == stages and set(t) <= set(STAGES), t
    assert all(isinstance(v, float) and v >= 0 for v in t.values()), t
    assert t["total"] >= max(v for k, v in t.items() if k != "total") * 0.999, t


CASES = [
    ("feature", {"preset": "robust"},
     {"outliers", "resize", "match", "transfer", "superpixels", "fill", "upsample", "total"}),
    ("feature", {"preset": "paper"},
     {"outliers", "resize", "match", "transfer", "superpixels", "fill", "upsample", "total"}),
    ("reproject", {}, {"reproject", "total"}),
    ("reproject", {"fill": True}, {"reproject", "fill", "total"}),
    ("auto", {}, {"reproject", "fill", "total"}),  # with a calibrated rig: reproject + fill
]  # fmt: skip


@pytest.mark.parametrize(("method", "options", "stages"), CASES)
def test_every_fitter_reports_timings_counts_and_conf(frame, method, options, stages):
    fitter = FITTERS[method](**options)
    res = fitter.fit(frame.mono, frame.rs_color, frame.rs_depth, frame.rig)
    _check_timings(res.info["timings"], stages)
    counts = res.info["counts"]
    assert counts == {s.name.lower(): int((res.support == s).sum()) for s in Support}
    assert sum(counts.values()) == res.depth.size
    assert res.info["conf"] == fitter.conf and res.info["conf"] is not fitter.conf


@pytest.mark.parametrize("preset", ["balanced", "fast", "quality"])
def test_stereo_reports_the_same_schema(frame, preset):
    cam = frame.rig["mono"]
    rig = Rig({"left": cam, "right": cam}, {"right": (np.eye(3), [-0.1, 0, 0])}, "left")
    pipe = StereoPipeline(rig, rectified=True, preset=preset, options={"near": 1, "far": 20})
    out = pipe.process(frame.mono, frame.mono)
    _check_timings(out.info["timings"], {"rectify", "match", "filter", "total"})
    c = out.info["counts"]
    assert c["pixels"] == out.disparity.size
    assert c["valid"] == np.isfinite(out.disparity).sum() >= c["measured"] > 0
    assert out.info["conf"] == pipe.conf and "confidence" not in out.info["conf"]
