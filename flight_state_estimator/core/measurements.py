"""Measurement models: residuals eps = s' - s - s_b (paper Eq. 16) and their Jacobians.

Each source is converted once from ROS frames into the paper's axes (``from_record``), with a weight
W = 1/sigma^2 per sample and component (zero where the component is not measured, or inside a
zero-weight time window). Residuals are formed at each measurement's own time from states
interpolated between IMU samples (``kinematics.states_at``).

For every model ``residuals`` returns the residual (M, d), its Jacobian with respect to the states at
the measurement time, H (M, d, 9) over (attitude as nav rotation vector, v_n, p_n), and with respect
to the source's own parameters theta (its blocks, concatenated), Hb (M, d, k). Chaining H with the
state sensitivities gives the paper's influence functions (with the opposite sign: A = -d(eps)/d(gamma)).

Models:
* position: p' = p + b (NED);
* attitude ``euler`` (vertical gyro): (theta, phi, psi)' = euler(R) + b, psi wrapped;
* attitude ``misalignment`` (AHRS): R' = R Exp(b) (b: body FRD rotation vector), eps = Log(Exp(-b) R^T R');
* air data: u' = R^T v_n + b (body FRD), the paper's use of air data as velocity measurements.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .frames import (
    ENU_FROM_NED,
    FLU_FROM_FRD,
    R_nb_from_ros_quaternion,
    euler_from_R,
    euler_rate_matrix,
    exp_so3,
    log_so3,
    right_jacobian,
    right_jacobian_inv,
    skew,
    wrap_angle,
)
from .kinematics import StatesAt
from .parameters import FRD_AS_FLU, NED_AS_ENU, ParameterBlock, vector_block

__all__ = [
    'AirDataMeasurement',
    'EulerMeasurement',
    'Measurement',
    'MisalignmentMeasurement',
    'PositionMeasurement',
    'air_data_measurement',
    'attitude_measurement',
    'position_measurement',
    'weights_from_sigma',
]

PHI, VEL, POS = slice(0, 3), slice(3, 6), slice(6, 9)
MAX_EULER_PITCH = np.deg2rad(85.0)  # the Euler model is singular at +/-90 deg pitch


@dataclass
class Measurement:
    """One measured quantity of a source (d components per sample), in internal axes.

    A subclass per kind implements ``model``. name: the source's name (messages, parameter names);
    t (M,) s from the window start; value (M, d), or (M, 3, 3) for attitudes (R_nb measured);
    weight (M, d) = 1/sigma^2 or 0; labels (d,): public component names; public_signs (d,): sign of the
    public (ROS) component against the internal one; sigma (d,): the configured noise per component
    (0 = not measured), in m, rad, m/s or Pa; blocks: the source's own parameter blocks, in the order
    their coordinates are concatenated into ``theta``.
    """

    kind: ClassVar[str] = ''
    #: The fields with one entry per sample (a segment's slice cuts these and only these).
    per_sample: ClassVar[tuple[str, ...]] = ('t', 'value', 'weight')
    t: np.ndarray
    value: np.ndarray
    weight: np.ndarray
    labels: tuple[str, ...]
    topic: str = ''
    sigma: np.ndarray | None = None
    blocks: tuple[ParameterBlock, ...] = ()
    public_signs: tuple[float, ...] = ()
    name: str = ''

    @property
    def block_keys(self) -> tuple[str, ...]:
        return tuple(b.key for b in self.blocks)

    def residuals(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """eps (M, d) = measured - predicted, H (M, d, 9) = d eps / d(phi, v_n, p_n) and
        Hb (M, d, k) = d eps / d theta at the interpolated ``states``."""
        return self.model(states, theta)

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError  # pragma: no cover


def _jacobians(m: int, d: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero H (m, d, 9) and Hb = -I (m, d, k): the common case of an additive bias per component."""
    return np.zeros((m, d, 9)), np.broadcast_to(-np.eye(d, k), (m, d, k)).copy()


class PositionMeasurement(Measurement):
    """p' = p + b, NED."""

    kind = 'position'

    def model(self, states, theta):
        H, Hb = _jacobians(self.t.size, 3, 3)
        H[:, :, POS] = -np.eye(3)
        return self.value - states.p - theta, H, Hb


class AirDataMeasurement(Measurement):
    """u' = R^T v_n + b, body FRD: the paper's use of air data as velocity measurements."""

    kind = 'air_data'

    def model(self, states, theta):
        H, Hb = _jacobians(self.t.size, 3, 3)
        Rt = np.swapaxes(states.R, 1, 2)
        r = self.value - np.einsum('mij,mj->mi', Rt, states.v) - theta
        H[:, :, PHI] = -Rt @ skew(states.v)
        H[:, :, VEL] = -Rt
        return r, H, Hb


class EulerMeasurement(Measurement):
    """(theta, phi, psi)' = euler(R) + b (vertical gyro), psi wrapped."""

    kind = 'euler'

    def model(self, states, theta):
        H, Hb = _jacobians(self.t.size, 3, 3)
        euler = euler_from_R(states.R)
        r = self.value - euler - theta
        r[:, 2] = wrap_angle(r[:, 2])
        with np.errstate(all='ignore'):
            H[:, :, PHI] = -np.linalg.inv(euler_rate_matrix(euler))
        return r, H, Hb


class MisalignmentMeasurement(Measurement):
    """R' = R Exp(b) (AHRS; b body FRD rotation vector), eps = Log(Exp(-b) R^T R')."""

    kind = 'misalignment'

    def model(self, states, theta):
        H = np.zeros((self.t.size, 3, 9))
        Rt = np.swapaxes(states.R, 1, 2)
        r = log_so3(exp_so3(-theta) @ Rt @ self.value)
        jinv = right_jacobian_inv(r)
        Rm_t = np.swapaxes(self.value, 1, 2)
        H[:, :, PHI] = -jinv @ Rm_t
        Hb = -jinv @ Rm_t @ states.R @ right_jacobian(-theta)
        return r, H, Hb


def weights_from_sigma(t: np.ndarray, sigma: np.ndarray, windows) -> np.ndarray:
    """(M, 3) weights 1/sigma^2, zero for sigma 0 and inside any (start, end) window (s)."""
    sigma = np.asarray(sigma, dtype=float)
    w = np.where(sigma > 0.0, 1.0 / np.where(sigma > 0.0, sigma, 1.0) ** 2, 0.0)
    weight = np.broadcast_to(w, (t.size, 3)).copy()
    for start, end in windows:
        weight[(t >= start) & (t <= end)] = 0.0
    return weight


def position_measurement(t, position_enu, sigma_enu, windows, topic,
                         estimate_bias=(False, False, False)) -> Measurement:
    """PoseStamped positions (ENU) as NED, sigma (east, north, up) m; bias ENU (``pose_position_bias``)."""
    value = position_enu @ ENU_FROM_NED.T
    sigma = np.abs(ENU_FROM_NED @ np.asarray(sigma_enu, dtype=float))
    exists = [bool(s > 0 and e) for s, e in zip(sigma_enu, estimate_bias)]
    block = vector_block('pose_position_bias', tuple(f'pose_position_bias_{a}' for a in 'xyz'), NED_AS_ENU,
                         exists)
    labels = ('pose.y', 'pose.x', 'pose.z')
    return PositionMeasurement(t, value, weights_from_sigma(t, sigma, windows), labels, topic, sigma,
                               (block,), (1.0, 1.0, -1.0), 'pose')


def attitude_measurement(t, quat_enu_flu, sigma_rpy, model, windows, topic,
                         estimate_bias=(True, True, True)) -> Measurement:
    """PoseStamped orientations as R_nb; sigma ROS (roll, pitch, yaw) rad.

    euler: internal order (theta, phi, psi) with sigmas (pitch, roll, yaw); samples beyond 85 deg pitch
    get zero weight (the Euler angles are singular there; use the misalignment model for such flights).
    misalignment: body axes, sigma (roll, pitch, yaw) about body x, y, z.
    """
    R = R_nb_from_ros_quaternion(quat_enu_flu)
    sr, sp, sy = (float(s) for s in sigma_rpy)
    exists = [bool(s > 0 and e) for s, e in zip(sigma_rpy, estimate_bias)]
    if model == 'euler':
        value = euler_from_R(R)
        sigma = np.array([sp, sr, sy])
        weight = weights_from_sigma(t, sigma, windows)
        weight[np.abs(value[:, 0]) > MAX_EULER_PITCH] = 0.0
        # ROS roll = phi, pitch = -theta, yaw = pi/2 - psi; internal order (theta, phi, psi).
        block = vector_block('pose_attitude_bias', ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'),
                             ((1, 1.0), (0, -1.0), (2, -1.0)), exists)
        return EulerMeasurement(t, value, weight, ('pose.pitch', 'pose.roll', 'pose.yaw'), topic, sigma,
                                (block,), (-1.0, 1.0, -1.0), 'pose')
    sigma = np.array([sr, sp, sy])
    weight = weights_from_sigma(t, sigma, windows)
    block = vector_block('pose_attitude_bias', tuple(f'pose_misalignment_{a}' for a in 'xyz'), FRD_AS_FLU,
                         exists)
    return MisalignmentMeasurement(t, R, weight, ('pose.rot_x', 'pose.rot_y', 'pose.rot_z'), topic, sigma,
                                   (block,), (1.0, -1.0, -1.0), 'pose')


def air_data_measurement(t, velocity_flu, sigma_flu, windows, topic,
                         estimate_bias=(False, False, False)) -> Measurement:
    """Air-data body velocities (FLU) as FRD, sigma (x, y, z) m/s; bias body FLU (``air_data_bias``)."""
    value = velocity_flu @ FLU_FROM_FRD.T
    sigma = np.abs(np.asarray(sigma_flu, dtype=float))  # FLU -> FRD flips signs only
    exists = [bool(s > 0 and e) for s, e in zip(sigma_flu, estimate_bias)]
    block = vector_block('air_data_bias', tuple(f'air_data_bias_{a}' for a in 'xyz'), FRD_AS_FLU, exists)
    return AirDataMeasurement(t, value, weights_from_sigma(t, sigma, windows),
                              ('air_data.x', 'air_data.y', 'air_data.z'), topic, sigma, (block,),
                              (1.0, -1.0, -1.0), 'air_data')
