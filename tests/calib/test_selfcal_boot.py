"""The jackknife's degrees of freedom and coverage factor (``rigkit.calib.selfcal_boot``)."""

from __future__ import annotations

import numpy as np
from scipy import stats

from rigkit.calib import selfcal_boot as sb


def test_the_t_factor_widens_a_sigma_estimated_from_few_degrees_of_freedom():
    assert abs(sb._t_factor(1e9) - 1.0) < 1e-4  # a known variance: the sigma itself
    assert abs(sb._t_factor(5) - 1.1105) < 1e-3  # t_5(0.8413)
    assert sb._t_factor(2) > sb._t_factor(5) > sb._t_factor(20) > 1
    assert sb._t_factor(0.2) == sb._t_factor(1.0)  # never below one degree of freedom


def test_effective_dof_counts_the_blocks_that_carry_the_variance():
    J = np.eye(13)
    alike = np.ones((40, 13))
    alike[::2] *= -1  # 40 blocks of equal weight
    assert all(abs(v - 40) < 1e-9 for v in sb._effective_dof(J, alike).values())
    one = np.full((40, 13), 1e-6)
    one[7] = 1.0  # one block carries it all
    assert all(v < 1.01 for v in sb._effective_dof(J, one).values())


def test_the_t_factor_restores_the_coverage_of_a_variance_from_few_blocks():
    # a 1-D mean estimated from G blocks, its jackknife variance from the same blocks: with
    # equal blocks the jackknife has G - 1 degrees of freedom, and sigma * t covers 68 %
    rng = np.random.default_rng(0)
    G, n = 6, 20000
    x = rng.standard_normal((n, G))
    dev = x - x.mean(axis=1, keepdims=True)
    sigma = np.sqrt((dev**2).sum(axis=1) / (G - 1) / G)
    err = np.abs(x.mean(axis=1))
    plain = np.mean(err <= sigma)
    widened = np.mean(err <= sigma * stats.t.ppf(0.841345, G - 1))
    assert plain < 0.65 and abs(widened - 0.6827) < 0.01
