#!/usr/bin/env python3
"""Real flights with GNSS withheld: our estimate beside a factor-graph smoother and GNSS-only bridges.

There is no truth for a real flight, so this benchmark makes one: on each log (``benchmarks/data/``) the
GNSS fixes inside a few windows of 10-25 s, away from the ends and fixed per log below (``LOGS``), are
withheld: no estimator sees them. Each method then says where the vehicle was at the withheld times, and
is scored on what was withheld:

* position error, horizontal (2-D) and vertical: rms and max over all withheld fixes;
* coverage: the rms of error / reported standard deviation per axis, with the receiver's noise added to
  the method's own state variance (the withheld fix is itself noisy: sigma^2 = P + R, R from the
  configured GNSS sigma). Honest error bars give 1; the design allows 0.67-1.5. On a simulated flight the
  same is also computed against the truth with P alone.

The methods, on the same FlightRecord (the stopgap reader ``holdout_logs.py``, body FLU / map ENU):

* ours: ``flight_state_estimator`` through its Python API (``pipeline.repair``, ``geodesy.localize``,
  ``pipeline._estimate``), with a config written from the docs per log (``LogSpec.config``): the
  GNSS as a navsatfix source with the receiver's sigma, the IMU noise densities of its class; where the
  log has the autopilot's attitude also the variant ``gnss+ahrs`` (the docs' modern-drone setup). Scored
  on the smoothed odometry and its pose covariance at the withheld times.
* gtsam: the factor-graph smoother of ``gtsam_smoother.py`` (CombinedImuFactor + GPSFactor, batch
  Levenberg-Marquardt, marginal covariances), the same IMU, the same fixes, the same sigmas.
* hermite, linear: GNSS-only bridges across each window from the last fix before to the first after
  (Hermite with the receiver's velocity where the log has it, else the slope of the fixes over 1 s).

Sabotaged configs (``SABOTAGES``) then run ours with one thing wrong that a user gets wrong: the GNSS
sigma 10x too small, an IMU recorded in FRD read as FLU, the GNSS stamped 0.3 s late without a delay
in the model, and (where the log has an attitude) the attitude through the wrong model. Each must make
the fit-quality gate fire (``summary['status'] == 'poor_fit'``, the cause named in
``summary['fit_quality']``), and the right configs must not; this script reports what the gate said.

Before the real logs, the same protocol runs on simulated flights with truth (``SIMULATED``:
``long_flight`` 300 s and ``gnss_ahrs`` 120 s), which checks the scoring and the smoother against the
truth.

    python benchmarks/real_holdout.py                        # everything: the tables on stdout
    python benchmarks/real_holdout.py --json out.json --docs # and the JSON dump, docs/real-data.md
    python benchmarks/real_holdout.py --logs px4_quad --no-sabotage --no-simulated

Needs the benchmark's own requirements: ``pip install -r benchmarks/requirements.txt``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import holdout_logs  # noqa: E402
from gtsam_smoother import SmootherNoise  # noqa: E402

from flight_state_estimator.core.frames import FLU_FROM_FRD  # noqa: E402
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, PoseSeries, SourceSeries  # noqa: E402

DATA = Path(__file__).resolve().parent / 'data'
DOC = ROOT / 'docs' / 'real-data.md'
GNSS = holdout_logs.GNSS_SOURCE
AHRS = holdout_logs.AHRS_SOURCE
COVERAGE_BAND = (0.67, 1.5)

log = logging.getLogger('real_holdout')


# ------------------------------------------------------------------------------------ the logs


@dataclass(frozen=True)
class LogSpec:
    """One public log and how this benchmark uses it.

    span: (start, end) s after the first IMU sample: the part used. windows: (start, end) s after the
    start of that part, where the GNSS is withheld. gnss_sigma: m ENU, the receiver's noise as a user
    configures it. config: the rest of the config written from the docs (flat keys). smoother: the
    same IMU noise for GTSAM, with its bias random walks.
    """

    name: str
    title: str
    file: str
    reader: Callable[..., holdout_logs.LoadedLog]
    span: tuple[float, float]
    windows: tuple[tuple[float, float], ...]
    gnss_sigma: tuple[float, float, float]
    config: dict
    smoother: SmootherNoise
    ahrs_sigma: tuple[float, float, float] | None = None  # rad, when the log has the autopilot's attitude
    air_data: dict | None = None  # config keys of the airspeed, when the log has one
    sabotage_ahrs: bool = True  # the AHRS fits well enough to sabotage it (not when it jumps)


# IMU noise from the docs (docs/configuration.md: imu.*_noise_density = the datasheet's velocity and angle
# random walk). The PX4 and ArduPilot boards carry consumer MEMS IMUs (ICM-42688 / MPU-6000 class) on a
# vibrating airframe: 0.02 m/s^2/sqrt(Hz) and 0.002 rad/s/sqrt(Hz) leave room for the vibration. The
# Husky's IMU states its own noise in the Imu covariances (0.0096 (m/s^2)^2, 0.0004 (rad/s)^2 at 30 Hz).
_MULTIROTOR_IMU = {'imu.accel_noise_density': 0.02, 'imu.gyro_noise_density': 0.002}
_MULTIROTOR_SMOOTHER = SmootherNoise(accel_noise_density=0.02, gyro_noise_density=0.002,
                                     accel_bias_random_walk=1e-3, gyro_bias_random_walk=1e-4)
_HUSKY_IMU = {'imu.accel_noise_density': 0.018, 'imu.gyro_noise_density': 0.0037}
_HUSKY_SMOOTHER = SmootherNoise(accel_noise_density=0.018, gyro_noise_density=0.0037,
                                accel_bias_random_walk=1e-3, gyro_bias_random_walk=1e-4)

LOGS: tuple[LogSpec, ...] = (
    LogSpec('px4_quad', 'PX4 quadrotor, 71 s (flight-review-rs ekf_failure.ulg)', 'px4_quad_ekf_failure.ulg',
            holdout_logs.load_ulog, span=(0.0, 71.0),  # accelerometer clipping from 71.9 s, then the crash
            windows=((14.0, 24.0), (32.0, 44.0), (50.0, 60.0)),
            gnss_sigma=(1.0, 1.0, 2.0), config=_MULTIROTOR_IMU, smoother=_MULTIROTOR_SMOOTHER,
            ahrs_sigma=(0.01, 0.01, 0.03)),
    # log171: a 2-s IMU dropout at 61 s (before take-off), a crash at 224 s: the part between
    LogSpec('arducopter', 'ArduCopter 3.3, 158 s, 50 Hz IMU (dronekit-la-testdata log171.bin)',
            'arducopter_log171.bin', holdout_logs.load_dataflash, span=(64.0, 222.0),
            windows=((20.0, 32.0), (45.0, 60.0), (75.0, 90.0), (105.0, 118.0), (130.0, 142.0)),
            gnss_sigma=(1.0, 1.0, 2.0), config=_MULTIROTOR_IMU, smoother=_MULTIROTOR_SMOOTHER,
            ahrs_sigma=(0.01, 0.01, 0.03)),
    # a straight run of 100 s at 7 m/s just above the water (GNSS and baro height within 2 m): a hop
    # in ground effect or a fast taxi, the log cannot tell; u-blox accuracy 0.30 m / 0.44 m
    LogSpec('px4_fixed_wing', 'PX4 fixed wing with airspeed, 174 s, straight run over water at 7 m/s '
            '(aircraft-polar-reconstruction-from-flight-test dawn1_flight1)', 'px4_fixed_wing_dawn1',
            holdout_logs.load_ulog_csv, span=(0.0, 173.5),
            windows=((30.0, 45.0), (55.0, 70.0), (80.0, 95.0), (105.0, 118.0)),
            gnss_sigma=(0.5, 0.5, 0.8), config=_MULTIROTOR_IMU, smoother=_MULTIROTOR_SMOOTHER,
            # its EKF2 attitude resets the yaw 19 times by 12-20 deg (quat_reset_counter): the AHRS
            # variant shows what the gate says of it; the sabotages run on the GNSS config
            ahrs_sigma=(0.01, 0.01, 0.03), sabotage_ahrs=False,
            air_data={'air_data.encoding': 'airspeed', 'air_data.sigma': [0.5, 0.0, 0.0],
                      'air_data.estimate_wind': [True, True, False],
                      'air_data.estimate_scale': [True, False, False]}),
    LogSpec('husky', 'Husky ground robot, 395 s at 1 m/s, 30 Hz IMU (robot_localization test1.bag)',
            'husky_robot_localization_test1.bag', holdout_logs.load_husky_bag, span=(0.0, 395.0),
            windows=((40.0, 60.0), (100.0, 125.0), (170.0, 190.0), (250.0, 275.0), (320.0, 340.0)),
            gnss_sigma=(0.8, 0.8, 1.6), config=_HUSKY_IMU, smoother=_HUSKY_SMOOTHER),
)


@dataclass
class Flight:
    """A flight ready for the protocol.

    record: what an estimator may see, GNSS included (source ``gnss``); windows: s after the first IMU
    sample; gnss_t (M,) s, gnss_enu (M, 3) m, gnss_sigma (M, 3) m (as configured), gnss_velocity (M, 3)
    m/s ENU or None; truth: (t (N,) s, position (N, 3) m ENU) of a simulated flight; attitude: the
    AHRS source or None; config: flat keys of ours ('config_file': a shipped config underneath).
    """

    name: str
    title: str
    record: FlightRecord
    windows: tuple[tuple[float, float], ...]
    gnss_t: np.ndarray
    gnss_enu: np.ndarray
    gnss_sigma: np.ndarray
    gnss_velocity: np.ndarray | None
    config: dict
    smoother: SmootherNoise
    attitude: SourceSeries | None = None
    ahrs_sigma: tuple[float, float, float] | None = None
    truth: tuple[np.ndarray, np.ndarray] | None = None
    config_file: str | None = None
    air_data: AirDataSeries | None = None
    air_data_config: dict | None = None
    sabotage_ahrs: bool = True

    @property
    def t0(self) -> float:
        return float(self.record.imu.t[0])

    @property
    def withheld(self) -> np.ndarray:
        """(M,) bool: the fixes inside a window."""
        rel = self.gnss_t - self.t0
        return np.any([(rel >= a) & (rel < b) for a, b in self.windows], axis=0)


def real_flight(spec: LogSpec) -> Flight:
    loaded = spec.reader(DATA / spec.file, spec.name).window(*spec.span)
    sigma = np.tile(spec.gnss_sigma, (loaded.gnss_t.size, 1))
    config = {'sources.names': [GNSS], f'sources.{GNSS}.type': 'navsatfix',
              f'sources.{GNSS}.topic': holdout_logs.GNSS_TOPIC,
              f'sources.{GNSS}.sigma': list(spec.gnss_sigma),
              'sources.map_origin': list(loaded.origin), **spec.config}
    return Flight(spec.name, spec.title, loaded.record, spec.windows, loaded.gnss_t, loaded.gnss_enu, sigma,
                  loaded.gnss_velocity, config, spec.smoother, loaded.attitude, spec.ahrs_sigma,
                  air_data=loaded.air_data, air_data_config=spec.air_data, sabotage_ahrs=spec.sabotage_ahrs)


# ------------------------------------------------------------------------------ simulated flights


@dataclass(frozen=True)
class SimulatedSpec:
    name: str
    title: str
    scenario: str
    duration: float
    windows: tuple[tuple[float, float], ...]
    smoother: SmootherNoise


SIMULATED: tuple[SimulatedSpec, ...] = (
    SimulatedSpec('sim_long_flight', 'simulated long_flight, 300 s (gyro biases drifting), seed 0',
                  'long_flight', 300.0, ((50.0, 70.0), (110.0, 130.0), (170.0, 190.0), (230.0, 250.0)),
                  SmootherNoise(accel_noise_density=0.002, gyro_noise_density=0.0003,
                                accel_bias_random_walk=1e-4, gyro_bias_random_walk=2e-6)),
    SimulatedSpec('sim_gnss_ahrs', 'simulated gnss_ahrs, 120 s, seed 0', 'gnss_ahrs', 120.0,
                  ((30.0, 45.0), (70.0, 85.0)),
                  SmootherNoise(accel_noise_density=0.002, gyro_noise_density=0.0003,
                                accel_bias_random_walk=1e-4, gyro_bias_random_walk=1e-5)),
)


def simulated_flight(spec: SimulatedSpec) -> Flight:
    """The scenario with its /pose positions moved to a point source ``gnss`` (so that withholding them
    leaves the AHRS attitude on /pose alone); ours runs the shipped ``gnss_ahrs`` config with the
    positions configured on that source instead of /pose."""
    from flight_state_estimator.sim import flight as simulate

    flight = simulate.simulate(spec.scenario, 0, duration=spec.duration)
    pose, truth = flight.record.pose, flight.truth
    sigma = tuple(truth.noise[f'pose_position_sigma_{a}'] for a in 'xyz')
    gnss = SourceSeries(GNSS, 'point', '/gnss', pose.t, {'position': pose.position}, 'map')
    record = dataclasses.replace(flight.record, sources=(gnss,))
    config = {'pose.position_sigma': [0.0, 0.0, 0.0], 'sources.names': [GNSS],
              f'sources.{GNSS}.type': 'point', f'sources.{GNSS}.sigma': list(sigma)}
    return Flight(spec.name, spec.title, record, spec.windows, pose.t, pose.position,
                  np.tile(sigma, (pose.t.size, 1)), None, config, spec.smoother,
                  truth=(truth.t, truth.position), config_file='gnss_ahrs')


# -------------------------------------------------------------------------------------- methods


@dataclass
class Prediction:
    """What one method says at the withheld times: position (Q, 3) m ENU, covariance (Q, 3, 3) m^2 or
    None (no error bars), seconds of wall time, and for ours the status and what the gate said."""

    method: str
    position: np.ndarray
    covariance: np.ndarray | None
    seconds: float
    status: str = ''
    fit: dict = field(default_factory=dict)
    error: str = ''


def withheld_record(flight: Flight, record: FlightRecord | None = None) -> FlightRecord:
    """The record without the withheld fixes (of ``record``, default the flight's own)."""
    record = record or flight.record
    keep = ~flight.withheld

    def cut(s: SourceSeries) -> SourceSeries:
        if s.name != GNSS:
            return s
        return dataclasses.replace(s, t=s.t[keep], data={k: v[keep] for k, v in s.data.items()})

    return dataclasses.replace(record, sources=tuple(cut(s) for s in record.sources))


def settings_for(flight: Flight, extra: dict | None = None):
    from flight_state_estimator.params import load_settings

    return load_settings(flight.config_file, overrides={**flight.config, **(extra or {})})


def run_ours(flight: Flight, method: str = 'ours', extra: dict | None = None,
             record: FlightRecord | None = None) -> Prediction:
    """Our estimate from the record without the withheld fixes; odometry and its covariance there."""
    from flight_state_estimator import pipeline
    from flight_state_estimator.errors import FseError
    from flight_state_estimator.geodesy import localize
    from flight_state_estimator.progress import Progress

    started = time.perf_counter()
    query = flight.gnss_t[flight.withheld]
    try:
        settings = settings_for(flight, extra)
        repaired = pipeline.repair(withheld_record(flight, record), settings)
        rec, options = localize(repaired.record, repaired.options)
        est = pipeline._estimate(rec, settings, Progress('off'), options)
        fit = dataclasses.replace(est.fit_summary(), diverged=bool(est.solution.diverged))
        outputs = est.outputs(summary=fit)
    except (FseError, ValueError, np.linalg.LinAlgError) as err:
        # a crash is a finding of this benchmark, not the end of it
        log.warning('%s %s: %s: %s', flight.name, method, type(err).__name__, err)
        nan = np.full((query.size, 3), np.nan)
        return Prediction(method, nan, None, time.perf_counter() - started, 'error', {},
                          f'{type(err).__name__}: {err}')
    odo = outputs.odometry
    position = np.column_stack([np.interp(query, odo.t, odo.position[:, k]) for k in range(3)])
    covariance = _interpolated(query, odo.t, odo.pose_covariance[:, :3, :3])
    fit = fit_of(outputs.summary)
    fit['attitude0_deg'] = {r.name: round(math.degrees(r.value), 1) for r in outputs.parameters
                            if r.name in ('roll0', 'pitch0', 'yaw0')}
    return Prediction(method, position, covariance, time.perf_counter() - started,
                      status_of(outputs.summary), fit)


def _interpolated(query: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    flat = values.reshape(values.shape[0], -1)
    out = np.column_stack([np.interp(query, t, flat[:, k]) for k in range(flat.shape[1])])
    return out.reshape((query.size, *values.shape[1:]))


def status_of(summary: dict) -> str:
    """The lead's contract (issue 13): summary['status'] in converged / not_converged / diverged /
    poor_fit; before it lands, the status is made from converged / diverged."""
    if 'status' in summary:
        return str(summary['status'])
    if summary.get('diverged'):
        return 'diverged'
    return 'converged' if summary.get('converged') else 'not_converged'


def fit_of(summary: dict) -> dict:
    """What the fit-quality gate said (``summary['fit_quality']``: passed, worst, causes, remedy) when
    it is there, and always the GNSS residual rms in configured sigmas per axis."""
    out: dict[str, Any] = {}
    gate = summary.get('fit_quality')
    if isinstance(gate, dict):
        out['gate'] = {k: gate.get(k) for k in ('passed', 'worst', 'causes', 'remedy', 'fix')}
    residuals = summary.get('residuals', {})
    out['gnss_rms_sigma'] = {k.split('.', 1)[1]: round(v['rms'] / v['sigma'], 2)
                             for k, v in residuals.items() if k.startswith(f'{GNSS}.') and v.get('sigma')}
    out['segments'] = len(summary.get('segments', []) or []) or 1
    return out


def noise_from_data(flight: Flight) -> dict:
    """Ours with the IMU noise densities left out (0: estimated from the data, docs/configuration.md)."""
    return {'imu.accel_noise_density': 0.0, 'imu.gyro_noise_density': 0.0}


def walk_noise_from_data(flight: Flight) -> dict:
    """Ours with the IMU noise densities left to the data and the biases as the smoother's random walk,
    segments automatic: a config docs/configuration.md allows, which the gate passed wrongly before its
    hold-out check."""
    n = flight.smoother
    return {**noise_from_data(flight), 'segments.bias_model': 'random_walk',
            'imu.accel_bias_random_walk': n.accel_bias_random_walk,
            'imu.gyro_bias_random_walk': n.gyro_bias_random_walk}


def like_for_like(flight: Flight) -> dict:
    """Ours with the smoother's noise model: 5-s segments whose IMU biases drift as the same random walk
    (docs/method.md: multiple shooting), the rest as configured."""
    n = flight.smoother
    return {'segments.length': 5.0, 'segments.bias_model': 'random_walk',
            'imu.accel_bias_random_walk': n.accel_bias_random_walk,
            'imu.gyro_bias_random_walk': n.gyro_bias_random_walk}


#: Refits at most of ``run_following``: each applies the first remedy of the estimate before it.
FOLLOW_ROUNDS = 4


def run_following(flight: Flight) -> Prediction:
    """Ours as a user who follows the gate would run it: the docs config, then while the estimate is
    flagged and names a remedy as settings (``summary['fit_quality']['fix']``), that remedy on top of the
    settings before, at most ``FOLLOW_ROUNDS`` times. The last estimate is scored; ``fit['followed']``
    lists the remedies applied, ``seconds`` counts every fit."""
    extra: dict[str, Any] = {}
    followed: list[dict] = []
    seconds = 0.0
    while True:
        prediction = run_ours(flight, 'ours following the gate', extra)
        seconds += prediction.seconds
        fix = (prediction.fit.get('gate') or {}).get('fix') or {}
        if prediction.status in ('converged', 'error') or not fix or len(followed) == FOLLOW_ROUNDS:
            break
        followed.append(fix)
        extra = {**extra, **fix}
    prediction.fit['followed'] = followed
    return dataclasses.replace(prediction, seconds=seconds)


def run_gtsam(flight: Flight) -> Prediction:
    from gtsam_smoother import smooth

    keep = ~flight.withheld
    imu = flight.record.imu
    velocity = None if flight.gnss_velocity is None else flight.gnss_velocity[keep]
    try:
        result = smooth(imu.t, imu.angular_velocity, imu.linear_acceleration, flight.gnss_t[keep],
                        flight.gnss_enu[keep], flight.gnss_sigma[keep], flight.gnss_t[~keep], flight.smoother,
                        velocity)
    except RuntimeError as err:  # gtsam's IndeterminateLinearSystem and friends
        log.warning('%s gtsam: %s', flight.name, str(err).strip().splitlines()[0])
        nan = np.full((int((~keep).sum()), 3), np.nan)
        return Prediction('gtsam', nan, None, 0.0, 'error', error=str(err).strip().splitlines()[0])
    return Prediction('gtsam', result.position, result.covariance, result.seconds, 'solved',
                      {'keyframes': int(result.keyframes.size),
                       'heading0_deg': round(math.degrees(result.heading0), 1),
                       'timings_s': {k: round(v, 2) for k, v in result.timings.items()}})


def run_bridges(flight: Flight) -> list[Prediction]:
    """Hermite (receiver velocity, else the slope of the fixes over 1 s) and linear, per window."""
    started = time.perf_counter()
    held = flight.withheld
    t, p = flight.gnss_t, flight.gnss_enu
    hermite, linear = np.full((int(held.sum()), 3), np.nan), np.full((int(held.sum()), 3), np.nan)
    rows = np.flatnonzero(held)
    for a, b in flight.windows:
        inside = np.flatnonzero(held & (t - flight.t0 >= a) & (t - flight.t0 < b))
        if inside.size == 0 or inside[0] == 0 or inside[-1] == t.size - 1:
            continue
        i, j = inside[0] - 1, inside[-1] + 1  # the last fix before, the first after
        v_i, v_j = _edge_velocity(flight, i, -1), _edge_velocity(flight, j, +1)
        where = np.searchsorted(rows, inside)
        s = (t[inside] - t[i]) / (t[j] - t[i])
        h = t[j] - t[i]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        hermite[where] = (h00[:, None] * p[i] + h10[:, None] * h * v_i + h01[:, None] * p[j]
                          + h11[:, None] * h * v_j)
        linear[where] = (1 - s)[:, None] * p[i] + s[:, None] * p[j]
    seconds = time.perf_counter() - started
    return [Prediction('hermite', hermite, None, seconds), Prediction('linear', linear, None, seconds)]


def _edge_velocity(flight: Flight, k: int, side: int) -> np.ndarray:
    """m/s ENU at fix k beside a window: the receiver's, else the slope of the fixes within 1 s on the
    side away from the window (side -1: before it, +1: after it)."""
    if flight.gnss_velocity is not None:
        return flight.gnss_velocity[k]
    t, p = flight.gnss_t, flight.gnss_enu
    near = (np.abs(t - t[k]) <= 1.0) & ((t - t[k]) * side >= 0) & ~flight.withheld
    if near.sum() < 2:
        return np.zeros(3)
    return np.polyfit(t[near] - t[k], p[near], 1)[0]


# ------------------------------------------------------------------------------------------ scores


def score(flight: Flight, prediction: Prediction) -> dict:
    """Errors against the withheld fixes (and against the truth of a simulated flight)."""
    held = flight.withheld
    measured, sigma = flight.gnss_enu[held], flight.gnss_sigma[held]
    out = {'method': prediction.method, 'seconds': round(prediction.seconds, 2), 'status': prediction.status,
           'fixes': int(held.sum()), **_errors(prediction.position - measured)}
    if prediction.covariance is not None and np.all(np.isfinite(prediction.position)):
        variance = np.einsum('qii->qi', prediction.covariance)
        out.update(_coverage(prediction.position - measured, variance + sigma**2))
    if flight.truth is not None:
        t_true, p_true = flight.truth
        truth = np.column_stack([np.interp(flight.gnss_t[held], t_true, p_true[:, k]) for k in range(3)])
        against = _errors(prediction.position - truth)
        out['truth'] = against
        if prediction.covariance is not None:
            variance = np.einsum('qii->qi', prediction.covariance)
            against.update(_coverage(prediction.position - truth, variance))
    if prediction.fit:
        out['fit'] = prediction.fit
    if prediction.error:
        out['error'] = prediction.error
    return out


def _errors(e: np.ndarray) -> dict:
    if not np.all(np.isfinite(e)):
        return {'h_rms': None, 'h_max': None, 'v_rms': None, 'v_max': None}
    horizontal = np.hypot(e[:, 0], e[:, 1])
    return {'h_rms': _r(np.sqrt(np.mean(horizontal**2))), 'h_max': _r(horizontal.max()),
            'v_rms': _r(np.sqrt(np.mean(e[:, 2] ** 2))), 'v_max': _r(np.abs(e[:, 2]).max())}


def _coverage(e: np.ndarray, variance: np.ndarray) -> dict:
    z = e / np.sqrt(np.maximum(variance, 1e-12))
    return {'coverage_h': _r(np.sqrt(np.mean(z[:, :2] ** 2))),
            'coverage_v': _r(np.sqrt(np.mean(z[:, 2] ** 2)))}


def _r(x: float) -> float:
    return round(float(x), 3)


# ---------------------------------------------------------------------------------------- sabotage


@dataclass(frozen=True)
class Sabotage:
    """One config or record a user gets wrong: ``extra`` config keys and a change of the record.

    with_ahrs: run on the gnss+ahrs config where the log has an attitude (an IMU frame error cannot show
    in a GNSS-only fit: FLU = diag(1, -1, -1) FRD is a proper rotation, 180 deg about x, so an FRD IMU
    read as FLU fits exactly as well as the right one, on a body rolled 180 deg)."""

    name: str
    what: str
    extra: Callable[[Flight], dict]
    record: Callable[[Flight], FlightRecord] | None = None
    needs_attitude: bool = False
    with_ahrs: bool = False


def _frd_as_flu(flight: Flight) -> FlightRecord:
    """The IMU as an FRD recording read as FLU (y and z of both triads flipped)."""
    imu = flight.record.imu
    flipped = dataclasses.replace(imu, angular_velocity=imu.angular_velocity @ FLU_FROM_FRD,
                                  linear_acceleration=imu.linear_acceleration @ FLU_FROM_FRD)
    return dataclasses.replace(flight.record, imu=flipped)


def _gnss_late(flight: Flight, delay: float = 0.3) -> FlightRecord:
    """The GNSS stamped ``delay`` s after the time it measured (not modelled: no estimate_delay)."""
    sources = tuple(dataclasses.replace(s, t=s.t + delay) if s.name == GNSS else s
                    for s in flight.record.sources)
    return dataclasses.replace(flight.record, sources=sources)


MISALIGNMENT_DEG = (8.0, -6.0, 0.0)  # the AHRS's mounting, about body x, y, z


def _misaligned_attitude(flight: Flight) -> FlightRecord:
    """The attitude as if its AHRS were mounted MISALIGNMENT_DEG off the IMU, on /pose (so that the config
    can choose the attitude model): the autopilot's attitude of a real log (positions not used), the
    /pose attitude of a simulated flight."""
    from scipy.spatial.transform import Rotation

    mount = Rotation.from_euler('xyz', MISALIGNMENT_DEG, degrees=True)
    if flight.attitude is not None:
        att = flight.attitude
        pose = PoseSeries(att.t, np.zeros((att.t.size, 3)), att.data['orientation'])
    else:
        pose = flight.record.pose
    sensor = Rotation.from_quat(pose.orientation) * mount
    return dataclasses.replace(flight.record, pose=dataclasses.replace(pose, orientation=sensor.as_quat()))


def _vertical_gyro_config(flight: Flight) -> dict:
    """The attitude fitted with the euler model (a vertical gyro's constant offsets) instead of the
    misalignment model; a real log's AHRS sigma on /pose."""
    extra = {'pose.attitude_model': 'euler', 'pose.estimate_attitude_bias': [True, True, True]}
    if flight.attitude is not None:
        extra['pose.attitude_sigma'] = list(flight.ahrs_sigma)
    return extra


def has_attitude(flight: Flight) -> bool:
    """An attitude source to sabotage: the autopilot's (real logs) or /pose (simulated flights)."""
    return (has_ahrs(flight) and flight.sabotage_ahrs) or flight.record.pose is not None


def _ahrs_config(flight: Flight) -> dict:
    return {'sources.names': [GNSS, AHRS], f'sources.{AHRS}.type': 'imu_orientation',
            f'sources.{AHRS}.sigma': list(flight.ahrs_sigma),
            f'sources.{AHRS}.estimate_bias': [True, True, True]}


def _with_ahrs(flight: Flight) -> FlightRecord:
    return dataclasses.replace(flight.record, sources=(*flight.record.sources, flight.attitude))


SABOTAGES: tuple[Sabotage, ...] = (
    Sabotage('sigma_10x_small', 'GNSS sigma 10x too small',
             lambda f: {f'sources.{GNSS}.sigma': [s / 10.0 for s in f.config[f'sources.{GNSS}.sigma']]}),
    Sabotage('imu_frd_as_flu', 'IMU recorded in FRD read as FLU', lambda f: {}, _frd_as_flu, with_ahrs=True),
    Sabotage('gnss_delay_0.3s', 'GNSS 0.3 s late, no delay modelled', lambda f: {}, _gnss_late),
    Sabotage('attitude_model_euler', 'AHRS mounted {} deg off, fitted as a vertical gyro (pose.attitude_'
             'model euler) instead of a misalignment'.format('/'.join(f'{a:g}' for a in MISALIGNMENT_DEG)),
             _vertical_gyro_config, _misaligned_attitude, needs_attitude=True),
)


def run_sabotage(flight: Flight, sabotage: Sabotage) -> dict:
    ahrs = sabotage.with_ahrs and has_ahrs(flight) and flight.sabotage_ahrs
    base = dataclasses.replace(flight, record=_with_ahrs(flight)) if ahrs else flight
    record = sabotage.record(base) if sabotage.record else base.record
    extra = {**(_ahrs_config(flight) if ahrs else {}), **sabotage.extra(flight)}
    prediction = run_ours(flight, f'ours {sabotage.name}', extra, record)
    what = sabotage.what + (' (GNSS + AHRS)' if ahrs else '')
    return {'sabotage': sabotage.name, 'what': what, **score(flight, prediction)}


def has_ahrs(flight: Flight) -> bool:
    return flight.attitude is not None and flight.ahrs_sigma is not None


# ------------------------------------------------------------------------------------------- runs


def evaluate(flight: Flight, sabotage: bool) -> dict:
    log.info('%s: %d fixes, %d withheld in %d windows', flight.name, flight.gnss_t.size,
             int(flight.withheld.sum()), len(flight.windows))
    predictions = [run_ours(flight)]
    if has_ahrs(flight):
        predictions.append(run_ours(flight, 'ours gnss+ahrs', _ahrs_config(flight), _with_ahrs(flight)))
    if flight.air_data is not None and flight.air_data_config:
        with_air = dataclasses.replace(flight.record, air_data=flight.air_data)
        predictions.append(run_ours(flight, 'ours gnss+airspeed', flight.air_data_config, with_air))
    if any(k.startswith('imu.') and k.endswith('_noise_density') for k in flight.config):
        predictions.append(run_ours(flight, 'ours noise from the data', noise_from_data(flight)))
        predictions.append(run_ours(flight, 'ours random walk, noise from the data',
                                    walk_noise_from_data(flight)))
    predictions.append(run_following(flight))
    predictions.append(run_ours(flight, 'ours like-for-like', like_for_like(flight)))
    predictions.append(run_gtsam(flight))
    predictions += run_bridges(flight)
    result = {'flight': flight.name, 'title': flight.title, 'windows': [list(w) for w in flight.windows],
              'duration_s': _r(flight.record.imu.t[-1] - flight.t0),
              'imu_rate_hz': _r(1.0 / np.median(np.diff(flight.record.imu.t))),
              'methods': [score(flight, p) for p in predictions]}
    if sabotage:
        result['sabotage'] = [run_sabotage(flight, s) for s in SABOTAGES
                              if not s.needs_attitude or has_attitude(flight)]
    return result


# ------------------------------------------------------------------------------------------ tables


def _f(x: Any, digits: int = 2) -> str:
    return '-' if x is None else f'{x:.{digits}f}'


def _fit_text(row: dict) -> str:
    fit = row.get('fit', {})
    parts = []
    gate = fit.get('gate')
    if gate:
        causes = gate.get('causes') or [str(gate.get('worst'))]
        more = f' (+{len(causes) - 1} more)' if len(causes) > 1 else ''
        first = causes[0] if len(causes[0]) <= 100 else causes[0][:99] + '...'  # all of them in --json
        parts.append('gate passed' if gate.get('passed') else f'gate: {first}{more}')
    rms = fit.get('gnss_rms_sigma')
    if rms:
        parts.append('GNSS rms ' + '/'.join(_f(rms.get(a), 1) for a in 'xyz') + ' sigma')
    if fit.get('segments', 1) > 1:
        parts.append(f"{fit['segments']} segments")
    if 'followed' in fit:
        applied = ' + '.join(', '.join(f'{k}: {_setting_text(v)}' for k, v in fix.items())
                             for fix in fit['followed'])
        parts.append(f'followed: {applied}' if applied else 'no remedy as settings')
    if row.get('error'):
        parts.append(row['error'][:120])
    return '; '.join(parts)


def _setting_text(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list):
        return '[' + ','.join(_setting_text(v) for v in value) + ']'
    return f'{value:g}' if isinstance(value, float) else str(value)


def flight_table(result: dict) -> str:
    lines = [f"**{result['title']}** ({result['duration_s']:.0f} s, IMU {result['imu_rate_hz']:.0f} Hz; "
             f"GNSS withheld in {', '.join(f'{a:g}-{b:g}' for a, b in result['windows'])} s)", '',
             '| method | horizontal rms / max (m) | vertical rms / max (m) | coverage h / v | status | fit '
             '| time (s) |', '| --- | --- | --- | --- | --- | --- | --- |']
    for row in result['methods']:
        lines.append(f"| {row['method']} | {_f(row['h_rms'])} / {_f(row['h_max'])} | {_f(row['v_rms'])} / "
                     f"{_f(row['v_max'])} | {_f(row.get('coverage_h'))} / {_f(row.get('coverage_v'))} | "
                     f"{row['status'] or '-'} | {_fit_text(row)} | {_f(row['seconds'], 1)} |")
    truth = [row for row in result['methods'] if 'truth' in row]
    if truth:
        lines += ['', 'Against the truth (coverage with the state covariance alone):', '',
                  '| method | horizontal rms / max (m) | vertical rms / max (m) | coverage h / v |',
                  '| --- | --- | --- | --- |']
        for row in truth:
            t = row['truth']
            lines.append(f"| {row['method']} | {_f(t['h_rms'])} / {_f(t['h_max'])} | {_f(t['v_rms'])} / "
                         f"{_f(t['v_max'])} | {_f(t.get('coverage_h'))} / {_f(t.get('coverage_v'))} |")
    return '\n'.join(lines)


def sabotage_table(results: list[dict]) -> str:
    """Per flight the right config first (ours as configured from the docs), then each sabotage."""
    lines = ['| flight | config | status | gate / fit | horizontal rms (m) | coverage h / v |',
             '| --- | --- | --- | --- | --- | --- |']
    for result in results:
        if not result.get('sabotage'):
            continue
        right = [dict(row, what=f"right: {row['method']}") for row in result['methods']
                 if row['method'] in ('ours', 'ours gnss+ahrs')]
        for row in right + result['sabotage']:
            lines.append(f"| {result['flight']} | {row['what']} | {row['status']} | {_fit_text(row)} | "
                         f"{_f(row['h_rms'])} | {_f(row.get('coverage_h'))} / {_f(row.get('coverage_v'))} |")
    return '\n'.join(lines)


def markdown(results: list[dict], seconds: float) -> str:
    parts = [flight_table(r) for r in results]
    if any(r.get('sabotage') for r in results):
        parts.append('Sabotaged configs (ours; the gate must fire on each):\n\n' + sabotage_table(results))
    parts.append(f'Whole benchmark: {seconds:.0f} s on this machine.')
    return '\n\n'.join(parts) + '\n'


def write_docs(text: str) -> None:
    """Replace the generated part of docs/real-data.md (between its markers) with ``text``."""
    begin, end = '<!-- real_holdout:begin (generated: python benchmarks/real_holdout.py --docs) -->', \
        '<!-- real_holdout:end -->'
    doc = DOC.read_text()
    head, rest = doc.split(begin, 1)
    _, tail = rest.split(end, 1)
    DOC.write_text(f'{head}{begin}\n{text}{end}{tail}')


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--logs', nargs='*', default=None, help=f"of {', '.join(s.name for s in LOGS)}")
    parser.add_argument('--no-simulated', action='store_true', help='skip the simulated flights')
    parser.add_argument('--no-sabotage', action='store_true', help='skip the sabotaged configs')
    parser.add_argument('--json', metavar='PATH', help='write every figure as JSON')
    parser.add_argument('--docs', action='store_true', help='write the tables into docs/real-data.md')
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format='%(name)s: %(message)s')
    logging.getLogger('flight_state_estimator').setLevel(logging.ERROR)
    started = time.perf_counter()
    results = []
    if not args.no_simulated:
        for spec in SIMULATED:
            results.append(evaluate(simulated_flight(spec), sabotage=not args.no_sabotage))
    for spec in LOGS:
        if args.logs is None or spec.name in args.logs:
            results.append(evaluate(real_flight(spec), sabotage=not args.no_sabotage))
    seconds = time.perf_counter() - started
    text = markdown(results, seconds)
    print(text)
    if args.json:
        Path(args.json).write_text(json.dumps({'results': results, 'seconds': seconds}, indent=1))
    if args.docs:
        write_docs(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
