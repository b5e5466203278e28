"""The simulator's front door: ``simulate(scenario, seed)`` -> ``SimulatedFlight``, and ``write_simulation``.

``simulate`` assembles a flight from the scenario's world (``sim.worlds``: true motion and air) and
sensors (``sim.sensors``: what they record), with the true value of every parameter the estimator can
fit beside it (``sim.truth.Truth``); ``write_simulation`` writes the bag and ``<bag>.truth.npz``, both
or neither. Scenarios (``sim.sensors.SENSORS`` holds every sensor number; sigmas are 1-sigma):

* ``xv5_transition``: the paper's XV-5 V/STOL transition to hover, 40 s, 25 m/s at 55 m -> hover at 3 m.
  IMU 100 Hz; /pose 20 Hz: radar x, y, z (0.6 m) + vertical gyro roll, pitch (0.2 deg, biases ~+1 and
  -0.7 deg; yaw not measured, 0 in the quaternion); air data 20 Hz (0.3 m/s) in a gusty 6 m/s headwind.
* ``wake_vortex``: the paper's Learjet probe, 30 s at 120 m/s and 3000 m, crossing the vortex pair of a
  large transport between about 12 s and 18 s. IMU 100 Hz; /pose 50 Hz: gyro roll, pitch, yaw (0.2 deg,
  biases 0.6-0.9 deg), position never measured (0); air data 50 Hz (0.3 m/s), calm air outside the wake.
* ``gnss_ahrs``: a fixed-wing drone, 120 s of figure-of-eight at 15 m/s airspeed, 30 deg bank, climbs.
  MEMS IMU 200 Hz; /pose 10 Hz: GNSS (1.5 m horizontal, 2.5 m vertical) + AHRS misaligned by the body
  rotation vector ~(0.5, -0.8, 1.5) deg (noise 0.3, 0.3, 1.0 deg about body x, y, z); air data 20 Hz.
* ``long_flight``: the same drone and figure-of-eight for long records (20 min nominal, up to 4 h): IMU
  100 Hz with gyro biases that drift (a random walk, 2e-6 rad/s/sqrt(s)); /pose 5 Hz (GNSS + AHRS as in
  ``gnss_ahrs``); air data 50 Hz; turbulence on a 10 ms grid, so an hour simulates in seconds and a few
  hundred MB. Its true ``gyro_bias_*`` parameters are the flight's mean bias; ``Truth.gyro_bias`` holds
  the bias at every IMU sample.
* ``calibration``: the ``gnss_ahrs`` eight with roll doublets (+/-25 deg), angle-of-attack and sideslip
  oscillations, in a steady 6 m/s wind without turbulence: an IMU with scale factors and cross-coupling,
  GNSS (0.5 m, 0.8 m vertical) 0.1 s late, AHRS (0.2 deg), and air data as true airspeed + vane angles
  with airspeed scale, upwash / sidewash factors and vane offsets, 0.15 s late (``SensorErrors``).
* ``platform``: the paper's inertial platform on the XV-5 path: a local-level platform that starts
  0.3 deg off level and drifts at constant rates (gamma_p, q, r ~ 0.01-0.02 deg/s); its accelerometers
  measure in platform axes, rates are not measured (zero in /imu); radar x, y, z (0.6 m). The truth
  attitude and body velocity are the platform's (the paper's interpretation of the states).
* ``multi_source``: the drone's figure-of-eight for 90 s, with no /pose but every source of
  ``config/multi_source.yaml`` (``sim.sensors.MULTI_SOURCES``): two tracking radars at different sites
  with their own range, azimuth and elevation biases, a barometric altimeter (FluidPressure, QNH
  1018 hPa, an altitude bias), a radio altimeter (Range, a small bias, lever arm), GNSS as NavSatFix
  about the WGS-84 map origin (``MULTI_SOURCE_ORIGIN``) with an antenna lever arm, and the IMU's own
  orientation (AHRS, misaligned). Instrumentation-grade IMU at 100 Hz.

Every scenario's truth lists the calibration parameters too (zero unless simulated; the wind is the
mean wind), and ``simulate(..., errors=SensorErrors(...))`` adds such errors to any scenario.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flight_state_estimator import outputs
from flight_state_estimator.bagio import write_input_bag
from flight_state_estimator.core.options import SOURCE_KINDS
from flight_state_estimator.core.records import FlightRecord, PoseSeries
from flight_state_estimator.errors import ConfigError

from .kinematics import State, evaluate
from .sensors import (
    BIAS_SPREAD,
    EPOCH,
    ERRORS,
    MULTI_SOURCES,
    OFF_DIAGONAL,
    SENSORS,
    Biases,
    SensorErrors,
    Sensors,
    air_series,
    draw_biases,
    gyro_bias_drift,
    imu_series,
    measured_orientation,
    on_platform,
    pose_series,
    source_record,
    source_truth,
    stream_times,
)
from .truth import SimulatedFlight, Truth, truth_path, write_truth_file
from .worlds import WORLDS, World

__all__ = ['SCENARIOS', 'simulate', 'write_simulation']

SCENARIOS: tuple[str, ...] = ('xv5_transition', 'wake_vortex', 'gnss_ahrs', 'multi_source', 'calibration',
                              'platform', 'long_flight')
_MAX_DURATION = 3600.0  # s
_DURATIONS: dict[str, tuple[float, float]] = {  # (nominal, minimum) s
    'xv5_transition': (40.0, 20.0), 'wake_vortex': (30.0, 20.0), 'gnss_ahrs': (120.0, 20.0),
    'multi_source': (90.0, 30.0), 'calibration': (120.0, 20.0), 'platform': (40.0, 20.0),
    'long_flight': (1200.0, 20.0),
}
_MAX_DURATIONS: dict[str, float] = {'long_flight': 4 * 3600.0}  # s; others: _MAX_DURATION


# ----------------------------------------------------------------------------------------------
# Truth tables
# ----------------------------------------------------------------------------------------------

def _xyz(prefix: str, values: np.ndarray) -> dict[str, float]:
    return {f'{prefix}_{axis}': float(v) for axis, v in zip('xyz', values, strict=True)}


def _true_parameters(state: State, sensors: Sensors, biases: Biases, errors: SensorErrors,
                     mean_wind: np.ndarray) -> dict[str, float]:
    """Every applicable public parameter (``core.options.PARAMETER_UNITS``) at the first IMU sample."""
    roll0, pitch0, yaw0 = state.rpy[0]
    params = {'x0': state.position[0, 0], 'y0': state.position[0, 1], 'z0': state.position[0, 2],
              'vx0': state.velocity_b[0, 0], 'vy0': state.velocity_b[0, 1], 'vz0': state.velocity_b[0, 2],
              'roll0': roll0, 'pitch0': pitch0, 'yaw0': (yaw0 + math.pi) % (2.0 * math.pi) - math.pi}
    params.update(_xyz('accel_bias', biases.accel))
    if sensors.platform_tilt is not None:
        params.update(_xyz('platform_drift', np.asarray(sensors.platform_drift)))
    else:
        params.update(_xyz('gyro_bias', biases.gyro))
        params.update(_xyz('gyro_scale', np.asarray(errors.gyro_scale)))
        params.update({f'gyro_misalignment_{e}': v for e, v in zip(OFF_DIAGONAL, errors.gyro_misalignment,
                                                                   strict=True)})
    params.update(_xyz('accel_scale', np.asarray(errors.accel_scale)))
    params.update({f'accel_misalignment_{e}': v for e, v in zip(OFF_DIAGONAL, errors.accel_misalignment,
                                                                strict=True)})
    params.update(_xyz('wind', mean_wind))
    params.update(pose_delay=errors.pose_delay, air_data_delay=errors.air_data_delay)
    if any(s > 0.0 for s in sensors.position_sigma):
        params.update(_xyz('pose_position_bias', biases.position))
    if sensors.attitude_model == 'misalignment':
        params.update(_xyz('pose_misalignment', biases.attitude))
    else:
        for name, sigma, bias in zip(('roll', 'pitch', 'yaw'), sensors.attitude_sigma, biases.attitude,
                                     strict=True):
            if sigma > 0.0:
                params[f'pose_{name}_bias'] = bias
    air_bias = biases.air + np.asarray(errors.air_data_bias)
    if errors.air_data_encoding == 'velocity':
        params.update(_xyz('air_data_bias', air_bias))
        params.update(_xyz('air_data_scale', np.asarray(errors.air_data_scale)))
    else:
        count = 3 if errors.air_data_encoding == 'airspeed_angles' else 1
        for name, bias, scale in list(zip(('airspeed', 'alpha', 'beta'), air_bias, errors.air_data_scale,
                                          strict=True))[:count]:
            params[f'air_data_{name}_bias'], params[f'air_data_{name}_scale'] = bias, scale
    return {k: float(v) for k, v in params.items()}


def _noise_levels(sensors: Sensors) -> dict[str, float]:
    noise = {'accel_noise_density': sensors.accel_noise_density,
             'gyro_noise_density': sensors.gyro_noise_density}
    noise.update(_xyz('pose_position_sigma', np.asarray(sensors.position_sigma)))
    noise.update(_xyz('pose_attitude_sigma', np.asarray(sensors.attitude_sigma)))
    noise.update(_xyz('air_data_sigma', np.asarray(sensors.air_sigma)))
    return {k: float(v) for k, v in noise.items()}


def _truth(state: State, air: State, air_stamps: np.ndarray, world: World, sensors: Sensors,
           biases: Biases, errors: SensorErrors, air_wind: np.ndarray,
           drift: np.ndarray | None = None) -> Truth:
    parameters = _true_parameters(state, sensors, biases, errors, world.mean_wind)
    gyro_bias = None
    if drift is not None:  # a drifting bias: the constant that fits it best is its mean
        gyro_bias = biases.gyro + drift
        parameters.update(_xyz('gyro_bias', gyro_bias.mean(axis=0)))
    return Truth(
        t=EPOCH + state.tau, position=state.position, orientation=state.rotation.as_quat(),
        velocity=state.velocity_b, velocity_enu=state.velocity_enu, angular_velocity=state.omega_b,
        wind=world.wind(state.tau, state.position), wind_t=EPOCH + air_stamps, wind_at_air_data=air_wind,
        parameters=parameters, noise=_noise_levels(sensors),
        wake_windows=[(float(a), float(b)) for a, b in world.wake_windows],
        specific_force=state.specific_force_b, attitude_model=sensors.attitude_model, gyro_bias=gyro_bias,
    )


# ----------------------------------------------------------------------------------------------
# Front door
# ----------------------------------------------------------------------------------------------

def _check_arguments(scenario: object, seed: object, duration: object) -> float:
    """Validate ``simulate``'s arguments; returns the duration in s."""
    if scenario not in SCENARIOS:
        raise ConfigError(f'scenario: unknown {scenario!r}; choose one of {", ".join(SCENARIOS)}')
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ConfigError(f'seed: must be a non-negative integer, got {seed!r}')
    nominal, minimum = _DURATIONS[scenario]
    maximum = _MAX_DURATIONS.get(scenario, _MAX_DURATION)
    if duration is None:
        return nominal
    if isinstance(duration, bool) or not isinstance(duration, (int, float, np.integer, np.floating)) \
            or not minimum <= float(duration) <= maximum:
        raise ConfigError(f'duration: must be a number of seconds in [{minimum:g}, {maximum:g}] '
                          f'for scenario {scenario}, got {duration!r}')
    return float(duration)


def _check_outliers(fraction: object, magnitude: object, burst: object) -> tuple[float, float, float, int]:
    """Validate the outlier arguments; returns (fraction, smallest, largest, burst) in (1, m, m, samples)."""
    if not (isinstance(fraction, (int, float)) and not isinstance(fraction, bool) and 0.0 <= fraction <= 0.5):
        raise ConfigError(f'outlier_fraction: must be a number in [0, 0.5], got {fraction!r}')
    if not (isinstance(magnitude, (tuple, list)) and len(magnitude) == 2
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in magnitude)
            and 0.0 <= magnitude[0] <= magnitude[1]):
        raise ConfigError(f'outlier_magnitude: must be (smallest, largest) m with 0 <= smallest <= largest, '
                          f'got {magnitude!r}')
    if isinstance(burst, bool) or not isinstance(burst, (int, np.integer)) or burst < 1:
        raise ConfigError(f'outlier_burst: must be an integer >= 1 (samples), got {burst!r}')
    return float(fraction), float(magnitude[0]), float(magnitude[1]), int(burst)


def _add_position_outliers(pose: PoseSeries, sensors: Sensors, fraction: float, smallest: float,
                           largest: float, burst: int, rng: np.random.Generator) -> np.ndarray:
    """Add wild points to a ``fraction`` of the measured positions (GNSS multipath, radar glint): in
    episodes of ``burst`` consecutive samples at random (non-overlapping) places, each episode one error
    of uniform magnitude in [smallest, largest] m in a uniformly random direction (measured axes only).
    Returns the indices of the pose samples made outliers."""
    total = int(round(fraction * pose.t.size))  # outlier samples; the last episode may be shorter
    count = -(-total // burst)
    start = np.sort(rng.choice(pose.t.size // burst, size=count, replace=False)) * burst
    direction = rng.standard_normal((count, 3)) * (np.asarray(sensors.position_sigma) > 0.0)
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-12)
    error = direction * rng.uniform(smallest, largest, (count, 1))
    index = (start[:, None] + np.arange(burst)).ravel()[:total]
    pose.position[index] += np.repeat(error, burst, axis=0)[:total]
    return index


def simulate(scenario: str, seed: int = 0, *, duration: float | None = None,
             errors: SensorErrors | None = None, outlier_fraction: float = 0.0,
             outlier_magnitude: tuple[float, float] = (20.0, 50.0),
             outlier_burst: int = 1) -> SimulatedFlight:
    """Simulate one flight of ``scenario`` (one of ``SCENARIOS``) for ``duration`` s (default nominal).

    Deterministic for a given seed; other seeds change the sensor noise, the turbulence and the
    biases (drawn around the nominal values). ``errors``: scale factors, misalignments, air-data
    encoding and calibration, delays (default: the scenario's own, none but for ``calibration``).
    ``outlier_fraction`` of the position samples (GNSS,
    radar) are made outliers of ``outlier_magnitude`` (smallest, largest) m in random directions
    (``truth.position_outliers``: their indices), in episodes of ``outlier_burst`` consecutive samples
    with one error each (multipath lasts seconds); the flight is otherwise the same as without them.
    Raises ``ConfigError`` for an unknown scenario or a bad seed, duration or outlier argument.
    """
    duration_s = _check_arguments(scenario, seed, duration)
    fraction, smallest, largest, burst = _check_outliers(outlier_fraction, outlier_magnitude, outlier_burst)
    # One stream per random source ([5] sources, [6] outliers, [7] bias drift): adding one leaves the
    # others' numbers as they were.
    streams = np.random.SeedSequence([int(seed), SCENARIOS.index(scenario)]).spawn(8)
    rng_bias, rng_imu, rng_pose, rng_air, rng_wind = (np.random.default_rng(s) for s in streams[:5])
    rng_drift = np.random.default_rng(streams[7])  # gyro-bias drift (long_flight)
    sensors = SENSORS[scenario]
    errors = ERRORS.get(scenario, SensorErrors()) if errors is None else errors
    world = WORLDS[scenario](duration_s, rng_wind)
    biases = draw_biases(sensors, rng_bias)
    imu = evaluate(world.motion, stream_times(sensors.imu_rate, 0.0, duration_s))
    drift = gyro_bias_drift(imu.tau, sensors, rng_drift)
    pose_stamps = stream_times(sensors.pose_rate, sensors.pose_offset, duration_s)
    air_stamps = stream_times(sensors.air_rate, sensors.air_offset, duration_s)
    pose = evaluate(world.motion, pose_stamps - errors.pose_delay)  # stamped late by the delay
    air = evaluate(world.motion, air_stamps - errors.air_data_delay)
    if sensors.platform_tilt is not None:
        imu = on_platform(imu, sensors)
    air_wind = world.wind(air.tau, air.position)
    record = FlightRecord(
        imu=imu_series(imu, sensors, biases, errors, rng_imu, drift),
        pose=pose_series(pose, pose_stamps, sensors, biases, rng_pose),
        air_data=air_series(air, air_stamps, air_wind, sensors, biases, errors, rng_air),
        source=f'simulated {scenario} seed {seed}',
    )
    truth = _truth(imu, air, air_stamps, world, sensors, biases, errors, air_wind, drift)
    if scenario == 'multi_source':
        rng_sources = np.random.default_rng(streams[5])
        _add_sources(record, truth, world, imu, sensors, biases, duration_s, rng_sources)
    if fraction > 0.0 and record.pose is not None and any(sg > 0.0 for sg in sensors.position_sigma):
        truth.position_outliers = _add_position_outliers(record.pose, sensors, fraction, smallest, largest,
                                                         burst, np.random.default_rng(streams[6]))
    return SimulatedFlight(record=record, truth=truth, scenario=scenario, seed=int(seed))


def _add_sources(record: FlightRecord, truth: Truth, world: World, imu: State, sensors: Sensors,
                 biases: Biases, duration: float, rng: np.random.Generator) -> None:
    """multi_source: no /pose; the AHRS in the Imu messages and the ``MULTI_SOURCES`` streams."""
    record.pose = None
    record.imu.orientation = measured_orientation(imu, sensors, biases, rng)
    params = {k: v for k, v in truth.parameters.items() if not k.startswith('pose_')}
    params.update({f'ahrs_misalignment_{a}': float(b) for a, b in zip('xyz', biases.attitude, strict=True)})
    noise = {k: v for k, v in truth.noise.items() if not k.startswith('pose_')}
    noise.update({f'ahrs_sigma_{a}': float(s) for a, s in zip('xyz', sensors.attitude_sigma, strict=True)})
    sources = []
    for sensor in MULTI_SOURCES:
        state = evaluate(world.motion, stream_times(sensor.rate, sensor.offset, duration))
        bias = np.asarray(sensor.bias) * (1.0 + BIAS_SPREAD * rng.standard_normal(len(sensor.bias)))
        clean = source_truth(sensor, state)
        measured = clean + bias + np.asarray(sensor.sigma) * rng.standard_normal(clean.shape)
        sources.append(source_record(sensor, EPOCH + state.tau, measured))
        for suffix, value in zip(SOURCE_KINDS[sensor.kind].biases, bias, strict=True):
            params[f'{sensor.name}_{suffix}'] = float(value)
        for component, sigma in zip(SOURCE_KINDS[sensor.kind].components, sensor.sigma, strict=True):
            noise[f'{sensor.name}_sigma_{component}'] = float(sigma)
    record.sources = tuple(sources)
    truth.parameters, truth.noise = params, noise


# ----------------------------------------------------------------------------------------------
# Files
# ----------------------------------------------------------------------------------------------

def write_simulation(path: str | Path, flight: SimulatedFlight, *, storage: str = 'mcap',
                     overwrite: bool = False) -> Path:
    """Write the recorded streams as a rosbag2 bag at ``path`` and the truth beside it, both or neither.

    Returns the truth path (``<path>.truth.npz``). Nothing is written if either exists and not
    ``overwrite`` (or was not written by us: ``outputs.check_plan``).
    """
    targets = [outputs.target(outputs.BAG, path), outputs.target(outputs.TRUTH, truth_path(path))]
    outputs.check_plan((), targets, overwrite=overwrite)
    with outputs.Claim(targets), outputs.Transaction(overwrite=overwrite) as tx:
        outputs.check_plan((), targets, overwrite=overwrite)  # again, under the lock
        write_input_bag(path, flight.record, storage=storage, overwrite=overwrite,
                        staged=tx.stage(targets[0]))
        write_truth_file(tx.stage(targets[1]), flight)
        tx.commit()
    return truth_path(path)
