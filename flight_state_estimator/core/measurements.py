"""Measurement models: residuals eps = s' - s - s_b (paper Eq. 16) and their Jacobians.

Each source is converted once from ROS frames into the paper's axes (``from_record``), with a weight
W = 1/sigma^2 per sample and component (zero where the component is not measured, or inside a
zero-weight time window). Residuals are formed at each measurement's own time from states
interpolated between IMU samples (``kinematics.states_at``).

For every model ``residuals`` returns the residual (M, d), its Jacobian with respect to the states at
the measurement time, H (M, d, 9) over (attitude as nav rotation vector, v_n, p_n), and with respect
to the source's own parameters theta (its blocks, concatenated), Hb (M, d, k). Chaining H with the
state sensitivities gives the paper's influence functions (with the opposite sign: A = -d(eps)/d(gamma)).

Time delays (any source): a source whose stamps lag the true time by a constant tau (s) measures at
stamp t the quantity at t - tau. ``Measurement.sample_times`` gives the times at which the states are
predicted, and ``residuals`` appends the column d eps / d tau = -H x_dot (x_dot: the time derivative of
the interpolated states, ``StatesAt.rates``), so every model gets a delay without code of its own.

Models:
* position: p' = p + b (NED);
* attitude ``euler`` (vertical gyro): (theta, phi, psi)' = euler(R) + b, psi wrapped;
* attitude ``misalignment`` (AHRS): R' = R Exp(b) (b: body FRD rotation vector), eps = Log(Exp(-b) R^T R');
* air data, with u_a = R^T (v_n - w_n) the air-relative velocity (body FRD; w_n a constant wind, NED,
  zero unless estimated) and per component measured = (1 + k) true + b (scale k, bias b):
  - ``velocity`` (the contract: body velocity relative to the air): u' = (1 + k) u_a + b, the paper's
    use of air data as velocity measurements when there is no wind;
  - ``airspeed_angles``: (V, alpha, beta)' with V = |u_a|, alpha = atan2(w, u), beta = asin(v / V)
    (aerodynamic angles of u_a in body FRD: alpha > 0 nose above the airflow, beta > 0 airflow from the
    right); k are the airspeed scale and the vanes' upwash / sidewash factors, b the vane offsets;
  - ``airspeed`` (small drones): V' = (1 + k) V + b.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import ClassVar, TypeVar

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
    'DELAY_GUARD',
    'AIR_DATA_ENCODINGS',
    'AirDataMeasurement',
    'AirspeedAnglesMeasurement',
    'AirspeedMeasurement',
    'EulerMeasurement',
    'Measurement',
    'MisalignmentMeasurement',
    'PositionMeasurement',
    'air_data_measurement',
    'attitude_measurement',
    'delay_block',
    'with_delay',
    'position_measurement',
    'weights_from_sigma',
]

PHI, VEL, POS = slice(0, 3), slice(3, 6), slice(6, 9)
MAX_EULER_PITCH = np.deg2rad(85.0)  # the Euler model is singular at +/-90 deg pitch
#: s: with a delay estimated, samples this close to either end of the window get no weight (their
#: shifted times must stay inside the IMU span); delays up to this size are supported.
DELAY_GUARD = 0.5
Windows = Sequence[tuple[float, float]]  # (start, end) s: spans whose samples get no weight
Flags3 = Sequence[bool]  # one per component (x, y, z or the encoding's)
Sigmas = Sequence[float] | np.ndarray  # one sigma per component


@dataclass
class Measurement:
    """One measured quantity of a source (d components per sample), in internal axes.

    A subclass per kind implements ``model``. name: the source's name (messages, parameter names);
    t (M,) s from the window start; value (M, d), or (M, 3, 3) for attitudes (R_nb measured);
    weight (M, d) = 1/sigma^2 or 0; labels (d,): public component names; public_signs (d,): sign of the
    public (ROS) component against the internal one; sigma (d,): the configured noise per component
    (0 = not measured), in m, rad, m/s or Pa; blocks: the source's own parameter blocks, in the order
    their coordinates are concatenated into ``theta``; robust: whether ``solver.robust`` may
    down-weight its samples.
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
    robust: bool = True  # takes part in robust reweighting (solver.robust), core.weighting
    delay: bool = False  # the last block is the source's time shift tau, s (``with_delay``)

    @property
    def block_keys(self) -> tuple[str, ...]:
        return tuple(b.key for b in self.blocks)

    def sample_times(self, theta: np.ndarray) -> np.ndarray:
        """(M,) s: when the measured quantities were true, the stamps minus the delay tau."""
        return self.t - theta[-1] if self.delay else self.t

    def residuals(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """eps (M, d) = measured - predicted, H (M, d, 9) = d eps / d(phi, v_n, p_n) and
        Hb (M, d, k) = d eps / d theta at the interpolated ``states`` (at ``sample_times``)."""
        if not self.delay:
            return self.model(states, theta)
        if states.rates is None:  # states_at always fills them; a hand-made StatesAt may not
            raise ValueError('a measurement with a delay needs the states\' rates (kinematics.states_at)')
        r, H, Hb = self.model(states, theta[:-1])
        d_tau = -np.einsum('mij,mj->mi', H, states.rates)  # eps(t - tau): d/d tau = -H x_dot
        return r, H, np.concatenate([Hb, d_tau[:, :, None]], axis=2)

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError  # pragma: no cover


AnyMeasurement = TypeVar('AnyMeasurement', bound=Measurement)


def _jacobians(m: int, d: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Zero H (m, d, 9) and Hb = -I (m, d, k): the common case of an additive bias per component."""
    return np.zeros((m, d, 9)), np.broadcast_to(-np.eye(d, k), (m, d, k)).copy()


class PositionMeasurement(Measurement):
    """p' = p + b, NED."""

    kind = 'position'

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H, Hb = _jacobians(self.t.size, 3, 3)
        H[:, :, POS] = -np.eye(3)
        return self.value - states.p - theta, H, Hb


class AirDataMeasurement(Measurement):
    """u' = (1 + k) u_a + b, u_a = R^T (v_n - w_n), body FRD; theta = (b, k, w_n) (d, d, 3)."""

    kind = 'air_data'

    def components(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The measured quantities g (M, d) of the air-relative velocity u (M, 3) and dg/du (M, d, 3)."""
        return u, np.broadcast_to(np.eye(3), u.shape[:1] + (3, 3))

    def body_velocity(self, g: np.ndarray, u_predicted: np.ndarray | None) -> np.ndarray:
        """(M, 3) air-relative body velocity (FRD) from calibrated measured components g (M, d)."""
        return g

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = self.value.shape[1]
        b, k, w = theta[:d], theta[d:2 * d], theta[2 * d:2 * d + 3]
        Rt = np.swapaxes(states.R, 1, 2)
        x = states.v - w
        g, D = self.components(np.einsum('mij,mj->mi', Rt, x))
        r = self.value - (1.0 + k) * g - b
        r = self._wrap(r)
        DR = (1.0 + k)[:, None] * D @ Rt  # d(prediction) / d(v_n), (M, d, 3)
        H = np.zeros((self.t.size, d, 9))
        H[:, :, PHI] = -DR @ skew(x)
        H[:, :, VEL] = -DR
        Hb = np.concatenate([np.broadcast_to(-np.eye(d), (self.t.size, d, d)),
                             -g[:, :, None] * np.eye(d), DR], axis=2)
        return r, H, Hb

    def _wrap(self, r: np.ndarray) -> np.ndarray:
        return r

    def air_velocity(self, states: StatesAt | None, theta: np.ndarray) -> np.ndarray:
        """(M, 3) the measured air-relative velocity, body FRD, with the scale and bias removed
        (airspeed alone: along the predicted airflow direction)."""
        d = self.value.shape[1]
        b, k, w = theta[:d], theta[d:2 * d], theta[2 * d:2 * d + 3]
        g = (self.value - b) / (1.0 + k)
        u = None if states is None else np.einsum('mji,mj->mi', states.R, states.v - w)
        return self.body_velocity(g, u)


class AirspeedAnglesMeasurement(AirDataMeasurement):
    """(V, alpha, beta)' = (1 + k) (V, alpha, beta)(u_a) + b: true airspeed, angle of attack, sideslip."""

    kind = 'airspeed_angles'

    def components(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        V = np.linalg.norm(u, axis=1)
        uw2 = u[:, 0] ** 2 + u[:, 2] ** 2
        g = np.column_stack([V, np.arctan2(u[:, 2], u[:, 0]), np.arcsin(np.clip(u[:, 1] / V, -1.0, 1.0))])
        D = np.zeros((u.shape[0], 3, 3))
        D[:, 0] = u / V[:, None]
        D[:, 1, 0], D[:, 1, 2] = -u[:, 2] / uw2, u[:, 0] / uw2
        D[:, 2] = (np.eye(3)[1] - u[:, 1, None] * u / (V ** 2)[:, None]) / np.sqrt(uw2)[:, None]
        return g, D

    def body_velocity(self, g: np.ndarray, u_predicted: np.ndarray | None) -> np.ndarray:
        V, alpha, beta = g.T
        return np.column_stack([V * np.cos(beta) * np.cos(alpha), V * np.sin(beta),
                                V * np.cos(beta) * np.sin(alpha)])

    def _wrap(self, r: np.ndarray) -> np.ndarray:
        r[:, 1] = wrap_angle(r[:, 1])
        return r


class AirspeedMeasurement(AirDataMeasurement):
    """V' = (1 + k) |u_a| + b: true airspeed alone (d = 1)."""

    kind = 'airspeed'

    def components(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        V = np.linalg.norm(u, axis=1)
        return V[:, None], (u / V[:, None])[:, None, :]

    def body_velocity(self, g: np.ndarray, u_predicted: np.ndarray | None) -> np.ndarray:
        if u_predicted is None:  # no direction known: along the body x axis
            return g * np.eye(3)[0]
        return g * u_predicted / np.linalg.norm(u_predicted, axis=1, keepdims=True)


class EulerMeasurement(Measurement):
    """(theta, phi, psi)' = euler(R) + b (vertical gyro), psi wrapped."""

    kind = 'euler'

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H = np.zeros((self.t.size, 3, 9))
        Rt = np.swapaxes(states.R, 1, 2)
        r = log_so3(exp_so3(-theta) @ Rt @ self.value)
        jinv = right_jacobian_inv(r)
        Rm_t = np.swapaxes(self.value, 1, 2)
        H[:, :, PHI] = -jinv @ Rm_t
        Hb = -jinv @ Rm_t @ states.R @ right_jacobian(-theta)
        return r, H, Hb


def delay_block(source: str) -> ParameterBlock:
    """The time shift of a source: public ``<source>_delay`` (s, stamp minus true time: > 0 = lags)."""
    return ParameterBlock(f'{source}_delay', (f'{source}_delay',), ('s',), (0,), (1.0,))


def with_delay(m: AnyMeasurement, source: str, t_end: float) -> AnyMeasurement:
    """``m`` with its source's delay estimated: the delay block appended (shared by the source's
    measurements), no weight within ``DELAY_GUARD`` of the IMU span [0, t_end] s."""
    weight = m.weight.copy()
    weight[(m.t < DELAY_GUARD) | (m.t > t_end - DELAY_GUARD)] = 0.0
    return replace(m, weight=weight, blocks=m.blocks + (delay_block(source),), delay=True)


def weights_from_sigma(t: np.ndarray, sigma: Sigmas, windows: Windows) -> np.ndarray:
    """(M, d) weights 1/sigma^2, zero for sigma 0 and inside any (start, end) window (s)."""
    sigma = np.asarray(sigma, dtype=float)
    w = np.where(sigma > 0.0, 1.0 / np.where(sigma > 0.0, sigma, 1.0) ** 2, 0.0)
    weight = np.broadcast_to(w, (t.size, sigma.size)).copy()
    for start, end in windows:
        weight[(t >= start) & (t <= end)] = 0.0
    return weight


def position_measurement(t: np.ndarray, position_enu: np.ndarray, sigma_enu: Sigmas, windows: Windows,
                         topic: str, estimate_bias: Flags3 = (False, False, False)) -> Measurement:
    """PoseStamped positions (ENU) as NED, sigma (east, north, up) m; bias ENU (``pose_position_bias``)."""
    value = position_enu @ ENU_FROM_NED.T
    sigma = np.abs(ENU_FROM_NED @ np.asarray(sigma_enu, dtype=float))
    exists = [bool(s > 0 and e) for s, e in zip(sigma_enu, estimate_bias)]
    block = vector_block('pose_position_bias', tuple(f'pose_position_bias_{a}' for a in 'xyz'), NED_AS_ENU,
                         exists)
    labels = ('pose.y', 'pose.x', 'pose.z')
    return PositionMeasurement(t, value, weights_from_sigma(t, sigma, windows), labels, topic, sigma,
                               (block,), (1.0, 1.0, -1.0), 'pose')


def attitude_measurement(t: np.ndarray, quat_enu_flu: np.ndarray, sigma_rpy: Sigmas, model: str,
                         windows: Windows, topic: str,
                         estimate_bias: Flags3 = (True, True, True)) -> Measurement:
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


AIR_DATA_ENCODINGS = ('velocity', 'airspeed_angles', 'airspeed')
_AIR_NAMES = {  # encoding: (class, labels, bias names, scale names, public signs)
    'velocity': (AirDataMeasurement, ('air_data.x', 'air_data.y', 'air_data.z'),
                 tuple(f'air_data_bias_{a}' for a in 'xyz'), tuple(f'air_data_scale_{a}' for a in 'xyz'),
                 (1.0, -1.0, -1.0)),
    'airspeed_angles': (AirspeedAnglesMeasurement, ('air_data.airspeed', 'air_data.alpha', 'air_data.beta'),
                        ('air_data_airspeed_bias', 'air_data_alpha_bias', 'air_data_beta_bias'),
                        ('air_data_airspeed_scale', 'air_data_alpha_scale', 'air_data_beta_scale'),
                        (1.0, 1.0, 1.0)),
    'airspeed': (AirspeedMeasurement, ('air_data.airspeed',), ('air_data_airspeed_bias',),
                 ('air_data_airspeed_scale',), (1.0,)),
}


def air_data_measurement(t: np.ndarray, vector: np.ndarray, sigma: Sigmas, windows: Windows, topic: str,
                         estimate_bias: Flags3 = (False, False, False), *, encoding: str = 'velocity',
                         estimate_scale: Flags3 = (False, False, False),
                         estimate_wind: Flags3 = (False, False, False)) -> AirDataMeasurement:
    """Air data from Vector3Stamped ``vector`` (M, 3) in one of ``AIR_DATA_ENCODINGS``:

    velocity: body FLU m/s (converted to FRD); airspeed_angles: x = true airspeed m/s, y = angle of
    attack rad, z = sideslip rad (aerodynamic conventions, no axis flip); airspeed: x = true airspeed
    m/s (y, z ignored). sigma, estimate_bias, estimate_scale per component of the encoding (fitted
    components only); estimate_wind per ENU axis (blocks ``air_data_bias``, ``air_data_scale``, ``wind``).
    """
    cls, labels, bias_names, scale_names, signs = _AIR_NAMES[encoding]
    d = len(labels)
    sigma_d = np.abs(np.asarray(sigma, dtype=float))[:d]  # FLU -> FRD flips signs only
    value = vector @ FLU_FROM_FRD.T if encoding == 'velocity' else np.asarray(vector, dtype=float)[:, :d]
    fitted = sigma_d > 0
    mapping = tuple((j, 1.0) for j in range(d))
    bias_map = FRD_AS_FLU if encoding == 'velocity' else mapping
    blocks = (
        vector_block('air_data_bias', bias_names, bias_map, fitted & np.asarray(estimate_bias[:d], bool)),
        vector_block('air_data_scale', scale_names, mapping, fitted & np.asarray(estimate_scale[:d], bool)),
        vector_block('wind', ('wind_x', 'wind_y', 'wind_z'), NED_AS_ENU,
                     np.asarray(estimate_wind, bool) & fitted.any()),
    )
    weight = weights_from_sigma(t, sigma_d, windows)
    return cls(t, value, weight, labels, topic, sigma_d, blocks, signs, 'air_data')
