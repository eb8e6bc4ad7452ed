"""Fixtures shared by the fitter tests."""

from __future__ import annotations

import pytest

from rigkit import synthetic as sy


@pytest.fixture(scope="session")
def frame():
    """mono 400x300 + RealSense 320x240 (2° rotation, 5 cm baseline, other focal length):
    (mono BGR, RealSense BGR, RealSense depth m, the mono's true depth m)."""
    rig = sy.example_rig(mono_size=(400, 300), rs_size=(320, 240))
    scene = sy.default_scene()
    mono, mono_z = sy.render(scene, rig["mono"])
    T = rig.pose("realsense")
    color, depth = sy.render(scene, rig["realsense"], T[:3, :3], T[:3, 3])
    return mono, color, depth, mono_z
