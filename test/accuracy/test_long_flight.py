"""Issue 5's acceptance flight: 20 minutes of a drone (100 Hz MEMS IMU whose gyro biases drift, 5 Hz
GNSS with 1.5 m noise, AHRS, 50 Hz air data in wind and turbulence), estimated with the shipped GNSS +
AHRS config (multiple shooting by default): positions below the GNSS noise, attitude below 0.2 deg
rms, and the wind recovered to the air-data noise."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate


@functools.lru_cache(maxsize=None)
def twenty_minutes(*sets: str):
    flight = simulate('long_flight', 0, duration=1200.0)
    est = estimate(flight.record, load_settings('gnss_ahrs', list(sets)).estimator)
    return flight, est, est.outputs()


@pytest.mark.parametrize('sets', [(), ('segments.bias_model=random_walk', 'imu.gyro_bias_random_walk=2e-6',
                                       'imu.accel_bias_random_walk=1e-5')])
def test_twenty_minutes_with_drifting_gyro_biases(sets):
    flight, est, out = twenty_minutes(*sets)
    truth = flight.truth
    assert est.converged and len(est.summary()['segments']) == 60
    od = out.odometry
    i = np.searchsorted(truth.t, od.t)
    assert np.allclose(truth.t[i], od.t)
    position = np.sqrt(np.mean((od.position - truth.position[i]) ** 2, axis=0))
    assert (position < 0.25 * np.array([1.5, 1.5, 2.5])).all(), position  # GNSS noise 1.5, 1.5, 2.5 m
    rot = Rotation.from_quat(od.orientation).inv() * Rotation.from_quat(truth.orientation[i])
    assert np.degrees(np.sqrt(np.mean(rot.magnitude() ** 2))) < 0.2
    j = np.searchsorted(truth.wind_t, out.wind.t)
    error = out.wind.velocity - truth.wind_at_air_data[j]
    air_sigma = 0.3  # m/s per axis, the simulated air-data noise
    assert (np.sqrt(np.mean(error ** 2, axis=0)) < 1.1 * air_sigma).all()
    assert (np.abs(error.mean(axis=0)) < 0.05).all()  # the 5 m/s mean wind itself to a few cm/s
