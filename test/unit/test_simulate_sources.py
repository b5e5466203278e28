"""The multi_source simulation: every source stream is the truth seen through its documented model,
plus its bias and noise (checked independently of the estimator's models, with scipy / pymap3d)."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from scipy.spatial.transform import Rotation, Slerp

from flight_state_estimator.core.atmosphere import pressure_altitude
from flight_state_estimator.sim import flight as sim
from flight_state_estimator.sim.sensors import (
    MULTI_SOURCE_ORIGIN,
    MULTI_SOURCE_ORIGIN_ALTITUDE,
    MULTI_SOURCE_QNH,
)
from flight_state_estimator.sim.truth import SimulatedFlight, Truth, load_truth, save_truth


@pytest.fixture(scope='module')
def flight() -> SimulatedFlight:
    return sim.simulate('multi_source', seed=0)


def truth_at(truth: Truth, t: np.ndarray, lever_flu=(0.0, 0.0, 0.0)) -> np.ndarray:
    """ENU position of a body point (FLU lever arm) at times t, from the truth at the IMU samples."""
    tau, tau_s = t - truth.t[0], truth.t - truth.t[0]
    position = np.column_stack([np.interp(tau, tau_s, truth.position[:, i]) for i in range(3)])
    rotation = Slerp(tau_s, Rotation.from_quat(truth.orientation))(tau)
    return position + rotation.apply(np.asarray(lever_flu))


def residual_check(residual: np.ndarray, bias: float, sigma: float) -> None:
    n = residual.size
    assert residual.mean() == pytest.approx(bias, abs=4 * sigma / math.sqrt(n))
    assert residual.std() == pytest.approx(sigma, rel=0.12)


def test_streams_and_no_pose(flight):
    rec = flight.record
    assert rec.pose is None and rec.imu.orientation is not None
    assert [s.name for s in rec.sources] == ['radar_a', 'radar_b', 'baro', 'radalt', 'gnss']
    assert [s.kind for s in rec.sources] == ['radar', 'radar', 'baro', 'altitude', 'navsatfix']
    assert rec.imu.t[-1] - rec.imu.t[0] == pytest.approx(90.0)


def test_radar_is_range_azimuth_elevation_about_its_site(flight):
    truth = flight.truth
    for name, site in (('radar_a', (-1200.0, -900.0, 15.0)), ('radar_b', (1500.0, 600.0, 40.0))):
        s = flight.record.source_named(name)
        d = truth_at(truth, s.t) - np.array(site)
        expected = {
            'range': np.linalg.norm(d, axis=1),
            'azimuth': np.arctan2(d[:, 0], d[:, 1]),  # from north
            'elevation': np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])),
        }
        sigma = dict(
            zip(
                ('range', 'azimuth', 'elevation'),
                (truth.noise[f'{name}_sigma_{c}'] for c in ('range', 'azimuth', 'elevation')),
            )
        )
        assert ((s.data['azimuth'] >= 0) & (s.data['azimuth'] < 2 * np.pi)).all()
        for c in ('range', 'azimuth', 'elevation'):
            residual = s.data[c] - expected[c]
            if c == 'azimuth':
                residual = (residual + np.pi) % (2 * np.pi) - np.pi
            residual_check(residual, truth.parameters[f'{name}_{c}_bias'], sigma[c])
    assert truth.parameters['radar_a_range_bias'] > 4.0 and truth.parameters['radar_b_range_bias'] < -3.0


def test_baro_is_static_pressure_of_the_qnh_altitude(flight):
    s, truth = flight.record.source_named('baro'), flight.truth
    altitude = pressure_altitude(s.data['fluid_pressure'], MULTI_SOURCE_QNH)
    residual = altitude - (truth_at(truth, s.t)[:, 2] + MULTI_SOURCE_ORIGIN_ALTITUDE)
    residual_check(residual, truth.parameters['baro_altitude_bias'], truth.noise['baro_sigma_altitude'])
    assert 90_000 < s.data['fluid_pressure'].min() < s.data['fluid_pressure'].max() < 100_000


def test_radio_altimeter_is_the_antenna_height(flight):
    s, truth = flight.record.source_named('radalt'), flight.truth
    residual = s.data['range'] - truth_at(truth, s.t, (0.2, 0.0, -0.4))[:, 2]
    residual_check(residual, truth.parameters['radalt_height_bias'], truth.noise['radalt_sigma_height'])


def test_gnss_is_the_antenna_in_wgs84_about_the_map_origin(flight):
    s, truth = flight.record.source_named('gnss'), flight.truth
    e, n, u = pymap3d.geodetic2enu(
        s.data['latitude'], s.data['longitude'], s.data['altitude'], *MULTI_SOURCE_ORIGIN
    )
    residual = np.column_stack([e, n, u]) - truth_at(truth, s.t, (0.3, 0.0, 0.25))
    for i, axis in enumerate('xyz'):
        residual_check(residual[:, i], 0.0, truth.noise[f'gnss_sigma_{axis}'])
    np.testing.assert_allclose(
        np.sqrt(np.diagonal(s.data['position_covariance'], axis1=1, axis2=2)[0]), [1.5, 1.5, 2.5]
    )


def test_ahrs_in_the_imu_messages_is_misaligned(flight):
    rec, truth = flight.record, flight.truth
    residual = (
        Rotation.from_quat(truth.orientation).inv() * Rotation.from_quat(rec.imu.orientation)
    ).as_rotvec()
    bias = np.array([truth.parameters[f'ahrs_misalignment_{a}'] for a in 'xyz'])
    np.testing.assert_allclose(residual.mean(axis=0), bias, atol=4 * 0.02 / math.sqrt(len(residual)))
    assert not any(k.startswith('pose_') for k in truth.parameters)


def test_truth_file_round_trip_keeps_the_source_biases(flight, tmp_path):
    truth = save_truth(tmp_path / 'bag', flight)
    assert truth.exists()
    loaded = load_truth(tmp_path / 'bag')
    assert loaded.parameters == flight.truth.parameters
    assert 'radar_b_elevation_bias' in loaded.parameters and 'gnss_position_bias_x' in loaded.parameters
