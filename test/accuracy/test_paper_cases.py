"""The paper's two worked cases and the modern GNSS + AHRS flight, simulated and estimated with the
shipped configs; every tolerance is a multiple of the estimator's own standard error or of the
simulated sensor noise."""

import numpy as np
from scipy.spatial.transform import Rotation

from flight_state_estimator.core.frames import wrap_angle

BIAS_PREFIXES = ('accel_bias', 'gyro_bias', 'pose_')


def z_scores(flight, est, prefixes=BIAS_PREFIXES):
    values, se = est.parameter_values(), est.standard_errors()
    out = {}
    for name, value in values.items():
        if name.startswith(prefixes) and se[name] > 0:
            err = value - flight.truth.parameters[name]
            out[name] = err / se[name]
    return out


def test_xv5_has_the_papers_17_parameters(xv5):
    _, est = xv5
    names = est.problem.layout.free_names
    assert len(names) == 17
    assert {'pose_roll_bias', 'pose_pitch_bias'} <= set(names) and 'pose_yaw_bias' not in names


def test_xv5_biases_within_three_standard_errors(xv5):
    flight, est = xv5
    z = z_scores(*xv5)
    assert len(z) == 8
    assert all(abs(v) < 3.0 for v in z.values()), z


def test_xv5_position_residuals_at_the_radar_noise_level(xv5):
    flight, est = xv5
    stats = est.residual_statistics()
    for label in ('pose.x', 'pose.y', 'pose.z'):
        sigma = stats[label]['sigma']
        n = stats[label]['samples']
        # rms of n Gaussian residuals has a relative spread of 1/sqrt(2n); 17 parameters remove a little.
        assert abs(stats[label]['rms'] / sigma - 1.0) < 0.05 + 4.0 / np.sqrt(2 * n), (label, stats[label])


def test_xv5_heading_recovered_although_unmeasured(xv5):
    flight, est = xv5
    odo = est.outputs().odometry
    yaw = Rotation.from_quat(odo.orientation).as_euler('ZYX')[:, 0]
    yaw_true = Rotation.from_quat(flight.truth.orientation).as_euler('ZYX')[:, 0]
    rms = np.sqrt(np.mean(wrap_angle(yaw - yaw_true) ** 2))
    yaw_se = est.standard_errors()['yaw0']
    assert rms < np.radians(1.0)
    assert rms < 3.0 * yaw_se + np.radians(0.05)


def test_xv5_smoothed_states_within_their_reported_covariance(xv5):
    flight, est = xv5
    odo = est.outputs().odometry
    err = odo.position - flight.truth.position
    sd = np.sqrt(np.diagonal(odo.pose_covariance, axis1=1, axis2=2))[:, :3]
    assert np.sqrt(np.mean((err / sd) ** 2)) < 3.0
    assert np.sqrt(np.mean(err**2)) < 0.6  # well inside the radar scatter


def test_wake_vortex_has_the_papers_15_parameters(wake):
    _, est = wake
    names = est.problem.layout.free_names
    assert len(names) == 15
    assert not {'x0', 'y0', 'z0'} & set(names)


def test_wake_vortex_velocity_recovered(wake):
    flight, est = wake
    wind = est.outputs().wind
    truth = flight.truth.wind_at_air_data
    inside = np.zeros(wind.t.size, dtype=bool)
    t_rel = wind.t - flight.record.imu.t[0]
    for start, end in flight.truth.wake_windows:
        inside |= (t_rel >= start) & (t_rel <= end)
    swirl = np.linalg.norm(truth[inside], axis=1).max()
    err = np.linalg.norm(wind.velocity[inside] - truth[inside], axis=1)
    assert swirl > 5.0
    assert np.sqrt(np.mean(err**2)) < 0.1 * swirl
    # At the level of the air-data noise (0.3 m/s per axis) plus the inertial-velocity error.
    assert np.sqrt(np.mean(err**2)) < 3.0 * np.sqrt(3) * 0.3


def test_wake_vortex_attitude_biases_within_three_standard_errors(wake):
    z = z_scores(*wake)
    assert {'pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'} <= set(z)
    assert all(abs(v) < 3.0 for v in z.values()), z


def test_wake_vortex_relative_positions_within_their_reported_covariance(wake):
    flight, est = wake
    odo = est.outputs().odometry
    rel = odo.position - odo.position[0]
    rel_true = flight.truth.position - flight.truth.position[0]
    # x0, y0, z0 are fixed, so the position covariance is that of the position relative to the start;
    # it carries the 1 deg yaw prior (about 60 m across track after 3.6 km) and the IMU random walk.
    sd = np.sqrt(np.diagonal(odo.pose_covariance, axis1=1, axis2=2))[:, :3]
    later = slice(100, None)
    assert (np.abs(rel - rel_true)[later] < 3.0 * sd[later] + 0.5).all()
    along = np.linalg.norm(rel_true[-1])
    assert along > 3000.0 and np.linalg.norm(rel[-1] - rel_true[-1]) < 0.05 * along


def test_gnss_ahrs_positions_below_the_gnss_noise_and_biases_recovered(gnss):
    flight, est = gnss
    odo = est.outputs().odometry
    err = np.sqrt(np.mean((odo.position - flight.truth.position) ** 2, axis=0))
    assert (err < np.array([1.5, 1.5, 2.5])).all(), err
    z = z_scores(flight, est)
    assert {'pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z'} <= set(z)
    assert all(abs(v) < 3.0 for v in z.values()), z
    d = Rotation.from_quat(odo.orientation).inv() * Rotation.from_quat(flight.truth.orientation)
    assert np.degrees(np.sqrt(np.mean(d.magnitude() ** 2))) < 0.3
