"""Acceptance of the additional measurement sources (issue 3, the paper's "Use of Additional Measurement
Sources"): the simulated multi_source flight with two radars (different biases), a barometric and a
radio altimeter, GNSS and the IMU's own AHRS, estimated with the shipped config.

Every source bias is recovered within 3 reported standard errors, and the joint estimate is more
accurate (position error rms against the truth) than the estimate from any single position source
with the IMU and the AHRS: GNSS alone, radar A alone, radar B alone (a lone radar cannot separate its
biases from the trajectory, so they are held at zero there, as a user with one radar would have to).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.geodesy import localize
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate

SOURCE_BIAS_PREFIXES = ('radar_a_', 'radar_b_', 'baro_', 'radalt_', 'ahrs_')
POSITION_SOURCES = ('gnss', 'radar_a', 'radar_b')


@functools.lru_cache(maxsize=None)
def flight(seed: int = 0):
    return simulate('multi_source', seed)


@functools.lru_cache(maxsize=None)
def estimated(seed: int = 0, alone: str | None = None):
    """(estimate, position error rms over the flight m) with every source, or one position source alone."""
    options = load_settings('multi_source').estimator
    if alone is not None:
        kept = [
            dataclasses.replace(s, estimate_bias=(False,) * len(s.sigma))
            for s in options.sources
            if s.name == alone
        ]
        kept += [s for s in options.sources if s.kind == 'imu_orientation']
        options = dataclasses.replace(options, sources=tuple(kept))
    record, options = localize(flight(seed).record, options)
    est = estimate(record, options)
    error = est.outputs().odometry.position - flight(seed).truth.position
    return est, float(np.sqrt(np.mean(np.sum(error**2, axis=1))))


def test_every_source_bias_is_estimated():
    est, _ = estimated()
    free = set(est.problem.layout.free_names)
    expected = {f'{r}_{c}_bias' for r in ('radar_a', 'radar_b') for c in ('range', 'azimuth', 'elevation')}
    expected |= {'baro_altitude_bias', 'radalt_height_bias'} | {f'ahrs_misalignment_{a}' for a in 'xyz'}
    assert expected <= free and not any(n.startswith('gnss_') for n in free)
    assert est.converged


def test_every_source_bias_within_three_standard_errors():
    est, _ = estimated()
    truth = flight().truth.parameters
    values, se = est.parameter_values(), est.standard_errors()
    z = {n: (values[n] - truth[n]) / se[n] for n in values if n.startswith(SOURCE_BIAS_PREFIXES)}
    assert len(z) == 11 and all(se[n] > 0 for n in z)
    assert all(abs(v) < 3.0 for v in z.values()), z
    # the biases are found, not just bounded: each is many standard errors from zero
    for name in ('radar_a_range_bias', 'radar_b_azimuth_bias', 'baro_altitude_bias'):
        assert abs(values[name]) > 10 * se[name], name


def test_residuals_at_each_sources_noise_level():
    est, _ = estimated()
    stats = est.residual_statistics()
    for label in (
        'radar_a.range',
        'radar_a.azimuth',
        'radar_b.elevation',
        'baro.altitude',
        'radalt.height',
        'gnss.x',
        'gnss.z',
    ):
        s = stats[label]
        assert abs(s['rms'] / s['sigma'] - 1.0) < 0.1 + 4.0 / np.sqrt(2 * s['samples']), (label, s)


@pytest.mark.parametrize('alone', POSITION_SOURCES)
def test_joint_estimate_beats_every_single_source(alone):
    _, joint = estimated()
    single_est, single = estimated(0, alone)
    assert single_est.converged
    assert joint < single, (joint, alone, single)


def test_map_origin_in_the_summary():
    est, _ = estimated()
    assert est.summary()['map_origin'] == [47.2, 8.5, 450.0]


def test_a_source_delay_is_estimated():
    """Radar A's samples stamped 0.12 s late (processing latency): sources.radar_a.estimate_delay
    recovers the shift within 3 standard errors, and the other sources stay unbiased by it."""
    truth = 0.12
    original = flight()
    sources = tuple(dataclasses.replace(s, t=s.t + truth) if s.name == 'radar_a' else s
                    for s in original.record.sources)
    record = dataclasses.replace(original.record, sources=sources)
    options = load_settings('multi_source', ['sources.radar_a.estimate_delay=true']).estimator
    record, options = localize(record, options)
    est = estimate(record, options)
    assert est.converged and 'radar_a_delay' in est.problem.layout.free_names
    values, se = est.parameter_values(), est.standard_errors()
    assert abs(values['radar_a_delay'] - truth) < 3.0 * se['radar_a_delay'], (values['radar_a_delay'], se)
    assert se['radar_a_delay'] < 0.05
    for name in ('radar_b_range_bias', 'baro_altitude_bias'):
        assert abs(values[name] - original.truth.parameters[name]) < 3.0 * se[name], name
