"""Measurement models of the additional sources (paper: "Use of Additional Measurement Sources").

Each configured source (``options.SourceOptions``) becomes one ``Measurement`` with its own bias block,
so several radars, GNSS receivers and altimeters enter one weighted least-squares fit, each with its
own (possibly time-varying) weights, at its own sample times. In the paper's axes (NED, body FRD),
with the antenna / reflector at p_a = p + R l (l the lever arm, body FRD):

* position (pose, pose_covariance, point, navsatfix after ``geodesy.localize``):
  p' = p_a + b, NED; eps = p' - p_a - b.
* radar, the paper's "further extension" in the radar's own coordinates: d = p_a - site (NED),
  range = |d|, azimuth = atan2(d_e, d_n) (clockwise from north), elevation = atan2(-d_d, |d_ne|);
  each measured with its bias; the azimuth residual is wrapped. Samples above 85 deg elevation give no
  azimuth weight (azimuth is singular overhead).
* baro: h' = -p_a,d + origin_altitude + b, h' the ISA altitude of the static pressure
  (``atmosphere.pressure_altitude`` about the reference pressure).
* altitude (radio altimeter): h' = -p_a,d - ground_height + b, the height above the ground plane.
* imu_orientation (AHRS): the misalignment model of ``measurements.MisalignmentMeasurement``, R' = R Exp(b).
* gnss_velocity: v' = v + R (omega x l) + b, NED: the antenna's velocity over ground (omega the
  bias-corrected body rates; their dependence on the gyro bias is left out of the Jacobian, a lever arm
  of 0.1 m times a bias of 0.01 rad/s is 1 mm/s).
* magnetometer: m' = R^T m_n + b, body FRD, m_n = (H cos D, H sin D, Z) NED the earth field with the
  declination D given and its horizontal and vertical strength H, Z estimated; b the hard-iron bias.
  The heading is what makes the measured field turn in the body, so hover and ground segments keep it.

The state Jacobians use the left attitude perturbation R -> Exp(dphi) R: d(R l) = -[R l]x dphi.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ..errors import InputError
from .atmosphere import TROPOPAUSE_PRESSURE, pressure_altitude
from .frames import ENU_FROM_NED, FLU_FROM_FRD, R_from_euler, R_nb_from_ros_quaternion, skew, wrap_angle
from .kinematics import StatesAt
from .measurements import PHI, POS, VEL, Measurement, MisalignmentMeasurement, Windows
from .options import SOURCE_KINDS, SourceOptions
from .parameters import FRD_AS_FLU, NED_AS_ENU, Mapping3, ParameterBlock
from .records import SourceSeries

__all__ = [
    'HeightMeasurement',
    'ImuOrientationMeasurement',
    'LeverArmPositionMeasurement',
    'MagnetometerMeasurement',
    'RadarMeasurement',
    'VelocityMeasurement',
    'source_measurement',
]

MAX_AZIMUTH_ELEVATION = np.deg2rad(85.0)  # azimuth is singular straight above the radar
_NED_ORDER = (1, 0, 2)  # internal (north, east, down) from ROS (east, north, up) components


def _antenna(states: StatesAt, lever_arm: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(p + R l (M, 3) NED, d(p + R l)/d(phi) = -[R l]x (M, 3, 3))."""
    arm = states.R @ np.asarray(lever_arm, dtype=float)
    return states.p + arm, -skew(arm)


@dataclass
class LeverArmPositionMeasurement(Measurement):
    """p' = p + R l + b, NED (a tracked position of the antenna / reflector)."""

    kind = 'source_position'
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body FRD, m (a tuple: not a per-sample array)

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.t.size
        p_a, dp_dphi = _antenna(states, self.lever_arm)
        H = np.zeros((m, 3, 9))
        H[:, :, POS] = -np.eye(3)
        H[:, :, PHI] = -dp_dphi
        Hb = np.broadcast_to(-np.eye(3), (m, 3, 3)).copy()
        return self.value - p_a - theta, H, Hb

    def approximate_positions(self) -> np.ndarray:
        """(M, 3) NED positions of the IMU, lever arm and bias ignored (for the first guess)."""
        return self.value


@dataclass
class RadarMeasurement(Measurement):
    """(range, azimuth, elevation)' of p + R l about the site, each + its bias; azimuth wrapped."""

    kind = 'radar'
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body FRD, m (a tuple: not a per-sample array)
    site: tuple[float, float, float] = (0.0, 0.0, 0.0)  # NED, m

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.t.size
        p_a, dp_dphi = _antenna(states, self.lever_arm)
        predicted, G = radar_coordinates(p_a - np.asarray(self.site))
        r = self.value - predicted - theta
        r[:, 1] = wrap_angle(r[:, 1])
        H = np.zeros((m, 3, 9))
        H[:, :, POS] = -G
        H[:, :, PHI] = -G @ dp_dphi
        Hb = np.broadcast_to(-np.eye(3), (m, 3, 3)).copy()
        return r, H, Hb

    def approximate_positions(self) -> np.ndarray:
        rng, az, el = self.value.T
        horizontal = rng * np.cos(el)
        return np.asarray(self.site) + np.column_stack(
            [horizontal * np.cos(az), horizontal * np.sin(az), -rng * np.sin(el)]
        )


def radar_coordinates(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(range, azimuth, elevation) (M, 3) of NED offsets d (M, 3) from the site, and their Jacobian
    (M, 3, 3) with respect to d. Azimuth clockwise from north in (-pi, pi], elevation above horizontal."""
    n, e, down = d.T
    h2 = n * n + e * e
    h = np.sqrt(h2)
    rng2 = h2 + down * down
    rng = np.sqrt(rng2)
    up = -down
    out = np.column_stack([rng, np.arctan2(e, n), np.arctan2(up, h)])
    G = np.zeros(d.shape[:1] + (3, 3))
    G[:, 0] = d / rng[:, None]
    with np.errstate(divide='ignore', invalid='ignore'):
        G[:, 1, 0], G[:, 1, 1] = -e / h2, n / h2
        G[:, 2, 0], G[:, 2, 1] = -up * n / (h * rng2), -up * e / (h * rng2)
    G[:, 2, 2] = -h / rng2
    return out, np.nan_to_num(G)


@dataclass
class HeightMeasurement(Measurement):
    """h' = -(p + R l)_down + offset + b: baro altitude (offset = origin altitude) or radio-altimeter height
    (offset = -ground height). value (M, 1) m."""

    kind = 'height'
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body FRD, m (a tuple: not a per-sample array)
    offset: float = 0.0  # m

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.t.size
        p_a, dp_dphi = _antenna(states, self.lever_arm)
        r = self.value[:, 0] - (-p_a[:, 2] + self.offset) - theta[0]
        H = np.zeros((m, 1, 9))
        H[:, 0, 8] = 1.0
        H[:, 0, PHI] = dp_dphi[:, 2, :]
        return r[:, None], H, -np.ones((m, 1, 1))


@dataclass
class VelocityMeasurement(Measurement):
    """v' = v + R (omega x l) + b, NED (GNSS velocity of the antenna over ground)."""

    kind = 'velocity'
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body FRD, m (a tuple: not a per-sample array)

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.t.size
        arm = states.R @ np.cross(states.omega, np.asarray(self.lever_arm, dtype=float))[..., None]
        arm = arm[..., 0]
        H = np.zeros((m, 3, 9))
        H[:, :, VEL] = -np.eye(3)
        H[:, :, PHI] = skew(arm)  # d(R a)/d(phi) = -[R a]x under R -> Exp(phi) R
        Hb = np.broadcast_to(-np.eye(3), (m, 3, 3)).copy()
        return self.value - states.v - arm - theta, H, Hb


@dataclass
class MagnetometerMeasurement(Measurement):
    """m' = R^T m_n + b, body FRD; theta = (b (3), H, Z), m_n = (H cos D, H sin D, Z) NED, T."""

    kind = 'magnetometer'
    declination: float = 0.0  # rad, magnetic north east of true north

    def field_direction(self) -> tuple[np.ndarray, np.ndarray]:
        """(d m_n / d H, d m_n / d Z), NED."""
        return np.array([np.cos(self.declination), np.sin(self.declination), 0.0]), np.array([0.0, 0.0, 1.0])

    def model(self, states: StatesAt, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.t.size
        b, horizontal, vertical = theta[:3], theta[3], theta[4]
        d_h, d_z = self.field_direction()
        m_n = horizontal * d_h + vertical * d_z
        Rt = np.swapaxes(states.R, 1, 2)
        H = np.zeros((m, 3, 9))
        H[:, :, PHI] = -Rt @ skew(m_n)  # R^T -> R^T Exp(-phi): d(R^T m_n)/d(phi) = R^T [m_n]x
        Hb = np.concatenate([np.broadcast_to(-np.eye(3), (m, 3, 3)), -(Rt @ d_h)[:, :, None],
                             -(Rt @ d_z)[:, :, None]], axis=2)
        return self.value - Rt @ m_n - b, H, Hb

    def levelled_field(self, roll: float, pitch: float, samples: float = 1.0) -> np.ndarray:
        """(3,) the mean measured field of the first ``samples`` s (hard-iron bias 0) rotated into the
        heading frame (paper roll phi, pitch theta; FRD): its horizontal angle is D - psi."""
        first = self.value[(self.t <= self.t[0] + samples) & self.weight.any(axis=1)]
        first = first if first.size else self.value[:1]
        return R_from_euler(pitch, roll, 0.0) @ first.mean(axis=0)


class ImuOrientationMeasurement(MisalignmentMeasurement):
    """The Imu message's own orientation (AHRS), as a misalignment R' = R Exp(b)."""

    kind = 'imu_orientation'


def _weights(t: np.ndarray, sigma: np.ndarray, windows: Windows) -> np.ndarray:
    """(M, d) 1/sigma^2 from sigma (d,) or (M, d); zero where sigma is 0 and inside the windows (s)."""
    sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (t.size, np.shape(sigma)[-1]))
    weight = np.where(sigma > 0.0, 1.0 / np.where(sigma > 0.0, sigma, 1.0) ** 2, 0.0)
    for start, end in windows:
        weight[(t >= start) & (t <= end)] = 0.0
    return weight


def _bias_block(opts: SourceOptions, key: str, mapping: Mapping3) -> ParameterBlock:
    spec = opts.spec
    exists = tuple(bool(s > 0 and e) for s, e in zip(opts.sigma, opts.estimate_bias, strict=True))
    return ParameterBlock(
        f'{opts.name}.{key}',
        tuple(f'{opts.name}_{b}' for b in spec.biases),
        spec.bias_units,
        tuple(c for c, _ in mapping),
        tuple(s for _, s in mapping),
        exists,
    )


def _lever_arm(opts: SourceOptions) -> tuple[float, float, float]:
    return _triple(FLU_FROM_FRD @ np.asarray(opts.lever_arm, dtype=float))  # FLU <-> FRD


def _triple(x: np.ndarray) -> tuple[float, float, float]:
    """A 3-vector as a tuple of floats (a dataclass field that is not a per-sample array)."""
    return float(x[0]), float(x[1]), float(x[2])


def _enu_to_ned(x: ArrayLike) -> np.ndarray:
    return np.asarray(x, dtype=float) @ ENU_FROM_NED.T


def _position_sigma(series: SourceSeries, opts: SourceOptions, sel: np.ndarray,
                    key: str = 'position_covariance') -> np.ndarray:
    """(M, 3) sigma per sample (the source's frame): from the covariance ``key`` diagonal where asked and
    given, else configured."""
    sigma = np.broadcast_to(np.asarray(opts.sigma, dtype=float), (int(sel.sum()), 3)).copy()
    cov = series.data.get(key)
    if opts.sigma_from_covariance and cov is not None:
        diag = np.diagonal(cov[sel], axis1=1, axis2=2)
        usable = diag > 0.0
        known = series.data.get('covariance_known')
        if known is not None:
            usable &= known[sel][:, None] > 0
        sigma = np.where(usable & (sigma > 0.0), np.sqrt(np.where(usable, diag, 1.0)), sigma)
    return sigma


def source_measurement(
    series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray, windows: Windows
) -> Measurement:
    """The Measurement of one source: its samples ``sel`` at times ``t`` (s from the window start);
    windows: zero-weight (start, end) s on the same clock."""
    builders = {
        'pose': _position,
        'pose_covariance': _position,
        'point': _position,
        'navsatfix': _position,
        'radar': _radar,
        'baro': _height,
        'altitude': _height,
        'imu_orientation': _imu_orientation,
        'gnss_velocity': _velocity,
        'magnetometer': _magnetometer,
    }
    return builders[opts.kind](series, opts, t, sel, windows)


def _labels(opts: SourceOptions, components: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f'{opts.name}.{c}' for c in components)


def _position(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
              windows: Windows) -> Measurement:
    if 'position' not in series.data:
        raise InputError(
            f'source {opts.name}: its fixes are not in the map frame yet; convert them first '
            '(flight_state_estimator.geodesy.localize)'
        )
    sigma_enu = _position_sigma(series, opts, sel)
    value = _enu_to_ned(series.data['position'][sel])
    weight = _weights(t, sigma_enu[:, _NED_ORDER], windows)
    return LeverArmPositionMeasurement(
        t,
        value,
        weight,
        _labels(opts, ('y', 'x', 'z')),
        opts.topic,
        np.asarray(opts.sigma)[list(_NED_ORDER)],
        (_bias_block(opts, 'position_bias', NED_AS_ENU),),
        (1.0, 1.0, -1.0),
        opts.name,
        lever_arm=_lever_arm(opts),
    )


def _radar(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
           windows: Windows) -> Measurement:
    d = series.data
    value = np.column_stack([d['range'][sel], d['azimuth'][sel], d['elevation'][sel]])
    if (value[:, 0] <= 0).any():
        i = int(np.argmax(value[:, 0] <= 0))
        raise InputError(
            f'source {opts.name} ({opts.topic}): range {value[i, 0]} m at t = {t[i]:.3f} s; a '
            'slant range must be > 0 (x = range m, y = azimuth rad, z = elevation rad)'
        )
    weight = _weights(t, np.asarray(opts.sigma), windows)
    weight[np.abs(value[:, 2]) > MAX_AZIMUTH_ELEVATION, 1] = 0.0
    identity = ((0, 1.0), (1, 1.0), (2, 1.0))
    return RadarMeasurement(
        t,
        value,
        weight,
        _labels(opts, SOURCE_KINDS['radar'].components),
        opts.topic,
        np.asarray(opts.sigma),
        (_bias_block(opts, 'bias', identity),),
        (1.0, 1.0, 1.0),
        opts.name,
        lever_arm=_lever_arm(opts),
        site=_triple(_enu_to_ned(opts.site if opts.site is not None else np.zeros(3))),
    )


def _height(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
            windows: Windows) -> Measurement:
    if opts.kind == 'baro':
        pressure = series.data['fluid_pressure'][sel]
        if (pressure < TROPOPAUSE_PRESSURE).any() or (pressure <= 0).any():
            i = int(np.argmax((pressure < TROPOPAUSE_PRESSURE) | (pressure <= 0)))
            raise InputError(
                f'source {opts.name} ({opts.topic}): static pressure {pressure[i]:g} Pa at t = '
                f'{t[i]:.3f} s is outside the ISA troposphere (above 11 km, or not > 0); is it '
                'in Pa?'
            )
        value = pressure_altitude(pressure, opts.reference_pressure)
        offset = opts.origin_altitude
    else:
        value = series.data['range'][sel]
        offset = -opts.ground_height
    component = opts.spec.components
    return HeightMeasurement(
        t,
        value[:, None],
        _weights(t, np.asarray(opts.sigma), windows),
        _labels(opts, component),
        opts.topic,
        np.asarray(opts.sigma),
        (_bias_block(opts, 'bias', ((0, 1.0),)),),
        (1.0,),
        opts.name,
        lever_arm=_lever_arm(opts),
        offset=float(offset),
    )


def _imu_orientation(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
                     windows: Windows) -> Measurement:
    R = R_nb_from_ros_quaternion(series.data['orientation'][sel])
    sigma = np.asarray(opts.sigma, dtype=float)  # about body x, y, z: FLU -> FRD flips signs only
    return ImuOrientationMeasurement(
        t,
        R,
        _weights(t, sigma, windows),
        _labels(opts, ('rot_x', 'rot_y', 'rot_z')),
        opts.topic,
        sigma,
        (_bias_block(opts, 'misalignment', FRD_AS_FLU),),
        (1.0, -1.0, -1.0),
        opts.name,
    )


def _velocity(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
              windows: Windows) -> Measurement:
    sigma_enu = _position_sigma(series, opts, sel, 'velocity_covariance')
    return VelocityMeasurement(
        t,
        _enu_to_ned(series.data['velocity'][sel]),
        _weights(t, sigma_enu[:, _NED_ORDER], windows),
        _labels(opts, ('y', 'x', 'z')),
        opts.topic,
        np.asarray(opts.sigma)[list(_NED_ORDER)],
        (_bias_block(opts, 'velocity_bias', NED_AS_ENU),),
        (1.0, 1.0, -1.0),
        opts.name,
        lever_arm=_lever_arm(opts),
    )


def _magnetometer(series: SourceSeries, opts: SourceOptions, t: np.ndarray, sel: np.ndarray,
                  windows: Windows) -> Measurement:
    sigma = _position_sigma(series, opts, sel, 'magnetic_field_covariance')  # FLU -> FRD flips signs only
    field = ParameterBlock(f'{opts.name}.field', (f'{opts.name}_field_horizontal', f'{opts.name}_field_up'),
                           ('T', 'T'), (0, 1), (1.0, -1.0))
    return MagnetometerMeasurement(
        t,
        series.data['magnetic_field'][sel] @ FLU_FROM_FRD.T,
        _weights(t, sigma, windows),
        _labels(opts, ('x', 'y', 'z')),
        opts.topic,
        np.asarray(opts.sigma, dtype=float),
        (_bias_block(opts, 'hard_iron', FRD_AS_FLU), field),
        (1.0, -1.0, -1.0),
        opts.name,
        declination=float(opts.declination),
    )
