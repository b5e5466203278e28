"""Multiple shooting (core.segments): the segment plan, the selected inverse, and the stacked
gradient (continuity defects, bias random walk, shared blocks) against finite differences."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from flight_state_estimator import params as config
from flight_state_estimator.core import coloured, linalg
from flight_state_estimator.core import segments as seg
from flight_state_estimator.core.error_bars import uncertainty as estimator_uncertainty
from flight_state_estimator.core.evaluation import evaluate
from flight_state_estimator.core.options import EstimatorOptions, SegmentOptions
from flight_state_estimator.core.problem import build_problem
from flight_state_estimator.core.segments import plan as seg_plan
from flight_state_estimator.core.segments import shooting
from flight_state_estimator.core.segments import uncertainty as seg_uncertainty
from flight_state_estimator.errors import EstimationError
from flight_state_estimator.sim.flight import simulate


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


def test_selected_inverse_equals_the_dense_inverse_blocks():
    rng = np.random.default_rng(3)
    M, local = random_arrow(rng, 5, [9, 15, 9, 12])
    inv = np.linalg.inv(M)
    g = np.arange(5)
    sel = linalg.selected_inverse(sp.csr_matrix(M), g, local)
    assert np.allclose(sel.globals, inv[np.ix_(g, g)], rtol=1e-8, atol=1e-12)
    for j, ix in enumerate(local):
        assert np.allclose(sel.own[j], inv[np.ix_(ix, ix)], rtol=1e-8, atol=1e-12)
        assert np.allclose(sel.cross[j], inv[np.ix_(ix, g)], rtol=1e-8, atol=1e-12)
        if j + 1 < len(local):
            assert np.allclose(sel.next[j], inv[np.ix_(ix, local[j + 1])], rtol=1e-8, atol=1e-12)
            assert np.allclose(sel.block(j + 1, j), inv[np.ix_(local[j + 1], ix)], rtol=1e-8, atol=1e-12)
    with pytest.raises(ValueError, match='outside the selected pattern'):
        sel.block(0, 2)


def test_sandwich_blocks_equal_the_dense_sandwich_without_forming_it():
    rng = np.random.default_rng(5)
    N, local = random_arrow(rng, 6, [9, 9, 12, 9])
    K, _ = random_arrow(np.random.default_rng(6), 6, [9, 9, 12, 9])  # same pattern, other values
    scale = 10.0 ** rng.uniform(-4, 4, N.shape[0])  # information over eight orders of magnitude
    N, K = N * np.outer(scale, scale), K * np.outer(scale, scale)
    n_inv = np.linalg.inv(N)
    dense = n_inv @ K @ n_inv
    blocks = seg_uncertainty.SandwichBlocks(sp.csr_matrix(N), sp.csr_matrix(K), 6, local)
    posterior = seg_uncertainty.SandwichBlocks(sp.csr_matrix(N), None, 6, local)
    for s in range(len(local)):
        # a segment's coordinates: some globals, its own block and the next one's (its defect)
        after = local[s + 1][:4] if s + 1 < len(local) else []
        cols = np.concatenate([[0, 2, 5], local[s], after]).astype(int)
        ref = dense[np.ix_(cols, cols)]
        assert np.allclose(blocks.sandwich(cols, cols), ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
        ref = n_inv[np.ix_(cols, cols)]
        assert np.allclose(blocks.n_inv(cols, cols), ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())
        assert np.allclose(posterior.sandwich(cols, cols), ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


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
    segs, n = seg_plan.build_segments(problem, plan, shared_bias=False)
    values = shooting._initial(segs)
    rng = np.random.default_rng(0)
    # Move off the data-derived guess so every defect and bias-walk residual is nonzero.
    values = shooting._stepped(segs, values, 1e-3 * rng.standard_normal(n))
    st = shooting._evaluate(segs, n, values, True)
    assert st.r_extra.size == 2 * 9 + 2 * 6 and np.abs(st.r_extra).min() > 0
    for _ in range(6):
        d = rng.standard_normal(n)
        d /= np.linalg.norm(d)
        h = 1e-6
        plus = shooting._evaluate(segs, n, shooting._stepped(segs, values, h * d), False).cost
        minus = shooting._evaluate(segs, n, shooting._stepped(segs, values, -h * d), False).cost
        fd = (plus - minus) / (2 * h)
        assert fd == pytest.approx(st.gradient @ d, rel=1e-5, abs=1e-6 * np.abs(st.gradient).sum())


def test_multiple_shooting_needs_the_imu_noise_densities(gnss_problem):
    problem, plan = gnss_problem
    quiet = dataclasses.replace(problem, options=dataclasses.replace(
        problem.options, imu=dataclasses.replace(problem.options.imu, gyro_noise_density=0.0)))
    with pytest.raises(EstimationError, match='imu.gyro_noise_density'):
        seg.solve_segmented(quiet, plan)


def test_state_covariances_on_the_coarse_grid_match_the_exact_ones(gnss_problem, monkeypatch):
    problem, plan = gnss_problem
    _, coarse, _ = seg.solve_segmented(problem, plan)
    monkeypatch.setattr(seg_uncertainty, 'STATE_COVARIANCE_INTERVAL', 0.0)  # every IMU sample exactly
    _, exact, _ = seg.solve_segmented(problem, plan)
    assert coarse.states.shape == exact.states.shape == (problem.t.size, 9, 9)
    sd_coarse = np.sqrt(np.diagonal(coarse.states, axis1=1, axis2=2))
    sd_exact = np.sqrt(np.diagonal(exact.states, axis1=1, axis2=2))
    assert np.abs(sd_coarse / sd_exact - 1.0).max() < 1e-3
    assert np.array_equal(coarse.covariance, exact.covariance)
    assert np.linalg.eigvalsh(coarse.states).min() >= 0.0


def test_posterior_error_bars_are_the_inverse_of_the_normal_matrix(gnss_problem, monkeypatch):
    problem, plan = gnss_problem
    solver = dataclasses.replace(problem.options.solver, uncertainty='cramer_rao')
    posterior = dataclasses.replace(problem, options=dataclasses.replace(problem.options, solver=solver))
    _, _, st, unc = _converged(posterior, plan, monkeypatch)
    _, sandwich, _ = seg.solve_segmented(problem, plan)
    N = st.normal.toarray()
    g = np.arange(problem.layout.free.size)
    dense = np.linalg.inv(N)[np.ix_(g, g)]
    assert np.allclose(unc.covariance, dense, rtol=1e-6, atol=1e-9 * np.abs(dense).max())
    assert np.allclose(sandwich.cramer_rao, dense, rtol=1e-6, atol=1e-9 * np.abs(dense).max())
    assert np.linalg.eigvalsh(unc.states).min() >= 0.0


def _converged(problem, plan, monkeypatch):
    """The solver's own segments, stacked size and final evaluation (its defect weights are fixed at its
    first trajectory, so a fresh ``build_segments`` would weight them differently)."""
    made = []
    segments_of = seg_plan.build_segments
    monkeypatch.setattr(shooting, 'build_segments',
                        lambda *a, **k: made.append(segments_of(*a, **k)) or made[-1])
    solution, unc, _ = seg.solve_segmented(problem, plan)
    segs, n = made[-1]
    return segs, n, shooting._evaluate(segs, n, solution.segment_values, True), unc


def test_coloured_information_over_segments_equals_the_whole_record_sums(gnss_problem, monkeypatch):
    problem, plan = gnss_problem
    segs, n, st, _ = _converged(problem, plan, monkeypatch)
    # The fit here leaves white residuals (lag 0); the assembly is checked with a coloured kernel.
    lag = 3
    kernel = np.exp(-np.abs(np.arange(-2 * lag, 2 * lag + 1)) / 2.0) * coloured.lag_window(lag)
    monkeypatch.setattr(seg_uncertainty, 'component_kernel', lambda e, mask: (kernel, lag))
    white, coloured_info, lags = seg_uncertainty._coloured_measurement_information(segs, st)
    ref_white, ref_coloured = np.zeros((n, n)), np.zeros((n, n))
    assert len(lags) == 6
    for k, j, _ in lags:
        parts = [seg_uncertainty._component_rows(ev.terms[k], j) for ev in st.evaluations]
        rows = np.zeros((sum(p[1].shape[0] for p in parts), n))  # every row over the stacked coordinates
        start = 0
        for s_, (_, r, _) in zip(segs, parts):
            rows[start:start + r.shape[0], s_.cols[s_.problem.layout.free]] = r
            start += r.shape[0]
        assert 2 * lag < min(p[1].shape[0] for p in parts)  # pairs reach the next segment at most
        ref_white += rows.T @ rows
        ref_coloured += seg_uncertainty.correlated_gram(rows, kernel)
    scale = np.abs(ref_coloured).max()
    assert np.allclose(white.toarray(), ref_white, atol=1e-10 * scale)
    assert np.allclose(coloured_info.toarray(), ref_coloured, atol=1e-10 * scale)


def test_one_segment_coloured_error_bars_are_the_single_trajectory_ones(monkeypatch):
    flight = simulate('gnss_ahrs', 2, duration=20.0)
    settings = config.load_settings('gnss_ahrs', ['solver.uncertainty=process_noise_coloured'])
    problem = build_problem(flight.record, settings.estimator)
    plan = seg.plan_segments(problem.t, settings.estimator, problem.t_shift)
    assert plan.count == 1
    segs, n, st, unc = _converged(problem, plan, monkeypatch)
    single = estimator_uncertainty(problem, evaluate(problem, st.values[0]))
    for name in ('coloured', 'covariance', 'cramer_rao'):
        ref = getattr(single, name)
        assert np.allclose(getattr(unc, name), ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max()), name
    assert unc.coloured_lags == single.coloured_lags


def test_a_segment_flying_against_its_track_is_started_again_from_its_data(gnss_problem, monkeypatch, caplog):
    """Issue 13: segments flying backwards along their own GNSS track. When the check finds one after
    the fit, that segment starts again from its own data and the fit is run again; the retry is kept
    only if it fits better and no segment opposes its track any more."""
    problem, plan = gnss_problem
    real_check = shooting._against_track
    calls = []

    def first_one_is_stuck(segs, st):
        calls.append(real_check(segs, st))
        return [1] if len(calls) == 1 else calls[-1]

    monkeypatch.setattr(shooting, '_against_track', first_one_is_stuck)
    started = []
    real_initial = shooting.initial_values
    monkeypatch.setattr(shooting, 'initial_values', lambda p: started.append(p) or real_initial(p))
    with caplog.at_level('WARNING'):
        solution, _, _ = seg.solve_segmented(problem, plan)
    assert solution.converged and calls[0] == []  # really it did not: the restart cannot fit better
    assert 'segments 1 fly against their own position track' in caplog.text
    assert 'the restarted segments did not fit better; the first estimate stands' in caplog.text
    assert any(p.t_origin == problem.t_origin + problem.t[plan.start[1]] for p in started)


def test_against_track_names_the_segment_that_opposes_its_positions(gnss_problem):
    problem, plan = gnss_problem
    solution, _, _ = seg.solve_segmented(problem, plan)
    segs, n = seg_plan.build_segments(problem, plan, shared_bias=False)
    st = shooting._evaluate(segs, n, solution.segment_values, False)
    assert shooting._against_track(segs, st) == []
    st.evaluations[1].traj.v[:, :2] *= -1.0
    assert shooting._against_track(segs, st) == [1]
