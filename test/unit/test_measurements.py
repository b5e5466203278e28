"""Residual Jacobians of every measurement model and of the priors against central differences of the
residuals, through the whole evaluate() chain (kinematics, interpolation, parameter coordinates)."""

import numpy as np
import pytest

from flight_state_estimator.core import kinematics as K
from flight_state_estimator.core.estimator import evaluate
from flight_state_estimator.core.frames import (
    ENU_FROM_NED,
    FLU_FROM_FRD,
    R_from_euler,
    exp_so3,
    ros_quaternion_from_R_nb,
)
from flight_state_estimator.core.options import AirDataOptions, EstimatorOptions, ImuOptions, PoseOptions
from flight_state_estimator.core.problem import build_problem, initial_values
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries

G = 9.80665


def synthetic_record(pitch=0.1, seed=0, n=300):
    rng = np.random.default_rng(seed)
    t = 1.7e9 + np.arange(n) / 100.0
    s = np.linspace(0, 1, n)[:, None]
    gyro = 0.2 * np.sin(2 * np.pi * s * np.array([1.3, 0.7, 0.4]))
    accel = np.array([0.5, 0.1, -G]) + np.cos(2 * np.pi * s * np.array([0.5, 1.1, 0.9]))
    traj = K.propagate(t - t[0], gyro, accel, p0=np.array([5.0, 3.0, -60.0]), u0=np.array([20.0, 0.5, 1.0]),
                       R0=R_from_euler(pitch, 0.2, 0.5), accel_bias=np.zeros(3), gyro_bias=np.zeros(3),
                       gravity=G, sensitivities=False)
    tp = t[3::7] + 0.0013
    st = K.states_at(traj, tp - t[0])
    Rm = st.R @ exp_so3(np.array([0.01, -0.02, 0.015]))
    position = st.p @ ENU_FROM_NED.T + rng.normal(0, 0.5, (tp.size, 3))
    pose = PoseSeries(tp, position, ros_quaternion_from_R_nb(Rm))
    ta = t[1::4] + 0.0007
    sa = K.states_at(traj, ta - t[0])
    va = np.einsum('mji,mj->mi', sa.R, sa.v) @ FLU_FROM_FRD.T + rng.normal(0, 0.3, (ta.size, 3))
    imu = ImuSeries(t, gyro @ FLU_FROM_FRD.T, accel @ FLU_FROM_FRD.T)
    return FlightRecord(imu=imu, pose=pose, air_data=AirDataSeries(ta, va))


def options(model, prior=None):
    return EstimatorOptions(
        imu=ImuOptions(),
        pose=PoseOptions(position_sigma=(0.5, 0.6, 0.7), estimate_position_bias=(True, False, True),
                         attitude_sigma=(0.01, 0.012, 0.02), attitude_model=model),
        air_data=AirDataOptions(sigma=(0.3, 0.3, 0.4), estimate_bias=(True, True, True)),
        prior=prior or {},
    )


@pytest.mark.parametrize('model,pitch', [('euler', 0.1), ('misalignment', 0.1), ('misalignment', 1.5)])
def test_evaluate_jacobian_matches_central_differences(model, pitch):
    prior = {'yaw0': (0.3, 0.1), 'gyro_bias_x': (0.0, 0.01), 'x0': (1.0, 2.0)}
    problem = build_problem(synthetic_record(pitch), options(model, prior))
    values = initial_values(problem)
    values.pose_attitude_bias[:] = [0.004, -0.003, 0.006]
    values.accel_bias[:] = [0.02, -0.01, 0.03]
    ev = evaluate(problem, values)
    free = problem.layout.free
    for c in range(free.size):
        h = 1e-6
        e = np.zeros(free.size)
        e[c] = h
        rp = evaluate(problem, problem.layout.stepped(values, e), jacobian=False).r
        rm = evaluate(problem, problem.layout.stepped(values, -e), jacobian=False).r
        fd = (rp - rm) / (2 * h)
        scale = np.abs(fd).max()
        assert np.abs(fd - ev.J[:, c]).max() <= 1e-6 * scale + 1e-9, problem.layout.free_names[c]


def test_parameter_count_and_names_follow_the_config():
    problem = build_problem(synthetic_record(), options('euler'))
    names = problem.layout.free_names
    assert names[:9] == ['x0', 'y0', 'z0', 'vx0', 'vy0', 'vz0', 'roll0', 'pitch0', 'yaw0']
    assert 'pose_position_bias_x' in names and 'pose_position_bias_y' not in names
    assert {'pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'} <= set(names)
    assert len(names) == 15 + 2 + 3 + 3
