"""The fit-quality gate's statistics on synthetic residuals whose truth is known."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flight_state_estimator.core import fit_quality as fq
from flight_state_estimator.core import remedies
from flight_state_estimator.core.measurements import PositionMeasurement

RNG = np.random.default_rng(7)


def position_source(r: np.ndarray, sigma: float = 1.0, t: np.ndarray | None = None,
                    **extra) -> fq.SourceResiduals:
    """A 3-component position source named gnss with residuals r (M, 3) in sigma units of ``sigma``."""
    n = r.shape[0]
    t = np.arange(n) * 0.2 if t is None else t
    m = PositionMeasurement(t, np.zeros((n, 3)), np.full((n, 3), sigma ** -2), ('gnss.y', 'gnss.x', 'gnss.z'),
                            '/gnss', np.full(3, sigma), (), (1.0, 1.0, -1.0), 'gnss')
    return fq.SourceResiduals(m, r, np.full((n, 3), sigma), np.ones((n, 3)), t, **extra)


def assess(*sources, traj=None, public=None, **kw) -> fq.FitQuality:
    return fq.assess(list(sources), traj, public or {}, **kw)


def test_scale_p_values_follow_the_chi_square_band():
    high, low = fq.scale_p_values(1.0, 1000)
    assert high > 0.5 and low > 0.5
    assert fq.scale_p_values(4.0, 1000)[0] < 1e-10  # rms 2 sigma: beyond the 1.5 band
    assert fq.scale_p_values(0.2, 1000)[1] < 1e-10  # rms 0.45 sigma: below 1 / 1.5
    assert fq.scale_p_values(2.6, 20)[0] > 0.01  # 20 samples cannot tell 1.6 sigma from 1.5


def test_white_residuals_of_the_assumed_size_pass():
    quality = assess(position_source(RNG.normal(0.0, 1.0, (600, 3))))
    assert quality.passed, quality.message()
    stats = quality.components['gnss.x']
    assert stats['rms_sigma'] == pytest.approx(1.0, abs=0.1) and stats['whiteness'] > 0.5
    json.dumps(quality.as_dict(), allow_nan=False)


def test_residuals_ten_times_the_sigma_fail_naming_the_sigma_key():
    quality = assess(position_source(RNG.normal(0.0, 10.0, (600, 3))))
    assert not quality.passed and quality.worst.name == 'scale'
    assert 'sources.gnss.sigma' in quality.worst.remedy and 'solver.noise: estimated' in quality.worst.remedy
    assert quality.as_dict()['fixes'][0] == {'solver.noise': 'estimated'}


def test_the_leverage_the_fit_absorbed_is_expected():
    """Residuals of variance 1 - h are right when the rows have leverage h."""
    r = RNG.normal(0.0, np.sqrt(1.0 - 0.8), (600, 3))
    assert not assess(position_source(r)).passed  # 0.45 sigma looks too small without the leverage ...
    assert assess(position_source(r, leverage=np.full((600, 3), 0.8))).passed  # ... and is right with it


def test_slowly_wandering_residuals_are_a_drift_cause():
    t = np.arange(1200) * 0.2
    wander = 4.0 * np.sin(2 * np.pi * t / 60.0)[:, None] + RNG.normal(0.0, 1.0, (1200, 3))
    quality = assess(position_source(wander, t=t))
    assert not quality.passed and quality.drift
    assert 'wander' in quality.worst.cause and 'segments.length' in quality.worst.remedy
    assert quality.worst.fix['segments.bias_model'] == 'random_walk'


def test_an_unmodelled_delay_is_found_with_its_size():
    t = np.arange(1500) * 0.2
    velocity = np.column_stack([3 * np.sin(t / 3.0), 2 * np.cos(t / 2.0), 0.5 * np.sin(t)])
    # A source 0.3 s late measures p(t - 0.3) = p(t) - 0.3 v: residual -0.3 v. Its delay column
    # d eps / d tau = -H dx/dt is +v for a position (H = -I).
    r = -0.3 * velocity + RNG.normal(0.0, 0.5, (1500, 3))
    quality = assess(position_source(r, sigma=0.5, t=t, delay_column=velocity))
    assert not quality.passed and quality.worst.name == 'delay'
    assert quality.worst.value == pytest.approx(0.3, abs=0.03)
    assert 'sources.gnss.estimate_delay: true' in quality.worst.remedy
    assert quality.fixes[0] == {'sources.gnss.estimate_delay': True}


def test_a_delay_regressor_that_only_drifts_is_no_delay():
    """A slow drift correlates with any slow quantity: the diagnostics look beyond a quadratic trend."""
    t = np.arange(1500) * 0.2
    slow = np.column_stack([t, t, t]) / t[-1]
    r = 0.8 * np.column_stack([(t / t[-1]) ** 2] * 3) + RNG.normal(0.0, 1.0, (1500, 3))
    tests = []
    fq._delay_test(position_source(r, t=t, delay_column=slow), tests)
    assert tests[0].p_value > 1e-3


def test_a_mean_offset_is_a_bias_cause():
    r = RNG.normal(0.0, 1.0, (2000, 3)) + [0.0, 0.5, 0.0]
    quality = assess(position_source(r))
    failed = {(t.name, t.subject) for t in quality.failed}
    assert ('bias', 'gnss.x') in failed and 'estimate_bias' in quality.worst.remedy
    # the ENU x component, whatever the internal column (north-east-down: gnss.x is column 1)
    bias = next(t for t in quality.failed if t.name == 'bias')
    assert bias.fix == {'sources.gnss.estimate_bias': [True, False, False]}


def test_defects_beyond_their_noise_fail_and_of_their_size_pass():
    d = RNG.normal(0.0, 1.0, (60, 9))
    assert assess(position_source(RNG.normal(0.0, 1.0, (300, 3))), defects=d).passed
    quality = assess(position_source(RNG.normal(0.0, 1.0, (300, 3))), defects=3.0 * d)
    failed = {t.subject: t for t in quality.failed}
    assert not quality.passed and {'defects.rotation', 'defects.velocity'} <= set(failed)
    assert 'imu.gyro_noise_density' in failed['defects.rotation'].remedy
    assert failed['defects.rotation'].fix == remedies.WALK_FIX  # then the density from the data
    assert failed['defects.rotation'].fallback == {'imu.gyro_noise_density': 0.0}
    # defects beyond the IMU noise: shorter segments may follow the drift, unless the residuals are white
    # and uniformly too large (the sigma is too small, which inflates the defects as well)
    assert quality.drift
    assert not assess(position_source(RNG.normal(0.0, 5.0, (300, 3))), defects=3.0 * d).drift
    # with the leverages the fit absorbed, smaller defects are expected
    h = np.full((60, 9), 0.6)
    assert assess(position_source(RNG.normal(0.0, 1.0, (300, 3))), defects=np.sqrt(0.4) * d,
                  defect_leverages=h).passed


def test_implausible_imu_biases_name_the_frame():
    quality = assess(position_source(RNG.normal(0.0, 1.0, (300, 3))), public={'accel_bias_z': 19.6})
    assert not quality.passed and quality.worst.name == 'imu_biases'
    assert 'FLU' in quality.worst.remedy and 'FRD' in quality.worst.remedy
    assert quality.fixes == []  # a frame is the user's to check: no setting can say which it is


def test_defects_that_need_more_imu_noise_than_the_samples_show_fail():
    fitted = {'gyro': (0.055 ** 2, 1e-5, 0.0042 ** 2), 'accel': (0.0021 ** 2, 1e-6, 0.0020 ** 2)}
    quality = assess(position_source(RNG.normal(0.0, 1.0, (300, 3))), imu_noise=fitted)
    assert not quality.passed and quality.worst.subject == 'gyro' and quality.drift
    assert quality.worst.value == pytest.approx(0.055 / 0.0042)
    assert [t.subject for t in quality.failed] == ['gyro']


def test_estimated_noise_does_not_hide_residuals_far_above_the_configured_sigma():
    r = RNG.normal(0.0, 6.0, (600, 3))
    src = position_source(r, sigma=6.0)
    src.sigma_config = np.full((600, 3), 2.0)  # configured 2 m, estimated 6 m
    quality = assess(src)
    assert not quality.passed and 'times the configured sigma' in quality.worst.cause
    src.sigma_config = np.full((600, 3), 20.0)  # better than configured: no fault
    assert assess(src).passed


def test_the_cause_named_is_the_most_specific_failing_test():
    order = {name: i for i, name in enumerate(fq.CAUSE_ORDER)}
    tests = [fq.Test('scale', 'a', 3.0, 1e-30), fq.Test('delay', 'b', 0.2, 1e-5),
             fq.Test('bias', 'c', 1.0, 1e-9)]
    quality = fq.FitQuality(False, tests, threshold=1e-3)
    assert [t.name for t in quality.failed] == sorted(['scale', 'delay', 'bias'], key=order.get)
    gross = fq.Test('imu_biases', 'imu', 5.0, 0.0)
    absurd_delay = fq.Test('delay', 'b', 1.6, 1e-9)
    quality = fq.FitQuality(False, [absurd_delay, gross, fq.Test('bias', 'c', 1.0, 1e-12)], threshold=1e-3)
    assert quality.worst is gross and quality.failed[-1] is absurd_delay


def test_detrended_removes_a_quadratic_per_piece():
    t = np.linspace(0.0, 30.0, 301)
    y = np.where(t < 10, 1 + 2 * t, 5 - t + 0.1 * t ** 2)
    out = fq.detrended(t, y[:, None], np.ones(t.size, dtype=bool), piece=10.0)
    assert np.abs(out).max() < 1e-9


def test_the_first_fix_is_the_first_that_changes_the_settings():
    walk, density = remedies.WALK_FIX, {'imu.gyro_noise_density': 0.0}
    fixes = [{'sources.gnss.estimate_delay': True}, walk, density]
    settings = {'sources.gnss.estimate_delay': False, 'segments.bias_model': 'auto',
                'imu.gyro_noise_density': 0.002, 'imu.accel_bias_random_walk': 0.0,
                'imu.gyro_bias_random_walk': 3e-5}
    assert remedies.first_fix(fixes, settings.get) == fixes[0]
    settings['sources.gnss.estimate_delay'] = True
    # a walk density that is given stays; the one that is not comes from the MEMS class
    assert remedies.first_fix(fixes, settings.get) == {'segments.bias_model': 'random_walk',
                                                'imu.accel_bias_random_walk': 1e-3,
                                                'imu.gyro_bias_random_walk': 3e-5}
    settings.update(remedies.first_fix(fixes, settings.get))
    assert remedies.first_fix(fixes, settings.get) == density
    settings.update(density)
    assert remedies.first_fix(fixes, settings.get) == {}
    # a bias flag turns its component on beside those configured (tuples as the options hold them)
    flags = {'sources.gnss.estimate_bias': (False, False, True)}
    assert remedies.first_fix([{'sources.gnss.estimate_bias': [True, False, False]}], flags.get) == {
        'sources.gnss.estimate_bias': [True, False, True]}
    assert remedies.first_fix([{'sources.gnss.estimate_bias': [False, False, True]}], flags.get) == {}

