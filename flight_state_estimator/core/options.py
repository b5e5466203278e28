"""What the estimator is asked to do: the core's view of the configuration (no file formats here).

``flight_state_estimator.params`` turns the YAML / ROS parameters into an ``EstimatorOptions`` after
validating every key; the core only reads these dataclasses. Each field is the config key its class
names (``ImuOptions.mode`` = ``imu.mode``); what a key means, its unit and default are written once, in
the schema (``params.schema``, listed by ``fse config --keys`` and docs/configuration.md), so the
comments here say only what a field is. Units and frames are ROS ones (FLU body, ENU world, rad, m, s);
attitude sigmas and biases are ROS roll, pitch, yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, TypedDict

__all__ = [
    'AirDataOptions',
    'EstimatorOptions',
    'ImuOptions',
    'PoseOptions',
    'RepairOptions',
    'SIGMA_FLOOR',
    'SOURCE_KINDS',
    'SegmentOptions',
    'setting',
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
    """The IMU's error model and noise: the keys ``imu.<field>``.

    Error model per triad (body FLU): measured = (I + S) true + bias, S = diag(scale) + cross-coupling
    (``<triad>_misalignment_<i><j>``: measured axis i reading true axis j; ``MISALIGNMENT_ELEMENTS``).
    """

    estimate_accel_bias: Flags3 = (True, True, True)  # estimated bias components, x, y, z
    estimate_gyro_bias: Flags3 = (True, True, True)  # (platform mode: the drift rates)
    accel_noise_density: float = 0.0  # m/s^2/sqrt(Hz); 0 = estimated (core.noise_estimation)
    gyro_noise_density: float = 0.0  # rad/s/sqrt(Hz); 0 = estimated
    estimate_accel_scale: Flags3 = (False, False, False)  # estimated scale factors, x, y, z
    estimate_gyro_scale: Flags3 = (False, False, False)
    estimate_accel_misalignment: tuple[bool, ...] = ()  # 3 or 6 cross-coupling flags, or none
    estimate_gyro_misalignment: tuple[bool, ...] = ()
    mode: str = 'strapdown'  # or 'platform' (the paper's inertial platform)
    accel_bias_random_walk: float = 0.0  # m/s^2/sqrt(s); 0 = unknown
    gyro_bias_random_walk: float = 0.0  # rad/s/sqrt(s); 0 = unknown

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
    """The PoseStamped source, position (ENU) and attitude (roll, pitch, yaw): the keys ``pose.<field>``.

    A sigma of 0 means the component is not measured.
    """

    position_sigma: Vec3 = (0.0, 0.0, 0.0)  # m, ENU x, y, z
    estimate_position_bias: Flags3 = (False, False, False)
    attitude_sigma: Vec3 = (0.0, 0.0, 0.0)  # rad, roll, pitch, yaw
    attitude_model: str = 'euler'  # or 'misalignment' (AHRS: a small constant rotation)
    estimate_attitude_bias: Flags3 = (True, True, True)
    zero_weight_windows: Windows = ()  # (start, end) s from the first IMU sample
    robust_position: bool = True  # take part in solver.robust weighting
    robust_attitude: bool = True
    estimate_delay: bool = False  # the parameter pose_delay


@dataclass(frozen=True)
class AirDataOptions:
    """The air-data source, a Vector3Stamped in one of three encodings (``core.measurements``): the keys
    ``air_data.<field>``.

    sigma, estimate_bias and estimate_scale are per component of the encoding; sigma 0 = not fitted.
    """

    sigma: Vec3 = (0.0, 0.0, 0.0)  # per component of the encoding
    estimate_bias: Flags3 = (False, False, False)
    encoding: str = 'velocity'  # or 'airspeed_angles', 'airspeed'
    estimate_scale: Flags3 = (False, False, False)
    estimate_wind: Flags3 = (False, False, False)  # a constant wind, ENU x, y, z
    zero_weight_windows: Windows = ()  # (start, end) s from the first IMU sample
    robust: bool = True  # take part in solver.robust weighting
    estimate_delay: bool = False  # the parameter air_data_delay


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
    """One additional measurement source: the keys ``sources.<name>.<field>`` (``kind`` = ``type``).

    Per-component fields follow ``SourceKind.components`` of its kind; ROS frames and SI units.
    """

    name: str  # the name in sources.names
    kind: str  # a SOURCE_KINDS name
    topic: str
    sigma: tuple[float, ...]  # per component; 0 = not measured
    estimate_bias: tuple[bool, ...]  # per component
    sigma_from_covariance: bool = False
    zero_weight_windows: Windows = ()  # (start, end) s from the first IMU sample
    lever_arm: Vec3 = (0.0, 0.0, 0.0)  # m, body FLU, IMU to the antenna / reflector
    site: Vec3 | None = None  # m, map ENU (radar)
    site_geodetic: Vec3 | None = None  # lat deg, lon deg, height m, until geodesy.localize converts it
    reference_pressure: float = STANDARD_PRESSURE  # Pa (baro)
    origin_altitude: float = 0.0  # m (baro)
    ground_height: float = 0.0  # m, ENU z (altitude)
    estimate_delay: bool = False  # the parameter <name>_delay
    delay: float = 0.0  # s, known, taken off the stamps
    declination: float = 0.0  # rad (magnetometer)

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
    """Gauss-Newton / quasi-linearization control (paper Eq. 17 with Levenberg-Marquardt damping): the
    keys ``solver.<field>`` (``core.solver``)."""

    max_iterations: int = 30
    cost_tolerance: float = 1e-9  # relative cost decrease (core.solver: this or step_tolerance)
    step_tolerance: float = 1e-6  # largest step, in standard errors
    initial_damping: float = 1e-3  # Levenberg-Marquardt lambda, relative to diag of the information
    condition_limit: float = 1e12  # information-matrix condition number
    uncertainty: str = 'process_noise'  # | cramer_rao | coloured | process_noise_coloured (core.error_bars)
    robust: str = 'none'  # | huber | tukey (core.weighting)
    robust_tuning: float = 0.0  # c, in robust scales
    robust_window: float = 0.0  # s
    robust_scale: str = 'mad'  # | sigma
    noise: str = 'config'  # | estimated
    weight_tolerance: float = 1e-3  # robust factor / noise variance change
    holdout_check: str = 'auto'  # | on | off: refit without the fixes of 5 windows (core.holdout)


GAP_POLICIES = ('bridge', 'error', 'split', 'segment')
#: bias_model 'auto' walks the biases from this many linked segments on (a walk density is then estimable).
AUTO_WALK_LINKS = 10


@dataclass(frozen=True)
class RepairOptions:
    """How recorded data are cleaned and checked before the estimate (``core.repair``,
    ``core.plausibility``; docs/bad-input.md): each field's config key is beside it."""

    max_bad_fraction: float = 0.01  # input.max_bad_fraction: share of a topic's samples repaired
    clock_jump: float = 1.0  # input.clock_jump, s
    accel_range: float = 0.0  # imu.accel_range, m/s^2; 0 = the plausibility default
    gyro_range: float = 0.0  # imu.gyro_range, rad/s; 0 = the plausibility default
    gap_factor: float = 5.0  # imu.gap_factor, times the local sample interval
    gap_policy: str = 'bridge'  # imu.gap_policy: one of GAP_POLICIES
    max_bridge: float = 0.5  # imu.max_bridge, s
    max_speed: float = 1000.0  # air_data.max_speed, m/s
    outlier_distance: float = 100.0  # input.outlier_distance, m; 0 = not checked
    max_rotation_step: float = 0.05  # imu.max_rotation_step, rad; 0 = not checked


@dataclass(frozen=True)
class SegmentOptions:
    """Multiple shooting (``core.segments``), how the record is split and how the biases link: the keys
    ``segments.<field>``."""

    length: float = 0.0  # s per segment; 0 = automatic (core.estimator)
    auto_single: float = 90.0  # s
    auto_length: float = 20.0  # s
    bias_model: str = 'auto'  # | shared | random_walk ('auto': from AUTO_WALK_LINKS linked segments on)
    min_length: float = 2.5  # s
    windows: Windows = ()  # manoeuvres, (start, end) s from the first IMU sample; () = the whole record


@dataclass(frozen=True)
class EstimatorOptions:
    """All the estimator needs to know besides the data; the config key of each field is beside it.

    map_origin is used by ``geodesy.localize`` before the core sees the record.
    """

    imu: ImuOptions = field(default_factory=ImuOptions)
    pose: PoseOptions = field(default_factory=PoseOptions)
    air_data: AirDataOptions = field(default_factory=AirDataOptions)
    solver: SolverOptions = field(default_factory=SolverOptions)
    segments: SegmentOptions = field(default_factory=SegmentOptions)
    fixed: tuple[str, ...] = ()  # parameters.fixed: public parameter names
    initial_guess: dict[str, float] = field(default_factory=dict)  # initial_guess.<name>
    prior: dict[str, tuple[float, float]] = field(default_factory=dict)  # prior.<name>: (value, sigma)
    window: tuple[float, float] | None = None  # window.start, window.end, s; None = the whole record
    gravity: float = 9.80665  # gravity, m/s^2
    sources: tuple[SourceOptions, ...] = ()  # sources.names, in that order
    map_origin: tuple[float, float, float] | None = None  # sources.map_origin; None = the first GNSS fix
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


def setting(options: EstimatorOptions, key: str) -> Any:
    """The value of the configuration ``key`` (flat, as in docs/configuration.md) in ``options``: the
    sections imu, pose, air_data, solver, segments by field name, and sources.<name>.<field>; None for any
    other key (``params.settings`` builds each section from the keys ``<section>.<field>``)."""
    head, _, rest = key.partition('.')
    if head == 'sources':
        name, _, name_field = rest.partition('.')
        source = next((s for s in options.sources if s.name == name), None)
        return None if source is None else getattr(source, name_field, None)
    if head not in ('imu', 'pose', 'air_data', 'solver', 'segments'):
        return None
    return getattr(getattr(options, head), rest, None)
