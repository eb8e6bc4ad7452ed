"""rigkit.calib.extrinsics.chain: composes poses along the edges, and refuses (instead of
looping for ever) when an edge's parent never links to the reference."""

import numpy as np
import pytest

from rigkit.calib.extrinsics import chain
from rigkit.errors import RigkitError


def _rot_z(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_chain_composes_parent_child_poses():
    Ra, ta = _rot_z(10), np.array([0.1, 0, 0])
    Rb, tb = _rot_z(-4), np.array([0, 0.2, 0])
    poses = chain({("b", "c"): (Rb, tb), ("ref", "b"): (Ra, ta)}, "ref")
    R, t = poses["c"]
    x = np.array([0.3, -0.2, 2.0])
    np.testing.assert_allclose(R @ x + t, Rb @ (Ra @ x + ta) + tb, atol=1e-12)


def test_chain_refuses_an_unreachable_parent():
    eye, zero = np.eye(3), np.zeros(3)
    edges = {("ref", "a"): (eye, zero), ("x", "y"): (eye, zero), ("y", "z"): (eye, zero)}
    with pytest.raises(RigkitError, match=r"camera\(s\) y, z .* reference 'ref'"):
        chain(edges, "ref")
