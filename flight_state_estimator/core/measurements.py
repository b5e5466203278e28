"""Measurement models: residuals eps = s' - s - s_b (paper Eq. 16) and their Jacobians.

Each source is converted once from ROS frames into the paper's axes (``from_record``), with a weight
W = 1/sigma^2 per sample and component (zero where the component is not measured, or inside a
zero-weight time window). Residuals are formed at each measurement's own time from states
interpolated between IMU samples (``kinematics.states_at``).

For every model ``residuals`` returns the residual (M, 3), its Jacobian with respect to the states at
the measurement time, H (M, 3, 9) over (attitude as nav rotation vector, v_n, p_n), and with respect
to the source's own bias block, Hb (M, 3, 3). Chaining H with the state sensitivities gives the
paper's influence functions (with the opposite sign: A = -d(eps)/d(gamma)).

Models:
* position: p' = p + b (NED);
* attitude ``euler`` (vertical gyro): (theta, phi, psi)' = euler(R) + b, psi wrapped;
* attitude ``misalignment`` (AHRS): R' = R Exp(b) (b: body FRD rotation vector), eps = Log(Exp(-b) R^T R');
* air data: u' = R^T v_n + b (body FRD), the paper's use of air data as velocity measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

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

__all__ = [
    'Measurement',
    'air_data_measurement',
    'attitude_measurement',
    'position_measurement',
    'weights_from_sigma',
]

PHI, VEL, POS = slice(0, 3), slice(3, 6), slice(6, 9)
MAX_EULER_PITCH = np.deg2rad(85.0)  # the Euler model is singular at +/-90 deg pitch


@dataclass
class Measurement:
    """One measured 3-vector quantity of a source, in internal axes.

    kind: 'position' | 'euler' | 'misalignment' | 'air_data'; bias_block: the parameter block of its
    bias; t (M,) s from the window start; value (M, 3) or (M, 3, 3) for attitude (R_nb measured);
    weight (M, 3) = 1/sigma^2 or 0; labels: public component names (ROS order mapped to internal);
    sigma (3,): the configured noise per component (internal order; 0 = not measured), in m, rad or m/s.
    """

    kind: str
    bias_block: str
    t: np.ndarray
    value: np.ndarray
    weight: np.ndarray
    labels: tuple[str, str, str]
    topic: str = ''
    sigma: np.ndarray | None = None

    def residuals(self, states, bias: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """eps (M, 3), H (M, 3, 9), Hb (M, 3, 3) at the interpolated ``states``."""
        m = self.t.size
        H = np.zeros((m, 3, 9))
        Hb = np.broadcast_to(-np.eye(3), (m, 3, 3)).copy()
        if self.kind == 'position':
            r = self.value - states.p - bias
            H[:, :, POS] = -np.eye(3)
        elif self.kind == 'air_data':
            Rt = np.swapaxes(states.R, 1, 2)
            r = self.value - np.einsum('mij,mj->mi', Rt, states.v) - bias
            H[:, :, PHI] = -Rt @ skew(states.v)
            H[:, :, VEL] = -Rt
        elif self.kind == 'euler':
            euler = euler_from_R(states.R)
            r = self.value - euler - bias
            r[:, 2] = wrap_angle(r[:, 2])
            with np.errstate(all='ignore'):
                H[:, :, PHI] = -np.linalg.inv(euler_rate_matrix(euler))
        elif self.kind == 'misalignment':
            Rt = np.swapaxes(states.R, 1, 2)
            r = log_so3(exp_so3(-bias) @ Rt @ self.value)
            jinv = right_jacobian_inv(r)
            Rm_t = np.swapaxes(self.value, 1, 2)
            H[:, :, PHI] = -jinv @ Rm_t
            Hb = -jinv @ Rm_t @ states.R @ right_jacobian(-bias)
        else:  # pragma: no cover - kinds are set by the builders below
            raise ValueError(self.kind)
        return r, H, Hb


def weights_from_sigma(t: np.ndarray, sigma: np.ndarray, windows) -> np.ndarray:
    """(M, 3) weights 1/sigma^2, zero for sigma 0 and inside any (start, end) window (s)."""
    sigma = np.asarray(sigma, dtype=float)
    w = np.where(sigma > 0.0, 1.0 / np.where(sigma > 0.0, sigma, 1.0) ** 2, 0.0)
    weight = np.broadcast_to(w, (t.size, 3)).copy()
    for start, end in windows:
        weight[(t >= start) & (t <= end)] = 0.0
    return weight


def position_measurement(t, position_enu, sigma_enu, windows, topic) -> Measurement:
    """PoseStamped positions (ENU) as NED, sigma (east, north, up) m."""
    value = position_enu @ ENU_FROM_NED.T
    sigma = np.abs(ENU_FROM_NED @ np.asarray(sigma_enu, dtype=float))
    return Measurement('position', 'pose_position_bias', t, value, weights_from_sigma(t, sigma, windows),
                       ('pose.y', 'pose.x', 'pose.z'), topic, sigma)


def attitude_measurement(t, quat_enu_flu, sigma_rpy, model, windows, topic) -> Measurement:
    """PoseStamped orientations as R_nb; sigma ROS (roll, pitch, yaw) rad.

    euler: internal order (theta, phi, psi) with sigmas (pitch, roll, yaw); samples beyond 85 deg pitch
    get zero weight (the Euler angles are singular there; use the misalignment model for such flights).
    misalignment: body axes, sigma (roll, pitch, yaw) about body x, y, z.
    """
    R = R_nb_from_ros_quaternion(quat_enu_flu)
    sr, sp, sy = (float(s) for s in sigma_rpy)
    if model == 'euler':
        value = euler_from_R(R)
        sigma = np.array([sp, sr, sy])
        weight = weights_from_sigma(t, sigma, windows)
        weight[np.abs(value[:, 0]) > MAX_EULER_PITCH] = 0.0
        labels = ('pose.pitch', 'pose.roll', 'pose.yaw')
    else:
        value = R
        sigma = np.array([sr, sp, sy])
        weight = weights_from_sigma(t, sigma, windows)
        labels = ('pose.rot_x', 'pose.rot_y', 'pose.rot_z')
    return Measurement(model, 'pose_attitude_bias', t, value, weight, labels, topic, sigma)


def air_data_measurement(t, velocity_flu, sigma_flu, windows, topic) -> Measurement:
    """Air-data body velocities (FLU) as FRD, sigma (x, y, z) m/s."""
    value = velocity_flu @ FLU_FROM_FRD.T
    sigma = np.abs(np.asarray(sigma_flu, dtype=float))  # FLU -> FRD flips signs only
    return Measurement('air_data', 'air_data_bias', t, value, weights_from_sigma(t, sigma, windows),
                       ('air_data.x', 'air_data.y', 'air_data.z'), topic, sigma)
