"""Sensors of each scenario and what they record: rates, biases, noise, further errors, sampled streams.

The sensors add constant biases (bias = measured - true, drawn around nominal values per seed) and
white noise (per-sample sigma = density * sqrt(rate)); pose and air data are sampled at their own
rates, a few ms off the IMU clock. Air data = R^T (v_n - wind_n) + bias + noise. ``SensorErrors`` adds
scale factors, misalignments, air-data encodings and delays. ``SENSORS`` holds every scenario's
numbers (1-sigma), ``ERRORS`` the further errors a scenario simulates by default, ``MULTI_SOURCES`` the
additional sources of ``multi_source``; the functions turn a true ``sim.kinematics.State`` into the
``core.records`` series a bag holds (ROS frames).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

from flight_state_estimator.core.atmosphere import pressure_at
from flight_state_estimator.core.records import AirDataSeries, ImuSeries, PoseSeries, SourceSeries

from .kinematics import State, specific_force

EPOCH = 1_700_000_004.0  # s, header stamp of the first IMU sample
BIAS_SPREAD = 0.2  # biases are drawn as nominal * (1 + 0.2 N(0, 1)) per component
_DEG = math.pi / 180.0


OFF_DIAGONAL = ('xy', 'xz', 'yx', 'yz', 'zx', 'zy')


@dataclass(frozen=True)
class SensorErrors:
    """Sensor errors beyond biases and noise (ROS frames; zero = none), as the estimator models them.

    IMU triads: measured = (I + S) true + bias + noise, S = diag(scale) + off-diagonal misalignment
    (order xy, xz, yx, yz, zx, zy: measured axis i reading true axis j, body FLU). Air data in
    ``air_data_encoding`` (velocity | airspeed_angles | airspeed), per component measured = (1 + scale)
    true + bias + noise. Delays: a stream stamped t measured the truth at t - delay (s).
    """

    accel_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_misalignment: tuple[float, ...] = (0.0,) * 6
    gyro_misalignment: tuple[float, ...] = (0.0,) * 6
    air_data_encoding: str = 'velocity'
    air_data_scale: tuple[float, float, float] = (0.0, 0.0, 0.0)
    air_data_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pose_delay: float = 0.0
    air_data_delay: float = 0.0

    def imu_matrix(self, triad: str) -> np.ndarray:
        """I + S of the 'accel' or 'gyro' triad, body FLU."""
        S = np.diag(getattr(self, f'{triad}_scale'))
        for (i, j), value in zip(((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)),
                                 getattr(self, f'{triad}_misalignment'), strict=True):
            S[i, j] = value
        return np.eye(3) + S


# ----------------------------------------------------------------------------------------------
# Scenarios: sensors
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Sensors:
    """Sensor suite of a scenario (nominal biases; the simulation draws around them per seed).

    Rates Hz; offsets s after the IMU clock; biases and sigmas in SI units, FLU / ENU / ROS angles;
    a sigma of 0 means the component is not measured (written as 0).
    """

    imu_rate: float
    accel_bias: tuple[float, float, float]  # m/s^2 FLU
    gyro_bias: tuple[float, float, float]  # rad/s FLU
    accel_noise_density: float  # m/s^2/sqrt(Hz)
    gyro_noise_density: float  # rad/s/sqrt(Hz)
    pose_rate: float
    position_sigma: tuple[float, float, float]  # m ENU
    attitude_model: str  # 'euler' or 'misalignment'
    attitude_bias: tuple[float, float, float]  # rad: roll, pitch, yaw or FLU rotation vector
    attitude_sigma: tuple[float, float, float]  # rad
    air_rate: float
    air_sigma: tuple[float, float, float]  # m/s FLU
    pose_offset: float = 0.003
    air_offset: float = 0.007
    platform_tilt: tuple[float, float, float] | None = None  # rad ROS rpy of the platform at tau = 0
    platform_drift: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, platform FLU axes
    gyro_bias_drift: float = 0.0  # rad/s/sqrt(s), random walk of the gyro bias; 0 = constant


def _deg3(x: float, y: float, z: float) -> tuple[float, float, float]:
    return (x * _DEG, y * _DEG, z * _DEG)


SENSORS: dict[str, Sensors] = {
    'xv5_transition': Sensors(
        imu_rate=100.0, accel_bias=(0.08, -0.12, 0.10), gyro_bias=_deg3(0.15, -0.25, 0.20),
        # Instrumentation-grade rate gyros (0.34 deg/sqrt(h) angle random walk), 200 ug/sqrt(Hz).
        accel_noise_density=0.002, gyro_noise_density=0.0001,
        pose_rate=20.0, position_sigma=(0.6, 0.6, 0.6), attitude_model='euler',
        attitude_bias=_deg3(1.0, -0.7, 0.0), attitude_sigma=_deg3(0.2, 0.2, 0.0),
        air_rate=20.0, air_sigma=(0.3, 0.3, 0.3)),
    'wake_vortex': Sensors(
        imu_rate=100.0, accel_bias=(-0.06, 0.09, -0.11), gyro_bias=_deg3(-0.20, 0.12, 0.18),
        accel_noise_density=0.003, gyro_noise_density=0.0005,
        pose_rate=50.0, position_sigma=(0.0, 0.0, 0.0), attitude_model='euler',
        attitude_bias=_deg3(0.8, -0.6, 0.9), attitude_sigma=_deg3(0.2, 0.2, 0.2),
        air_rate=50.0, air_sigma=(0.3, 0.3, 0.3)),
    'gnss_ahrs': Sensors(
        imu_rate=200.0, accel_bias=(0.12, -0.07, 0.18), gyro_bias=_deg3(0.30, -0.45, 0.25),
        accel_noise_density=0.002, gyro_noise_density=0.0003,
        pose_rate=10.0, position_sigma=(1.5, 1.5, 2.5), attitude_model='misalignment',
        attitude_bias=_deg3(0.5, -0.8, 1.5), attitude_sigma=_deg3(0.3, 0.3, 1.0),
        air_rate=20.0, air_sigma=(0.3, 0.3, 0.3)),
    'calibration': Sensors(
        imu_rate=200.0, accel_bias=(0.12, -0.07, 0.18), gyro_bias=_deg3(0.30, -0.45, 0.25),
        accel_noise_density=0.002, gyro_noise_density=0.0003,
        pose_rate=10.0, position_sigma=(0.5, 0.5, 0.8), attitude_model='misalignment',
        attitude_bias=_deg3(0.5, -0.8, 1.5), attitude_sigma=_deg3(0.2, 0.2, 0.5),
        air_rate=20.0, air_sigma=(0.3, 0.3 * _DEG, 0.3 * _DEG)),
    'platform': Sensors(
        imu_rate=100.0, accel_bias=(0.0, 0.0, 0.10), gyro_bias=(0.0, 0.0, 0.0),
        accel_noise_density=0.002, gyro_noise_density=0.0,
        pose_rate=20.0, position_sigma=(0.6, 0.6, 0.6), attitude_model='euler',
        attitude_bias=(0.0, 0.0, 0.0), attitude_sigma=(0.0, 0.0, 0.0),
        air_rate=20.0, air_sigma=(0.3, 0.3, 0.3),
        platform_tilt=_deg3(0.3, -0.2, 0.0), platform_drift=_deg3(0.010, -0.015, 0.020)),
    'long_flight': Sensors(
        imu_rate=100.0, accel_bias=(0.12, -0.07, 0.18), gyro_bias=_deg3(0.30, -0.45, 0.25),
        accel_noise_density=0.002, gyro_noise_density=0.0003,
        pose_rate=5.0, position_sigma=(1.5, 1.5, 2.5), attitude_model='misalignment',
        attitude_bias=_deg3(0.5, -0.8, 1.5), attitude_sigma=_deg3(0.3, 0.3, 1.0),
        air_rate=50.0, air_sigma=(0.3, 0.3, 0.3), gyro_bias_drift=2e-6),
}

#: Sensor errors each scenario simulates by default (``simulate(errors=...)`` replaces them).
ERRORS: dict[str, SensorErrors] = {
    'calibration': SensorErrors(
        gyro_scale=(0.02, -0.01, 0.015), air_data_encoding='airspeed_angles',
        air_data_scale=(0.03, 0.10, 0.0), air_data_bias=(0.0, 1.0 * _DEG, -0.5 * _DEG),
        pose_delay=0.1, air_data_delay=0.15),
}

SENSORS['multi_source'] = Sensors(
    imu_rate=100.0, accel_bias=(0.06, -0.09, 0.08), gyro_bias=_deg3(0.12, -0.18, 0.15),
    accel_noise_density=0.002, gyro_noise_density=0.0001,
    # no /pose; the attitude_* numbers are the AHRS in the Imu messages
    pose_rate=10.0, position_sigma=(0.0, 0.0, 0.0), attitude_model='misalignment',
    attitude_bias=_deg3(0.5, -0.8, 1.5), attitude_sigma=_deg3(0.3, 0.3, 1.0),
    air_rate=20.0, air_sigma=(0.3, 0.3, 0.3))


#: WGS-84 (lat deg, lon deg, ellipsoidal height m) of the map origin of ``multi_source``; the airfield is
#: at 400 m above mean sea level there, QNH 1018 hPa.
MULTI_SOURCE_ORIGIN = (47.2, 8.5, 450.0)
MULTI_SOURCE_QNH = 101800.0  # Pa
MULTI_SOURCE_ORIGIN_ALTITUDE = 400.0  # m above mean sea level


@dataclass(frozen=True)
class SourceSensor:
    """One additional source of ``multi_source`` (as configured in config/multi_source.yaml).

    sigma and nominal bias per component (``core.options.SOURCE_KINDS``); biases are drawn around the
    nominal values (zero stays zero); lever_arm m body FLU; site m map ENU (radar).
    """

    name: str
    kind: str
    rate: float
    offset: float
    sigma: tuple[float, ...]
    bias: tuple[float, ...]
    lever_arm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    site: tuple[float, float, float] = (0.0, 0.0, 0.0)


MULTI_SOURCES = (
    SourceSensor('radar_a', 'radar', 20.0, 0.004, (3.0, 0.5e-3, 0.5e-3), (8.0, 2.0e-3, -1.5e-3),
                 site=(-1200.0, -900.0, 15.0)),
    SourceSensor('radar_b', 'radar', 10.0, 0.006, (2.0, 0.8e-3, 0.8e-3), (-6.0, -3.0e-3, 1.0e-3),
                 site=(1500.0, 600.0, 40.0)),
    SourceSensor('baro', 'baro', 25.0, 0.002, (0.5,), (12.0,)),
    SourceSensor('radalt', 'altitude', 20.0, 0.008, (0.3,), (0.4,), lever_arm=(0.2, 0.0, -0.4)),
    SourceSensor('gnss', 'navsatfix', 5.0, 0.009, (1.5, 1.5, 2.5), (0.0, 0.0, 0.0),
                 lever_arm=(0.3, 0.0, 0.25)),
)


@dataclass
class Biases:
    """Biases drawn for one flight (bias = measured - true)."""

    accel: np.ndarray
    gyro: np.ndarray
    attitude: np.ndarray
    position: np.ndarray
    air: np.ndarray


def draw_biases(sensors: Sensors, rng: np.random.Generator) -> Biases:
    def around(nominal: tuple[float, float, float]) -> np.ndarray:
        nominal_a = np.asarray(nominal, dtype=float)
        return nominal_a * (1.0 + BIAS_SPREAD * rng.standard_normal(3))

    return Biases(accel=around(sensors.accel_bias), gyro=around(sensors.gyro_bias),
                  attitude=around(sensors.attitude_bias), position=np.zeros(3), air=np.zeros(3))


def stream_times(rate: float, offset: float, duration: float) -> np.ndarray:
    """tau of a stream sampled at ``rate`` Hz from ``offset`` s up to ``duration`` s inclusive."""
    n = math.floor((duration - offset) * rate + 1e-9) + 1
    return offset + np.arange(n) / rate


def gyro_bias_drift(tau: np.ndarray, sensors: Sensors, rng: np.random.Generator) -> np.ndarray | None:
    """(N, 3) rad/s random walk of the gyro bias from 0 at the first sample, or None if it is constant."""
    if sensors.gyro_bias_drift == 0.0:
        return None
    steps = rng.standard_normal((tau.size, 3)) * sensors.gyro_bias_drift
    steps[0] = 0.0
    steps[1:] *= np.sqrt(np.diff(tau))[:, None]
    return np.cumsum(steps, axis=0)


def imu_series(state: State, sensors: Sensors, biases: Biases, errors: SensorErrors,
               rng: np.random.Generator, drift: np.ndarray | None = None) -> ImuSeries:
    n = state.tau.size
    root_rate = math.sqrt(sensors.imu_rate)
    accel = (state.specific_force_b @ errors.imu_matrix('accel').T + biases.accel
             + sensors.accel_noise_density * root_rate * rng.standard_normal((n, 3)))
    gyro = (state.omega_b @ errors.imu_matrix('gyro').T + biases.gyro
            + sensors.gyro_noise_density * root_rate * rng.standard_normal((n, 3)))
    if drift is not None:
        gyro += drift
    if sensors.platform_tilt is not None:
        gyro = np.zeros((n, 3))  # the platform's rates are not measured
    return ImuSeries(t=EPOCH + state.tau, angular_velocity=gyro, linear_acceleration=accel)


def on_platform(state: State, sensors: Sensors) -> State:
    """The platform's motion instead of the aircraft's: R_p(tau) = R_p0 Exp(gamma tau) (constant rates
    gamma in platform FLU axes), same path; its accelerometers read R_p^T (a_n - g_n)."""
    r0 = Rotation.from_euler('ZYX', np.asarray(sensors.platform_tilt)[::-1])
    gamma = np.asarray(sensors.platform_drift)
    rotation = r0 * Rotation.from_rotvec(state.tau[:, None] * gamma)
    return State(tau=state.tau, position=state.position, velocity_enu=state.velocity_enu,
                 acceleration_enu=state.acceleration_enu, rpy=rotation.as_euler('ZYX')[:, ::-1],
                 rotation=rotation, omega_b=np.broadcast_to(gamma, (state.tau.size, 3)).copy(),
                 specific_force_b=specific_force(rotation, state.acceleration_enu),
                 velocity_b=rotation.inv().apply(state.velocity_enu))


def measured_orientation(state: State, sensors: Sensors, biases: Biases,
                         rng: np.random.Generator) -> np.ndarray:
    """Measured xyzw quaternions: Euler offsets (vertical gyro) or a body-frame misalignment (AHRS)."""
    sigma = np.asarray(sensors.attitude_sigma)
    noise = sigma * rng.standard_normal((state.tau.size, 3))
    if sensors.attitude_model == 'misalignment':
        measured = state.rotation * Rotation.from_rotvec(biases.attitude) * Rotation.from_rotvec(noise)
        return measured.as_quat()
    rpy = np.where(sigma > 0.0, state.rpy + biases.attitude + noise, 0.0)
    return Rotation.from_euler('ZYX', rpy[:, ::-1]).as_quat()


def pose_series(state: State, stamps: np.ndarray, sensors: Sensors, biases: Biases,
                rng: np.random.Generator) -> PoseSeries:
    sigma = np.asarray(sensors.position_sigma)
    noise = sigma * rng.standard_normal((state.tau.size, 3))
    position = np.where(sigma > 0.0, state.position + biases.position + noise, 0.0)
    orientation = measured_orientation(state, sensors, biases, rng)
    return PoseSeries(t=EPOCH + stamps, position=position, orientation=orientation)


def air_series(state: State, stamps: np.ndarray, wind: np.ndarray, sensors: Sensors, biases: Biases,
               errors: SensorErrors, rng: np.random.Generator) -> AirDataSeries:
    """Air data in ``errors.air_data_encoding``: body FLU velocity relative to the air, or (true
    airspeed, alpha = atan2(w, u), beta = asin(v / V)) of it in body FRD, or airspeed alone."""
    relative = state.rotation.inv().apply(state.velocity_enu - wind)
    if errors.air_data_encoding == 'velocity':
        true = relative
    else:
        u, v, w = relative[:, 0], -relative[:, 1], -relative[:, 2]
        speed = np.linalg.norm(relative, axis=1)
        true = np.column_stack([speed, np.arctan2(w, u), np.arcsin(v / speed)])
        if errors.air_data_encoding == 'airspeed':
            true[:, 1:] = 0.0
    noise = np.asarray(sensors.air_sigma) * rng.standard_normal((state.tau.size, 3))
    bias = biases.air + np.asarray(errors.air_data_bias)
    measured = (1.0 + np.asarray(errors.air_data_scale)) * true + bias + noise
    if errors.air_data_encoding == 'airspeed':
        measured[:, 1:] = 0.0
    return AirDataSeries(t=EPOCH + stamps, velocity=measured)


def source_truth(sensor: SourceSensor, state: State) -> np.ndarray:
    """(M, d) what a perfect sensor of this kind reads (radar azimuth unwrapped; altitudes in m)."""
    antenna = state.position + state.rotation.apply(np.asarray(sensor.lever_arm))  # ENU
    if sensor.kind == 'radar':
        d = antenna - np.asarray(sensor.site)
        horizontal = np.hypot(d[:, 0], d[:, 1])
        return np.column_stack([np.linalg.norm(d, axis=1), np.arctan2(d[:, 0], d[:, 1]),
                                np.arctan2(d[:, 2], horizontal)])
    if sensor.kind == 'baro':
        return (antenna[:, 2] + MULTI_SOURCE_ORIGIN_ALTITUDE)[:, None]
    if sensor.kind == 'altitude':
        return antenna[:, 2:3]  # above the runway plane at ENU z = 0
    return antenna


def source_record(sensor: SourceSensor, t: np.ndarray, measured: np.ndarray) -> SourceSeries:
    """The recorded stream: radar azimuth in [0, 2 pi), baro as static pressure, GNSS as WGS-84."""
    topic = f'/{sensor.name}'
    if sensor.kind == 'radar':
        data = {'range': measured[:, 0], 'azimuth': np.mod(measured[:, 1], 2.0 * math.pi),
                'elevation': measured[:, 2]}
    elif sensor.kind == 'baro':
        data = {'fluid_pressure': pressure_at(measured[:, 0], MULTI_SOURCE_QNH)}
    elif sensor.kind == 'altitude':
        data = {'range': measured[:, 0], 'min_range': np.zeros(t.size), 'max_range': np.full(t.size, 1500.0)}
    else:
        e, n, u = measured.T
        lat, lon, h = pymap3d.enu2geodetic(e, n, u, *MULTI_SOURCE_ORIGIN)
        covariance = np.tile(np.diag(np.square(sensor.sigma)), (t.size, 1, 1))
        data = {'latitude': np.asarray(lat), 'longitude': np.asarray(lon), 'altitude': np.asarray(h),
                'position_covariance': covariance, 'covariance_known': np.ones(t.size)}
    arrays = {k: np.asarray(v, float) for k, v in data.items()}
    return SourceSeries(sensor.name, sensor.kind, topic, t, arrays,
                        frame_id=sensor.name if sensor.kind != 'navsatfix' else 'gnss_antenna')
