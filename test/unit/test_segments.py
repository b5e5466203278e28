"""Multiple shooting (core.segments): the segment plan, the selected inverse, and the stacked
gradient (continuity defects, bias random walk, shared blocks) against finite differences."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from flight_state_estimator import config
from flight_state_estimator.core import segments as seg
from flight_state_estimator.core.options import EstimatorOptions, SegmentOptions
from flight_state_estimator.core.problem import build_problem
from flight_state_estimator.errors import EstimationError
from flight_state_estimator.simulate import simulate


def options_with(**segments) -> EstimatorOptions:
    return dataclasses.replace(EstimatorOptions(), segments=SegmentOptions(**segments))


def test_short_records_are_one_segment_the_papers_method():
    t = np.arange(0.0, 60.0, 0.01)
    plan = seg.plan_segments(t, options_with())
    assert plan.count == 1 and plan.start == (0,) and plan.stop == (t.size - 1,)


def test_long_records_split_into_linked_segments_sharing_their_boundary_sample():
    t = np.arange(0.0, 200.0, 0.01)
    plan = seg.plan_segments(t, options_with(length=50.0))
    assert plan.count == 4 and plan.linked == (False, True, True, True)
    assert plan.start[1:] == plan.stop[:-1] and plan.stop[-1] == t.size - 1
    assert np.allclose(np.diff(t[list(plan.start)]), 50.0, atol=0.02)
    assert seg.plan_segments(t, options_with()).count == 10  # automatic: 20-s segments beyond 90 s


def test_manoeuvre_windows_and_imu_gaps_start_unlinked_segments():
    t = np.concatenate([np.arange(0.0, 100.0, 0.01), np.arange(101.0, 200.0, 0.01)])  # a 1-s gap
    plan = seg.plan_segments(t, options_with(length=200.0))
    assert plan.count == 2 and plan.linked == (False, False)
    assert t[plan.stop[0]] < 100.0 <= 101.0 <= t[plan.start[1]]
    plan = seg.plan_segments(t, options_with(length=200.0, windows=((10.0, 40.0), (150.0, 180.0))))
    assert plan.count == 2 and plan.linked == (False, False)
    assert abs(t[plan.start[0]] - 10.0) < 0.011 and abs(t[plan.stop[1]] - 180.0) < 0.011
    with pytest.raises(EstimationError, match='segments.windows'):
        seg.plan_segments(t, options_with(windows=((300.0, 400.0),)))


def random_arrow(rng, n_global, sizes):
    """An SPD matrix with dense global rows/columns and block-tridiagonal local blocks."""
    n = n_global + sum(sizes)
    starts = n_global + np.concatenate([[0], np.cumsum(sizes)])
    M = np.zeros((n, n))
    for s, k in enumerate(sizes):
        cols = list(range(n_global)) + list(range(starts[s], starts[s] + k))
        if s + 1 < len(sizes):
            cols += list(range(starts[s + 1], starts[s + 1] + sizes[s + 1]))
        A = rng.standard_normal((3 * len(cols), len(cols)))
        M[np.ix_(cols, cols)] += A.T @ A
    local = [np.arange(starts[s], starts[s] + k) for s, k in enumerate(sizes)]
    return M, local


def test_selected_covariance_equals_the_dense_inverse_blocks():
    rng = np.random.default_rng(3)
    M, local = random_arrow(rng, 5, [9, 15, 9, 12])
    inv = np.linalg.inv(M)
    cov_g, own, cross = seg.selected_covariance(sp.csr_matrix(M), 5, local)
    g = np.arange(5)
    assert np.allclose(cov_g, inv[np.ix_(g, g)], rtol=1e-8, atol=1e-12)
    for ix, c, x in zip(local, own, cross):
        assert np.allclose(c, inv[np.ix_(ix, ix)], rtol=1e-8, atol=1e-12)
        assert np.allclose(x, inv[np.ix_(ix, g)], rtol=1e-8, atol=1e-12)


@pytest.fixture(scope='module')
def gnss_problem():
    flight = simulate('gnss_ahrs', 4, duration=24.0)
    settings = config.load_settings('gnss_ahrs', ['segments.length=8', 'segments.bias_model=random_walk',
                                                  'imu.accel_bias_random_walk=0.001',
                                                  'imu.gyro_bias_random_walk=0.0001',
                                                  'prior.gyro_bias_z=[0.0, 0.05]'])
    problem = build_problem(flight.record, settings.estimator)
    plan = seg.plan_segments(problem.t, settings.estimator, problem.t_shift)
    assert plan.count == 3
    return problem, plan


def test_stacked_gradient_matches_central_differences(gnss_problem):
    problem, plan = gnss_problem
    segs, n = seg._segments(problem, plan, shared_bias=False)
    values = seg._initial(segs)
    rng = np.random.default_rng(0)
    # Move off the data-derived guess so every defect and bias-walk residual is nonzero.
    values = seg._stepped(segs, values, 1e-3 * rng.standard_normal(n))
    st = seg._evaluate(segs, n, values, True)
    assert st.r_extra.size == 2 * 9 + 2 * 6 and np.abs(st.r_extra).min() > 0
    for _ in range(6):
        d = rng.standard_normal(n)
        d /= np.linalg.norm(d)
        h = 1e-6
        plus = seg._evaluate(segs, n, seg._stepped(segs, values, h * d), False).cost
        minus = seg._evaluate(segs, n, seg._stepped(segs, values, -h * d), False).cost
        fd = (plus - minus) / (2 * h)
        assert fd == pytest.approx(st.gradient @ d, rel=1e-5, abs=1e-6 * np.abs(st.gradient).sum())


def test_multiple_shooting_needs_the_imu_noise_densities(gnss_problem):
    problem, plan = gnss_problem
    quiet = dataclasses.replace(problem, options=dataclasses.replace(
        problem.options, imu=dataclasses.replace(problem.options.imu, gyro_noise_density=0.0)))
    with pytest.raises(EstimationError, match='imu.gyro_noise_density'):
        seg.solve_segmented(quiet, plan)
