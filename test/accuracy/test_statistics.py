"""Robust weighting, estimated noise levels and coloured-residual standard errors against simulated truth.

How close two estimates of the same flight must be. When estimate b uses the data of estimate a plus
more of the same kind (the wake-vortex flight without its zero-weight window, its disturbed samples
down-weighted), both unbiased and b the more efficient, then Cov(b - a) = Cov(a) - Cov(b) <= Cov(a)
(Hausman 1978), so every (b - a) / se_a is N(0, <= 1): within 3 with 99.7 % probability per parameter.
The same bound holds for an estimate from a flight with outliers against the one without them (b - a
is then only the outliers' pull, which robust weighting must keep inside it).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate
from flight_state_estimator.sim.truth import wake_wind_error

WAKE_ROBUST = {'air_data.zero_weight_windows': (), 'solver.robust': 'tukey', 'solver.robust_window': 1.0,
               'solver.robust_scale': 'sigma'}
GNSS_OUTLIERS = {'outlier_fraction': 0.02, 'outlier_magnitude': (20.0, 50.0), 'outlier_burst': 10}


@functools.lru_cache(maxsize=None)
def cached_run(scenario: str, seed: int = 0, flight_kwargs: tuple = (), overrides: tuple = ()):
    """(flight, estimate) of a simulated flight (simulate keyword pairs) with config override pairs."""
    flight = simulate(scenario, seed, **dict(flight_kwargs))
    return flight, estimate(flight.record, load_settings(scenario, overrides=dict(overrides)).estimator)


def normalised_differences(est, ref) -> dict[str, float]:
    """(est - ref) / se_ref for every free parameter of ``ref``."""
    v, v0, se0 = est.parameter_values(), ref.parameter_values(), ref.standard_errors()
    return {n: (v[n] - v0[n]) / se0[n] for n in v0 if se0[n] > 0}


def wake_estimates():
    windowed = cached_run('wake_vortex')
    robust = cached_run('wake_vortex', overrides=tuple(WAKE_ROBUST.items()))
    plain = cached_run('wake_vortex', overrides=(('air_data.zero_weight_windows', ()),))
    return windowed, robust, plain


def test_wake_vortex_without_hand_set_windows_matches_the_windowed_estimate():
    (flight, windowed), (_, robust), (_, plain) = wake_estimates()
    assert robust.converged and not robust.problem.options.air_data.zero_weight_windows
    d_robust = normalised_differences(robust, windowed)
    d_plain = normalised_differences(plain, windowed)
    assert len(d_robust) == 15
    assert max(abs(x) for x in d_robust.values()) < 3.0, d_robust  # the bound of the module docstring
    # Down-weighting the wake moves the estimate towards the windowed one (plain: 2.3 se on vz0).
    assert sum(x * x for x in d_robust.values()) < 0.5 * sum(x * x for x in d_plain.values())
    # The swirl is recovered as well as with the hand-set window (0.54 m/s rms against 11.6 m/s peak).
    swirl, swirl_windowed = (wake_wind_error(flight, e.outputs().wind) for e in (robust, windowed))
    assert swirl < 1.15 * swirl_windowed


def test_wake_vortex_robust_weighting_rejects_the_wake_and_little_else():
    (flight, _), (_, robust), _ = wake_estimates()
    weights = robust.robust_weights()
    stats = robust.residual_statistics()
    t0 = flight.record.imu.t[0]
    for label in ('air_data.x', 'air_data.y', 'air_data.z'):
        t, factor = weights[label]['t'] - t0, weights[label]['factor']
        inside = np.zeros(t.size, dtype=bool)
        for start, end in flight.truth.wake_windows:
            inside |= (t >= start) & (t <= end)
        rejected = factor == 0.0
        assert stats[label]['rejected'] == rejected.sum() > 50
        assert rejected[~inside].mean() < 0.01, label  # outside the wake: nearly nothing rejected
    assert stats['air_data.z']['rejected'] > 150  # the vortex pair's swirl is mostly vertical here


def gnss_estimates():
    clean = cached_run('gnss_ahrs')
    plain = cached_run('gnss_ahrs', flight_kwargs=tuple(GNSS_OUTLIERS.items()))
    robust = cached_run('gnss_ahrs', flight_kwargs=tuple(GNSS_OUTLIERS.items()),
                        overrides=(('solver.robust', 'tukey'),))
    return clean, plain, robust


def test_gnss_outliers_leave_the_robust_estimate_where_the_clean_one_is():
    (_, clean), (flight, plain), (_, robust) = gnss_estimates()
    assert flight.truth.position_outliers.size == 24  # 2 % of 1200 pose samples, in 1-s bursts
    d_robust = normalised_differences(robust, clean)
    d_plain = normalised_differences(plain, clean)
    assert max(abs(x) for x in d_robust.values()) < 1.0, d_robust  # within the reported standard errors
    # Without robust weighting the outliers pull it much further (5.1 se against 0.41 se on seed 0).
    assert max(abs(x) for x in d_plain.values()) > 4.0 * max(abs(x) for x in d_robust.values())


def test_gnss_outliers_are_the_samples_rejected():
    _, (flight, _), (_, robust) = gnss_estimates()
    weights = robust.robust_weights()
    factors = np.column_stack([weights[f'pose.{a}']['factor'] for a in 'xyz'])
    outlier = np.zeros(factors.shape[0], dtype=bool)
    outlier[flight.truth.position_outliers] = True
    assert (factors[outlier].min(axis=1) == 0.0).all()  # every wild point rejected on some axis
    assert (factors[~outlier] == 0.0).any(axis=1).mean() < 0.01
    stats = robust.residual_statistics()
    assert sum(stats[f'pose.{a}']['down_weighted'] for a in 'xyz') >= outlier.sum()


XV5_WRONG_SIGMAS = {'pose.position_sigma': (1.8, 1.8, 1.8), 'pose.attitude_sigma': (0.0105, 0.0105, 0.0)}


def test_estimated_noise_recovers_the_simulated_sigmas_from_a_config_three_times_wrong():
    flight, est = cached_run('xv5_transition', overrides=tuple({**XV5_WRONG_SIGMAS,
                                                                'solver.noise': 'estimated'}.items()))
    noise = flight.truth.noise
    true_sigma = {'pose.x': noise['pose_position_sigma_y'], 'pose.y': noise['pose_position_sigma_x'],
                  'pose.z': noise['pose_position_sigma_z'], 'pose.roll': noise['pose_attitude_sigma_x'],
                  'pose.pitch': noise['pose_attitude_sigma_y']}
    stats = est.residual_statistics()
    for label, sigma in true_sigma.items():
        n = stats[label]['samples']
        # The rms of n Gaussian residuals scatters by 1/sqrt(2n) relative (2.5 % here); 3 of those.
        assert stats[label]['sigma_estimated'] == pytest.approx(sigma, rel=3.0 / np.sqrt(2 * n)), label
        assert stats[label]['sigma'] == pytest.approx(3.0 * sigma, rel=0.01)


def test_estimated_noise_makes_the_standard_errors_those_of_the_right_config():
    _, right = cached_run('xv5_transition')
    _, wrong = cached_run('xv5_transition', overrides=tuple(XV5_WRONG_SIGMAS.items()))
    _, estimated = cached_run('xv5_transition', overrides=tuple({**XV5_WRONG_SIGMAS,
                                                                 'solver.noise': 'estimated'}.items()))
    se, se_wrong, se_est = right.standard_errors(), wrong.standard_errors(), estimated.standard_errors()
    free = [n for n in se if se[n] > 0]
    assert min(se_wrong[n] / se[n] for n in free) > 2.0
    assert all(0.93 < se_est[n] / se[n] < 1.07 for n in free), {n: se_est[n] / se[n] for n in free}
    d = normalised_differences(estimated, right)
    assert max(abs(x) for x in d.values()) < 0.1  # the relative weights were right: same estimate


def test_coloured_standard_errors_are_reported_beside_the_others():
    _, xv5 = cached_run('xv5_transition')
    rows = [r for r in xv5.parameter_rows() if r.free]
    # White radar / gyro residuals: no lag kept, the coloured bound is the Cramer-Rao bound rescaled by
    # the residual rms / sigma (0.95 - 0.99 on this flight).
    assert set(xv5.summary()['coloured_lags'].values()) == {0}
    assert all(r.std_error_coloured == pytest.approx(r.std_error_cramer_rao, rel=0.07) for r in rows)
    _, gnss = cached_run('gnss_ahrs', overrides=(('segments.length', 200.0),))  # one trajectory
    lags = gnss.summary()['coloured_lags']
    assert lags['pose.x'] > 20 and lags['pose.y'] > 20  # 120 s of MEMS drift in the GNSS residuals
    se_cr, se_col = gnss.standard_errors(cramer_rao=True), gnss.standard_errors(coloured=True)
    assert se_col['x0'] > 5.0 * se_cr['x0']
    # Multiple shooting follows that drift: its residuals are white, and the coloured bound is again
    # the Cramer-Rao one (of the stacked problem) rescaled by rms / sigma.
    _, segmented = cached_run('gnss_ahrs')
    assert set(segmented.summary()['coloured_lags'].values()) == {0}
    assert len(segmented.summary()['coloured_lags']) == 6
    rows = [r for r in segmented.parameter_rows() if r.free]
    assert all(r.std_error_coloured == pytest.approx(r.std_error_cramer_rao, rel=0.1) for r in rows)
