"""The fit-quality gate on simulated flights: the right configs pass, and each sabotage of issue 13 (a sigma
10x too small, an unmodelled 0.3-s delay, the wrong attitude model, an FRD IMU read as FLU) fails it with
its cause named; the automatic segmenting refines where one trajectory cannot follow the IMU drift; IMU
noise densities left at 0 come out of the data."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate


@functools.lru_cache(maxsize=None)
def flight(scenario: str, duration: float | None = None):
    return simulate(scenario, 0, duration=duration)


def run(scenario: str, *sets: str, record=None, config: str | None = None):
    options = load_settings(config or scenario, list(sets)).estimator
    return estimate(record or flight(scenario).record, options)


@pytest.mark.parametrize('scenario', ['xv5_transition', 'gnss_ahrs'])
def test_the_right_config_passes(scenario):
    est = run(scenario)
    assert est.status == 'converged', est.message
    quality = est.summary()['fit_quality']
    assert quality['passed'] and quality['components']


@pytest.mark.parametrize('scenario', ['xv5_transition', 'gnss_ahrs'])
def test_a_sigma_ten_times_too_small_is_named(scenario):
    sigma = load_settings(scenario).estimator.pose.position_sigma
    est = run(scenario, f'pose.position_sigma=[{",".join(str(s / 10) for s in sigma)}]')
    worst = est.fit_quality().worst
    assert est.status == 'poor_fit' and worst.name == 'scale' and worst.value > 5
    assert 'pose.position_sigma' in worst.remedy


@pytest.mark.parametrize('scenario', ['xv5_transition', 'gnss_ahrs'])
def test_an_unmodelled_pose_delay_is_named_with_its_size(scenario):
    record = flight(scenario).record
    late = dataclasses.replace(record, pose=dataclasses.replace(record.pose, t=record.pose.t + 0.3))
    est = run(scenario, record=late)
    worst = est.fit_quality().worst
    assert est.status == 'poor_fit' and worst.name == 'delay'
    assert worst.value == pytest.approx(0.3, abs=0.05) and 'pose.estimate_delay: true' in worst.remedy


@pytest.mark.parametrize('scenario, model', [('xv5_transition', 'misalignment'), ('gnss_ahrs', 'euler')])
def test_the_wrong_attitude_model_is_named(scenario, model):
    est = run(scenario, f'pose.attitude_model={model}')
    worst = est.fit_quality().worst
    assert est.status == 'poor_fit' and worst.name == 'attitude_model'
    assert 'pose.attitude_model' in worst.remedy


def test_an_frd_imu_read_as_flu_is_named_as_a_frame_error():
    record = flight('xv5_transition').record
    imu = record.imu
    frd = dataclasses.replace(imu, angular_velocity=imu.angular_velocity * [1, -1, -1],
                              linear_acceleration=imu.linear_acceleration * [1, -1, -1])
    est = run('xv5_transition', record=dataclasses.replace(record, imu=frd))
    worst = est.fit_quality().worst
    assert est.status in ('poor_fit', 'not_converged') and worst.name == 'imu_biases'
    assert 'FRD' in worst.remedy


def test_one_trajectory_that_cannot_follow_a_noisy_imu_goes_to_segments():
    """80 s of the drone with a 10x noisier gyro (3e-3 rad/s/sqrt(Hz), a cheap vibrating MEMS) and its
    noise densities left to the data: one trajectory (the paper's method, the default below 90 s) leaves
    wandering residuals; the estimate refines to segments, from the coarser one, until the gate passes,
    and the defects give the gyro's noise."""
    record = flight('gnss_ahrs', 80.0).record
    rng = np.random.default_rng(11)
    rate = 1.0 / np.median(np.diff(record.imu.t))
    density = 3e-3
    gyro = record.imu.angular_velocity
    noisy = gyro + rng.normal(0.0, density * np.sqrt(rate), gyro.shape)
    record = dataclasses.replace(record, imu=dataclasses.replace(record.imu, angular_velocity=noisy))
    est = run('gnss_ahrs', 'imu.accel_noise_density=0.0', 'imu.gyro_noise_density=0.0', record=record)
    assert est.status == 'converged', est.message
    noise = est.summary()['imu_noise']
    assert noise['segments'] > 1 and noise['gyro_noise_from'] == 'continuity defects'
    # The defects' own estimate: 3 links of 20-s segments hold 9 rotation defects, so its square scatters
    # like chi-square(9) / 9: within [0.19, 2.6] 99 % of the time (sqrt: 0.44 to 1.6); the density used
    # is at most the samples' (second differences, which read this white noise exactly).
    truth = np.hypot(density, 3e-4)
    assert 0.44 < noise['gyro_noise_density_from_defects'] / truth < 1.6
    assert noise['gyro_noise_density'] <= truth * 1.05
    one = run('gnss_ahrs', 'imu.accel_noise_density=0.0', 'imu.gyro_noise_density=0.0', 'segments.length=100',
              record=record)
    assert one.status == 'poor_fit' and one.fit_quality().drift


def test_imu_noise_left_to_the_data_matches_the_datasheet_estimate():
    """5 minutes of the long-flight drone: the densities from the data give the accuracy and the error
    bars of the shipped (true) ones."""
    record = flight('long_flight', 300.0).record
    truth = flight('long_flight', 300.0).truth
    given = run('long_flight', config='gnss_ahrs', record=record)
    left = run('long_flight', 'imu.accel_noise_density=0.0', 'imu.gyro_noise_density=0.0', config='gnss_ahrs',
               record=record)
    assert left.status == 'converged', left.message
    noise = left.summary()['imu_noise']
    assert noise['gyro_noise_density'] == pytest.approx(truth.noise['gyro_noise_density'], rel=0.2)

    def position_error(est):
        od = est.outputs().odometry
        i = np.searchsorted(truth.t, od.t)
        return np.sqrt(np.mean((od.position - truth.position[i]) ** 2, axis=0))

    assert (position_error(left) < 1.2 * position_error(given) + 0.02).all()
    se_given = given.standard_errors()
    se_left = left.standard_errors()
    for name in ('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z', 'yaw0'):
        assert se_left[name] == pytest.approx(se_given[name], rel=0.3)
