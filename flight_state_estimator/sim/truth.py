"""The truth of a simulated flight and its file: ``Truth``, ``SimulatedFlight``, ``<bag>.truth.npz``.

``write_simulation`` (``sim.flight``) writes the truth file beside the bag; ``load_truth`` and
``load_truth_parameters`` read it back for the estimation pipeline and the report, and
``wake_wind_error`` scores an estimated wind against it. This module imports no other module of
``sim`` (and ``sim/__init__`` imports nothing), so reading a truth file does not load the simulator.
The file is an .npz: the arrays of ``Truth`` and, as JSON in 'meta', its format number, the scenario,
the seed, the parameters, noise levels, wake windows and attitude model.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flight_state_estimator import outputs
from flight_state_estimator.core.records import FlightRecord, WindSeries
from flight_state_estimator.errors import BagError

__all__ = [
    'SimulatedFlight',
    'Truth',
    'load_truth',
    'load_truth_parameters',
    'save_truth',
    'truth_path',
    'wake_wind_error',
    'write_truth_file',
]

_TRUTH_FORMAT = 1

_TRUTH_ARRAYS = (
    't', 'position', 'orientation', 'velocity', 'velocity_enu', 'angular_velocity', 'specific_force',
    'wind', 'wind_t', 'wind_at_air_data',
)


@dataclass
class Truth:
    """The true flight, in ROS frames.

    At the IMU sample times: t (N,) s (header-stamp clock); position (N, 3) m ENU; orientation (N, 4)
    xyzw FLU -> ENU; velocity (N, 3) m/s inertial velocity in body FLU; velocity_enu (N, 3) m/s;
    angular_velocity (N, 3) rad/s true body rates FLU; wind (N, 3) m/s ENU air-mass velocity at the
    aircraft; specific_force (N, 3) m/s^2 true specific force FLU (what a perfect IMU reads).
    At the air-data times: wind_t (K,) s and wind_at_air_data (K, 3) m/s ENU.
    parameters: true value of every public parameter name that applies (``core.options.PARAMETER_UNITS``).
    noise: white-noise levels of the sensors (0 = not measured): accel/gyro_noise_density, then per
    component pose_position_sigma_x/y/z (m, ENU), pose_attitude_sigma_x/y/z (rad: roll, pitch, yaw for
    the ``euler`` model, body FLU rotation-vector axes for ``misalignment``), air_data_sigma_x/y/z (m/s).
    wake_windows: (start, end) s from the first IMU sample while inside the vortex wake.
    position_outliers: indices of the pose samples made position outliers (``simulate(outlier_fraction=)``;
    not kept in the truth file).
    attitude_model: 'euler' (vertical gyro) or 'misalignment' (AHRS), as in ``core.options.PoseOptions``.
    gyro_bias: the true gyro bias at every IMU sample where it drifts (``long_flight``), else None.
    """

    t: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    velocity_enu: np.ndarray
    angular_velocity: np.ndarray
    wind: np.ndarray
    wind_t: np.ndarray
    wind_at_air_data: np.ndarray
    parameters: dict[str, float]
    noise: dict[str, float]
    wake_windows: list[tuple[float, float]]
    specific_force: np.ndarray
    attitude_model: str = 'euler'
    position_outliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    gyro_bias: np.ndarray | None = None  # (N, 3) rad/s FLU true gyro bias per IMU sample, where it drifts


@dataclass
class SimulatedFlight:
    """What the sensors recorded (``record``, ROS frames) and what really happened (``truth``)."""

    record: FlightRecord
    truth: Truth
    scenario: str
    seed: int


def truth_path(bag_path: str | os.PathLike[str]) -> Path:
    """Where the truth of a simulated bag lives: ``<bag_path>.truth.npz`` beside the bag."""
    bag = Path(bag_path)
    return bag.with_name(bag.name + '.truth.npz')


def save_truth(bag_path: str | os.PathLike[str], flight: SimulatedFlight, *, overwrite: bool = False) -> Path:
    """Write ``flight.truth`` to ``truth_path(bag_path)`` (atomically); returns that path.

    Raises ``BagError`` if it exists and not ``overwrite`` (or was not written by us), or cannot be written.
    """
    path = truth_path(bag_path)
    outputs.write_atomically(outputs.target(outputs.TRUTH, path), lambda at: write_truth_file(at, flight),
                             overwrite=overwrite)
    return path


def write_truth_file(path: Path, flight: SimulatedFlight) -> None:
    """The truth file of ``flight`` at the new ``path`` (an .npz: arrays, and 'meta' as JSON)."""
    truth = flight.truth
    meta = {'format': _TRUTH_FORMAT, 'scenario': flight.scenario, 'seed': flight.seed,
            'parameters': truth.parameters, 'noise': truth.noise, 'wake_windows': truth.wake_windows,
            'attitude_model': truth.attitude_model}
    arrays = {name: np.asarray(getattr(truth, name)) for name in _TRUTH_ARRAYS}
    if truth.gyro_bias is not None:
        arrays['gyro_bias'] = np.asarray(truth.gyro_bias)
    try:
        with path.open('xb') as handle:
            np.savez(handle, allow_pickle=False, meta=np.array(json.dumps(meta)), **arrays)
    except OSError as err:
        raise BagError(f'Writing {path}: {err}') from err


def load_truth(bag_path: str | os.PathLike[str]) -> Truth | None:
    """The truth written beside ``bag_path`` by ``write_simulation``, or None if there is none.

    Raises ``BagError`` naming the file if it exists but cannot be read.
    """
    path = truth_path(bag_path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data['meta']))
            arrays = {name: data[name] for name in _TRUTH_ARRAYS}
            gyro_bias = data['gyro_bias'] if 'gyro_bias' in data.files else None
        windows = [(float(a), float(b)) for a, b in meta['wake_windows']]
        return Truth(**arrays, parameters=dict(meta['parameters']), noise=dict(meta['noise']),
                     wake_windows=windows, attitude_model=str(meta['attitude_model']), gyro_bias=gyro_bias)
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
        raise BagError(f'Reading {path}: {err}') from err


def wake_wind_error(flight: SimulatedFlight, wind: WindSeries) -> float:
    """rms 3-D error (m/s) of an estimated wind (``Estimate.outputs().wind``: ENU at the air-data
    times) against the true one, inside the truth's wake windows: how well the vortex is recovered."""
    t = np.asarray(wind.t) - flight.record.imu.t[0]
    inside = np.zeros(t.size, dtype=bool)
    for start, end in flight.truth.wake_windows:
        inside |= (t >= start) & (t <= end)
    err = np.asarray(wind.velocity)[inside] - flight.truth.wind_at_air_data[inside]
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1))))


def load_truth_parameters(bag_path: str | os.PathLike[str]) -> dict[str, float] | None:
    """Only the true parameter values of ``load_truth`` (its arrays are not read: an hour of truth
    is 0.7 s of decompression for a table's column), or None if there is no truth file."""
    path = truth_path(bag_path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return dict(json.loads(str(data['meta']))['parameters'])
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as err:
        raise BagError(f'Reading {path}: {err}') from err

