"""What the estimator is asked to do: the core's view of the configuration (no file formats here).

``flight_state_estimator.config`` turns the YAML / ROS parameters into an ``EstimatorOptions`` after
validating every key; the core only reads these dataclasses. Units and frames are ROS ones (FLU body,
ENU world, rad, m, s); attitude sigmas and biases are ROS roll, pitch, yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypedDict

__all__ = [
    'AirDataOptions',
    'EstimatorOptions',
    'ImuOptions',
    'PoseOptions',
    'RepairOptions',
    'SIGMA_FLOOR',
    'SOURCE_KINDS',
    'SegmentOptions',
    'SourceKind',
    'SourceOptions',
    'SolverOptions',
    'MISALIGNMENT_ELEMENTS',
    'PARAMETER_NAMES',
    'PARAMETER_UNITS',
    'parameter_names_help',
    'plausible_magnitude',
    'source_parameter_units',
]

Vec3 = tuple[float, float, float]
Flags3 = tuple[bool, bool, bool]
Windows = tuple[tuple[float, float], ...]


#: The misalignment flags of a triad: 3 = the lower triangle (yx, zx, zy: non-orthogonality of an
#: axis set whose x axis and x-y plane define the body), 6 = every off-diagonal element.
MISALIGNMENT_ELEMENTS = {3: ('yx', 'zx', 'zy'), 6: ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')}


@dataclass(frozen=True)
class ImuOptions:
    """The IMU: which input errors are estimated and how noisy it is (for honest error bars).

    Error model per triad (body FLU): measured = (I + S) true + bias, S = diag(scale) + cross-coupling
    (``<triad>_misalignment_<i><j>``: measured axis i reading true axis j). Misalignment flags: 3
    (yx, zx, zy) or 6 (xy, xz, yx, yz, zx, zy), ``MISALIGNMENT_ELEMENTS``; () = none.
    Noise densities are of the white noise on each sample: accel in m/s^2/sqrt(Hz), gyro in
    rad/s/sqrt(Hz) (datasheet 'velocity / angle random walk'): zero means estimated from the data
    (``core.noise_estimation``; the platform mode's gyro has none). Bias random walks in unit/sqrt(s),
    zero = unknown.
    mode: 'strapdown' (body rate gyros drive the attitude) or 'platform' (the paper's inertial
    platform: accelerations in platform axes, rates not measured; the gyro-bias coordinates are the
    platform drift rates ``platform_drift_x/y/z``, estimated per ``estimate_gyro_bias``).
    """

    estimate_accel_bias: Flags3 = (True, True, True)
    estimate_gyro_bias: Flags3 = (True, True, True)
    accel_noise_density: float = 0.0
    gyro_noise_density: float = 0.0
    estimate_accel_scale: Flags3 = (False, False, False)
    estimate_gyro_scale: Flags3 = (False, False, False)
    estimate_accel_misalignment: tuple[bool, ...] = ()
    estimate_gyro_misalignment: tuple[bool, ...] = ()
    mode: str = 'strapdown'
    accel_bias_random_walk: float = 0.0  # m/s^2/sqrt(s): bias drift between segments (random_walk model)
    gyro_bias_random_walk: float = 0.0  # rad/s/sqrt(s)

    def calibration_flags(self) -> dict[str, tuple[bool, ...]]:
        """IMU calibration block key -> exists flags in the block's element order (any True only)."""
        out = {}
        for triad in ('accel', 'gyro'):
            scale = tuple(getattr(self, f'estimate_{triad}_scale'))
            if any(scale):
                out[f'{triad}_scale'] = scale
            mis = tuple(getattr(self, f'estimate_{triad}_misalignment'))
            if any(mis):
                chosen = dict(zip(MISALIGNMENT_ELEMENTS[len(mis)], mis, strict=True))
                out[f'{triad}_misalignment'] = tuple(chosen.get(e, False) for e in MISALIGNMENT_ELEMENTS[6])
        return out


@dataclass(frozen=True)
class PoseOptions:
    """The PoseStamped source: position (ENU) and attitude (roll, pitch, yaw) components.

    A sigma of 0 means the component is not measured. ``attitude_model`` is ``euler`` (vertical gyro:
    constant offsets on roll, pitch, yaw) or ``misalignment`` (AHRS: a constant small rotation between
    sensor and body; residuals are body-axis rotation vectors, valid at any pitch).
    ``zero_weight_windows`` are (start, end) in seconds from the first IMU sample.
    """

    position_sigma: Vec3 = (0.0, 0.0, 0.0)
    estimate_position_bias: Flags3 = (False, False, False)
    attitude_sigma: Vec3 = (0.0, 0.0, 0.0)
    attitude_model: str = 'euler'
    estimate_attitude_bias: Flags3 = (True, True, True)
    zero_weight_windows: Windows = ()
    robust_position: bool = True  # take part in solver.robust weighting
    robust_attitude: bool = True
    estimate_delay: bool = False  # a constant time shift of /pose (s, stamp minus true time)


@dataclass(frozen=True)
class AirDataOptions:
    """The air-data source: a Vector3Stamped in one of three encodings (``core.measurements``):
    velocity (body FLU velocity relative to the air mass, the contract), airspeed_angles (x = true
    airspeed m/s, y = angle of attack rad, z = sideslip rad) or airspeed (x = true airspeed m/s).

    sigma, estimate_bias and estimate_scale are per component of the encoding (measured = (1 + scale)
    true + bias); sigma 0 = the component is not used in the fit (it still gives the wind output).
    estimate_wind: a constant wind, ENU x, y, z (air-relative velocity = R^T (v - wind)).
    """

    sigma: Vec3 = (0.0, 0.0, 0.0)
    estimate_bias: Flags3 = (False, False, False)
    encoding: str = 'velocity'
    estimate_scale: Flags3 = (False, False, False)
    estimate_wind: Flags3 = (False, False, False)
    zero_weight_windows: Windows = ()
    robust: bool = True  # take part in solver.robust weighting
    estimate_delay: bool = False  # a constant time shift of the air data (s, stamp minus true time)


@dataclass(frozen=True)
class SourceKind:
    """What one type of additional measurement source measures (config ``sources.<name>.type``).

    msgtypes: the ROS message types it is read from (names only: the core imports no ROS).
    components: the measured components in config order (``sigma`` and ``estimate_bias`` follow it);
    units: theirs; biases: public parameter suffixes, ``<source name>_<suffix>`` (bias = measured -
    true); bias_units: theirs. lever_arm: the body-frame antenna / reflector offset applies.
    """

    name: str
    msgtypes: tuple[str, ...]
    components: tuple[str, ...]
    units: tuple[str, ...]
    biases: tuple[str, ...]
    bias_units: tuple[str, ...]
    lever_arm: bool = True
    description: str = ''
    #: (suffix, unit) of the source's parameters besides its biases (the magnetometer's earth field).
    extra_parameters: tuple[tuple[str, str], ...] = ()

    @property
    def dimension(self) -> int:
        return len(self.components)

    @property
    def parameter_suffixes(self) -> tuple[str, ...]:
        """Every public parameter suffix of the type: its biases, then its extra parameters."""
        return self.biases + tuple(s for s, _ in self.extra_parameters)

    @property
    def parameter_units(self) -> tuple[str, ...]:
        """The units of ``parameter_suffixes``."""
        return self.bias_units + tuple(u for _, u in self.extra_parameters)



class _KindFields(TypedDict):
    """The ``SourceKind`` fields that every position source shares."""

    components: tuple[str, ...]
    units: tuple[str, ...]
    biases: tuple[str, ...]
    bias_units: tuple[str, ...]


_POSITION: _KindFields = dict(components=('x', 'y', 'z'), units=('m', 'm', 'm'),
                 biases=('position_bias_x', 'position_bias_y', 'position_bias_z'), bias_units=('m', 'm', 'm'))

#: Every source type, by config name.
SOURCE_KINDS: dict[str, SourceKind] = {k.name: k for k in (
    SourceKind('pose', ('geometry_msgs/msg/PoseStamped',), **_POSITION,
               description='tracked position, map ENU (orientation not used)'),
    SourceKind('pose_covariance', ('geometry_msgs/msg/PoseWithCovarianceStamped',), **_POSITION,
               description='tracked position with covariance, map ENU (orientation not used)'),
    SourceKind('point', ('geometry_msgs/msg/PointStamped',), **_POSITION,
               description='tracked position, map ENU (optical tracker, total station)'),
    SourceKind('navsatfix', ('sensor_msgs/msg/NavSatFix',), **_POSITION,
               description='GNSS fix, WGS-84, converted to map ENU about sources.map_origin'),
    SourceKind('radar', ('geometry_msgs/msg/Vector3Stamped', 'geometry_msgs/msg/PointStamped'),
               ('range', 'azimuth', 'elevation'), ('m', 'rad', 'rad'),
               ('range_bias', 'azimuth_bias', 'elevation_bias'), ('m', 'rad', 'rad'),
               description='tracking radar: x = slant range m, y = azimuth rad clockwise from north, '
                           'z = elevation rad, about its site'),
    SourceKind('baro', ('sensor_msgs/msg/FluidPressure',), ('altitude',), ('m',), ('altitude_bias',), ('m',),
               description='barometric altimeter: static pressure Pa -> ISA pressure altitude'),
    SourceKind('altitude', ('sensor_msgs/msg/Range',), ('height',), ('m',), ('height_bias',), ('m',),
               description='radio / radar altimeter: height above the ground plane'),
    SourceKind('imu_orientation', ('sensor_msgs/msg/Imu',), ('roll', 'pitch', 'yaw'), ('rad', 'rad', 'rad'),
               ('misalignment_x', 'misalignment_y', 'misalignment_z'), ('rad', 'rad', 'rad'), lever_arm=False,
               description="the IMU's own orientation (AHRS), misalignment model"),
    SourceKind('gnss_velocity',
               ('geometry_msgs/msg/TwistWithCovarianceStamped', 'geometry_msgs/msg/TwistStamped'),
               ('x', 'y', 'z'), ('m/s', 'm/s', 'm/s'),
               ('velocity_bias_x', 'velocity_bias_y', 'velocity_bias_z'), ('m/s', 'm/s', 'm/s'),
               description='GNSS velocity over ground of the antenna, map ENU (twist.linear)'),
    SourceKind('magnetometer', ('sensor_msgs/msg/MagneticField',), ('x', 'y', 'z'), ('T', 'T', 'T'),
               ('hard_iron_x', 'hard_iron_y', 'hard_iron_z'), ('T', 'T', 'T'), lever_arm=False,
               extra_parameters=(('field_horizontal', 'T'), ('field_up', 'T')),
               description='magnetometer, body FLU, T: heading from the earth field (declination given), '
                           'with hard-iron bias'),
)}

STANDARD_PRESSURE = 101325.0  # Pa, ISA sea-level pressure
SIGMA_FLOOR = 1e-6  # m, rad, m/s: the smallest noise sigma a measurement may have (core.plausibility)


@dataclass(frozen=True)
class SourceOptions:
    """One additional measurement source (``sources.<name>.*``), ROS frames and SI units.

    kind: a ``SOURCE_KINDS`` name. sigma: noise per component (``SourceKind.components``; 0 = not
    measured); sigma_from_covariance: per-sample sigma from the message's covariance where it gives
    one (pose_covariance, navsatfix; ``sigma`` elsewhere). estimate_bias: per component.
    zero_weight_windows: (start, end) s from the first IMU sample. lever_arm: m body FLU, IMU to the
    antenna / reflector. site: radar site m ENU (map), or site_geodetic (lat deg, lon deg, ellipsoidal
    height m) until ``geodesy.localize`` converts it. reference_pressure: Pa, the baro's zero-altitude
    pressure (QNH; standard 101325 = pressure altitude); origin_altitude: m, the map origin's altitude in
    that reference. ground_height: m, ENU z of the ground plane a radio altimeter measures from.
    estimate_delay: estimate the source's constant time shift, parameter ``<name>_delay`` (s, stamp minus
    true time). delay: s, a known constant time shift (stamp minus true time, e.g. a GNSS receiver's
    latency from the autopilot's parameters), taken off the stamps before the fit; an estimated delay
    comes on top. declination: rad, magnetic north east of true north (magnetometer).
    """

    name: str
    kind: str
    topic: str
    sigma: tuple[float, ...]
    estimate_bias: tuple[bool, ...]
    sigma_from_covariance: bool = False
    zero_weight_windows: Windows = ()
    lever_arm: Vec3 = (0.0, 0.0, 0.0)
    site: Vec3 | None = None
    site_geodetic: Vec3 | None = None
    reference_pressure: float = STANDARD_PRESSURE
    origin_altitude: float = 0.0
    ground_height: float = 0.0
    estimate_delay: bool = False
    delay: float = 0.0
    declination: float = 0.0

    @property
    def spec(self) -> SourceKind:
        return SOURCE_KINDS[self.kind]

    def parameter_units(self) -> dict[str, str]:
        """Public name -> unit of every parameter this source could have (estimated or not): its
        biases, its extra parameters and its delay."""
        k = self.spec
        names = zip(k.parameter_suffixes, k.parameter_units, strict=True)
        return {**{f'{self.name}_{b}': u for b, u in names}, f'{self.name}_delay': 's'}


def source_parameter_units(sources: tuple[SourceOptions, ...]) -> dict[str, str]:
    """Public name -> unit of every source bias of these sources."""
    out: dict[str, str] = {}
    for s in sources:
        out.update(s.parameter_units())
    return out


@dataclass(frozen=True)
class SolverOptions:
    """Gauss-Newton / quasi-linearization control (paper Eq. 17 with Levenberg-Marquardt damping)."""

    max_iterations: int = 30
    cost_tolerance: float = 1e-9  # stop when the relative cost decrease is below this ...
    step_tolerance: float = 1e-6  # ... and every step is below this many of its standard errors
    initial_damping: float = 1e-3  # Levenberg-Marquardt lambda, relative to diag of the information
    condition_limit: float = 1e12  # information matrix condition number above which we refuse
    uncertainty: str = 'process_noise'  # | cramer_rao | coloured | process_noise_coloured (core.estimator)
    robust: str = 'none'  # 'none' | 'huber' | 'tukey': iteratively reweighted least squares (core.weighting)
    robust_tuning: float = 0.0  # c in robust scales; 0 = 1.345 (huber) / 4.685 (tukey)
    robust_window: float = 0.0  # s: also test the local mean residual over this window (0 = per sample)
    robust_scale: str = 'mad'  # 'mad' (robust residual scale per component) or 'sigma' (the sigma in use)
    noise: str = 'config'  # 'config' (the sigmas given) or 'estimated' (maximum-likelihood, from residuals)
    weight_tolerance: float = 1e-3  # reweighting converged: no robust factor / noise variance moves more


GAP_POLICIES = ('bridge', 'error', 'split', 'segment')
#: bias_model 'auto' walks the biases from this many linked segments on (a walk density is then estimable).
AUTO_WALK_LINKS = 10


@dataclass(frozen=True)
class RepairOptions:
    """How recorded data are cleaned before the estimate (``core.repair``); see docs/bad-input.md.

    max_bad_fraction: most samples per topic that may be dropped or re-sorted (non-finite, duplicate
    or backwards stamps) before the topic is refused. clock_jump (s): a stamp this far behind its
    predecessor is a clock jump, not a reordering. accel_range (m/s^2), gyro_range (rad/s): the IMU's
    measuring range, a sample at or beyond it is saturated and dropped; 0 = the physical default of
    ``core.plausibility`` (16 g, 2000 deg/s: a sample beyond it is implausible and dropped). gap_factor: an
    IMU interval longer than this many times the local sample interval is a gap. gap_policy: bridge
    (interpolate across gaps up to max_bridge s), error, split (estimate the longest gap-free part), or
    segment (keep every part: each gap starts a new, unlinked segment of multiple shooting). The
    plausibility limits (``core.plausibility``): max_speed (m/s) of the air data, outlier_distance (m)
    of a position from the track (0 = not checked), max_rotation_step (rad) of the body between two IMU
    samples (an error beyond it; a warning beyond ``plausibility.CAREFUL_ROTATION_STEP``; 0 = not checked).
    """

    max_bad_fraction: float = 0.01
    clock_jump: float = 1.0
    accel_range: float = 0.0
    gyro_range: float = 0.0
    gap_factor: float = 5.0
    gap_policy: str = 'bridge'
    max_bridge: float = 0.5
    max_speed: float = 1000.0
    outlier_distance: float = 100.0
    max_rotation_step: float = 0.05


@dataclass(frozen=True)
class SegmentOptions:
    """Multiple shooting (``core.segments``): how the record is split and how the biases link.

    length: s per segment; 0 = automatic: one segment (the paper's method) for records up to
    ``auto_single`` s, segments of ``auto_length`` s beyond, halved while the fit cannot follow the IMU
    drift, down to ``min_length`` (``core.estimator``). bias_model: 'shared' (constant biases),
    'random_walk' (each segment its own, linked by the IMU's bias random walk) or 'auto' (random_walk
    from ``AUTO_WALK_LINKS`` linked segments on, where both walks are given). windows: manoeuvres as
    (start, end) s from the first
    IMU sample, estimated jointly with shared biases; () = the whole record.
    """

    length: float = 0.0
    auto_single: float = 90.0
    auto_length: float = 20.0
    bias_model: str = 'auto'
    min_length: float = 2.5
    windows: Windows = ()


@dataclass(frozen=True)
class EstimatorOptions:
    """All the estimator needs to know besides the data.

    fixed: public parameter names held at their initial guess. initial_guess: public name -> value,
    overriding the guess derived from the data. prior: public name -> (value, sigma) (paper's Q, gamma_0).
    window: (start, end) s from the first IMU sample, or None for the whole record.
    sources: the additional measurement sources, in config order. map_origin: (lat deg, lon deg,
    ellipsoidal height m) of the map frame for geodetic sources, or None = the first GNSS fix (used by
    ``geodesy.localize`` before the core sees the record).
    """

    imu: ImuOptions = field(default_factory=ImuOptions)
    pose: PoseOptions = field(default_factory=PoseOptions)
    air_data: AirDataOptions = field(default_factory=AirDataOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    segments: SegmentOptions = field(default_factory=SegmentOptions)
    fixed: tuple[str, ...] = ()
    initial_guess: dict[str, float] = field(default_factory=dict)
    prior: dict[str, tuple[float, float]] = field(default_factory=dict)
    window: tuple[float, float] | None = None
    gravity: float = 9.80665  # m/s^2
    sources: tuple[SourceOptions, ...] = ()
    map_origin: tuple[float, float, float] | None = None
    repair: RepairOptions = field(default_factory=RepairOptions)


#: Every public parameter name with its unit. Initial conditions are at the first IMU sample of the
#: window; biases follow bias = measured - true. Which of the pose attitude names exist depends on the
#: attitude model: roll/pitch/yaw_bias for ``euler``, misalignment_x/y/z for ``misalignment``.
PARAMETER_UNITS: dict[str, str] = {
    'x0': 'm', 'y0': 'm', 'z0': 'm',  # ENU position
    'vx0': 'm/s', 'vy0': 'm/s', 'vz0': 'm/s',  # inertial velocity, body FLU
    'roll0': 'rad', 'pitch0': 'rad', 'yaw0': 'rad',  # ROS roll, pitch, yaw (Z-Y-X of FLU in ENU)
    'accel_bias_x': 'm/s^2', 'accel_bias_y': 'm/s^2', 'accel_bias_z': 'm/s^2',  # body FLU
    'gyro_bias_x': 'rad/s', 'gyro_bias_y': 'rad/s', 'gyro_bias_z': 'rad/s',  # body FLU
    **{f'{triad}_scale_{a}': '-' for triad in ('accel', 'gyro') for a in 'xyz'},  # measured = (1 + s) true
    **{f'{triad}_misalignment_{e}': '-' for triad in ('accel', 'gyro')
       for e in ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')},  # measured axis i reads S_ij of true axis j, FLU
    'platform_drift_x': 'rad/s', 'platform_drift_y': 'rad/s', 'platform_drift_z': 'rad/s',  # platform mode
    'pose_position_bias_x': 'm', 'pose_position_bias_y': 'm', 'pose_position_bias_z': 'm',  # ENU
    'pose_roll_bias': 'rad', 'pose_pitch_bias': 'rad', 'pose_yaw_bias': 'rad',  # euler model
    'pose_misalignment_x': 'rad', 'pose_misalignment_y': 'rad', 'pose_misalignment_z': 'rad',  # FLU rotvec
    'air_data_bias_x': 'm/s', 'air_data_bias_y': 'm/s', 'air_data_bias_z': 'm/s',  # body FLU
    'air_data_scale_x': '-', 'air_data_scale_y': '-', 'air_data_scale_z': '-',  # velocity encoding
    'air_data_airspeed_bias': 'm/s', 'air_data_alpha_bias': 'rad', 'air_data_beta_bias': 'rad',  # vanes
    'air_data_airspeed_scale': '-', 'air_data_alpha_scale': '-', 'air_data_beta_scale': '-',  # upwash ...
    'wind_x': 'm/s', 'wind_y': 'm/s', 'wind_z': 'm/s',  # constant wind, ENU (air-mass velocity)
    'pose_delay': 's', 'air_data_delay': 's',  # stamp minus true time (> 0: the source lags)
}
PARAMETER_NAMES: tuple[str, ...] = tuple(PARAMETER_UNITS)


#: Largest standard error at which a calibration term still means something (public units): beyond it
#: the flight did not excite the term and the estimate is reported as weakly identified.
_PLAUSIBLE = (
    (('accel_scale_', 'gyro_scale_', 'accel_misalignment_', 'gyro_misalignment_'), 0.02),
    (('air_data_scale_', 'air_data_airspeed_scale', 'air_data_alpha_scale', 'air_data_beta_scale'), 0.1),
    (('air_data_alpha_bias', 'air_data_beta_bias'), 0.035),  # 2 deg
    (('wind_',), 2.0),  # m/s
    (('_delay',), 0.1),  # s
)


def plausible_magnitude(name: str) -> float | None:
    """The standard error beyond which a calibration term is weakly identified, or None (no limit)."""
    for patterns, limit in _PLAUSIBLE:
        if any(name.startswith(pat) or (pat.startswith('_') and name.endswith(pat)) for pat in patterns):
            return limit
    return None


def parameter_names_help() -> str:
    """The public parameter names, for error messages and docs/configuration.md."""
    return ', '.join(PARAMETER_NAMES)
