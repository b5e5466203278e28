"""Physical plausibility of recorded data, checked before the solver ever sees it.

A value no instrument on a flying vehicle can produce is not data: integrated or fitted, it turns into
a solver failure blamed on a parameter (a 1e6 m/s^2 IMU spike ends as "not converged", three air-data
samples at 1e30 as a wind of 1e29 m/s). ``core.repair`` asks these functions, per topic, and turns
each finding into a counted ``Repair`` (samples dropped, quaternions normalized, sigmas raised to a
floor) or a one-line ``InputError`` naming the topic and the stamp (docs/bad-input.md). The limits
come from physics where the configuration gives none (``options.RepairOptions``):

- stamps: 0 <= t <= 2^31 - 1 s (a ROS Time's seconds are int32; rosbag2 record times are unsigned);
- IMU magnitudes: beyond the full scale of common MEMS sensors, 16 g and 2000 deg/s, unless
  ``imu.accel_range`` / ``imu.gyro_range`` give the sensor's own (then a value at it is saturated);
- air data: a speed above ``air_data.max_speed`` (Mach 3 at altitude by default), angles beyond
  +-pi (angle of attack) and +-pi/2 (sideslip);
- GNSS fixes: latitude beyond +-90 deg, longitude beyond +-180 deg, heights off the Earth;
- positions far from the track: farther than ``input.outlier_distance`` and ``OUTLIER_SCALES`` robust
  scales from the median of the samples around them (a tracker's wild point, a GNSS jump);
- quaternions: normalized when their norm is off by more than ``QUATERNION_TOLERANCE``; a (near) zero
  one carries no attitude and is dropped;
- measurement sigmas from a message's covariance: raised to ``SIGMA_FLOOR`` (no instrument is more
  precise, and a smaller one overflows the weights);
- the IMU rate against the dynamics: the body may turn at most ``imu.max_rotation_step`` between two
  samples, else the strapdown integration errs beyond the error bars (XV-5 at 5 Hz: parameters 5
  standard errors off) and the flight is refused naming the rate it needs;
- the IMU's frame: a vehicle that does not fall has a mean specific force pointing up, +g on body z
  (FLU); one pointing down is an IMU in FRD (PX4) read as FLU, one far from g an IMU in other units.

Arrays only (numpy); ROS frames and SI units as ``core.records``.
"""

from __future__ import annotations

import math

import numpy as np

from .options import SIGMA_FLOOR

__all__ = ['DEFAULT_ACCEL_LIMIT', 'DEFAULT_GYRO_LIMIT', 'MAX_STAMP', 'OUTLIER_SCALES', 'QUATERNION_TOLERANCE',
           'SIGMA_FLOOR', 'air_data_implausible', 'beyond', 'geodetic_implausible',
           'imu_frame_problem', 'imu_rate_problem', 'normalized', 'position_outliers', 'quaternion_norms',
           'stamps_out_of_range']

G = 9.80665  # m/s^2, standard gravity
DEFAULT_ACCEL_LIMIT = 16.0 * G  # m/s^2: the full scale of common MEMS accelerometers
DEFAULT_GYRO_LIMIT = math.radians(2000.0)  # rad/s: the full scale of common MEMS rate gyros
MAX_STAMP = 2**31 - 1  # s: builtin_interfaces/Time.sec is int32
OUTLIER_NEIGHBOURS = 5  # samples on each side whose median is the track at a sample
OUTLIER_SCALES = 10.0  # robust scales (1.4826 MAD of the distances) beyond which a point is off the track
QUATERNION_TOLERANCE = 1e-3  # | |q| - 1 | above this: normalized and counted
DEGENERATE_QUATERNION = 1e-6  # |q| below this (or not finite): no attitude at all
MIN_G_FRACTION, MAX_G_FRACTION = 0.3, 5.0  # the mean |specific force| of a flight, in g
_ALPHA_LIMIT, _BETA_LIMIT = math.pi, math.pi / 2
_LATITUDE_LIMIT, _LONGITUDE_LIMIT = 90.0, 180.0
_HEIGHT_RANGE = (-2_000.0, 100_000.0)  # m above the ellipsoid: from below the Dead Sea to the Karman line


# ------------------------------------------------------------------------------------------- samples


def stamps_out_of_range(t: np.ndarray) -> np.ndarray:
    """(N,) bool: finite stamps (s) before 0 or after ``MAX_STAMP`` (no ROS time, no bag record time)."""
    t = np.asarray(t, dtype=np.float64)
    with np.errstate(invalid='ignore'):
        return np.isfinite(t) & ((t < 0.0) | (t > MAX_STAMP))


def beyond(values: np.ndarray, limit: float, *, inclusive: bool = False) -> np.ndarray:
    """(N,) bool: rows of (N, k) ``values`` with a component beyond +-``limit`` (at it, if inclusive)."""
    a = np.abs(np.asarray(values, dtype=np.float64).reshape(len(values), -1))
    with np.errstate(invalid='ignore'):
        return np.asarray(((a >= limit) if inclusive else (a > limit)).any(axis=1))


def air_data_implausible(values: np.ndarray, encoding: str, max_speed: float) -> np.ndarray:
    """(K,) bool: air-data samples (K, 3) in ``encoding`` that no flight gives: a speed above
    ``max_speed`` m/s (velocity: |v|; airspeed: |x|), an angle of attack beyond +-pi or a sideslip beyond
    +-pi/2 rad (airspeed_angles)."""
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(invalid='ignore', over='ignore'):
        if encoding == 'velocity':
            return np.linalg.norm(v, axis=1) > max_speed
        bad = np.abs(v[:, 0]) > max_speed
        if encoding == 'airspeed_angles':
            bad |= (np.abs(v[:, 1]) > _ALPHA_LIMIT) | (np.abs(v[:, 2]) > _BETA_LIMIT)
        return bad


def geodetic_implausible(latitude: np.ndarray, longitude: np.ndarray, height: np.ndarray) -> np.ndarray:
    """(M,) bool: GNSS fixes off the Earth: |latitude| > 90 deg, |longitude| > 180 deg, or an ellipsoidal
    height outside -2 km .. 100 km."""
    lat, lon, h = (np.asarray(x, dtype=np.float64) for x in (latitude, longitude, height))
    with np.errstate(invalid='ignore'):
        return (np.abs(lat) > _LATITUDE_LIMIT) | (np.abs(lon) > _LONGITUDE_LIMIT) | (h < _HEIGHT_RANGE[0]) \
            | (h > _HEIGHT_RANGE[1])


def _running_median(x: np.ndarray, k: int) -> np.ndarray:
    """Median of x[i - k : i + k + 1] (clipped at the ends) for every i of the (N,) array x."""
    n = x.size
    padded = np.concatenate([np.full(k, x[0]), x, np.full(k, x[-1])])
    out = np.empty(n)
    block = 65536  # rows at a time: the windows of an hour at 100 Hz would take 300 MB at once
    for start in range(0, n, block):
        stop = min(n, start + block)
        windows = np.lib.stride_tricks.sliding_window_view(padded[start:stop + 2 * k], 2 * k + 1)
        out[start:stop] = np.median(windows, axis=1)
    return out


def position_outliers(positions: np.ndarray, min_distance: float) -> np.ndarray:
    """(M,) bool: positions (M, 3) m in time order that lie far from the track.

    The track at sample i is the per-axis median of the ``OUTLIER_NEIGHBOURS`` samples on either side;
    a sample is off it when its distance d_i from it exceeds both ``min_distance`` and
    ``OUTLIER_SCALES`` robust scales of all distances (1.4826 x their median): a loose rule, meant for
    wild points, not for noise. Fewer than 2 k + 1 samples: none. ``min_distance`` 0: not checked.
    """
    p = np.asarray(positions, dtype=np.float64)
    m = len(p)
    k = OUTLIER_NEIGHBOURS
    if min_distance <= 0 or m < 2 * k + 1:
        return np.zeros(m, dtype=bool)
    track = np.column_stack([_running_median(p[:, j], k) for j in range(p.shape[1])])
    with np.errstate(over='ignore', invalid='ignore'):
        distance = np.linalg.norm(p - track, axis=1)
    scale = 1.4826 * float(np.median(distance))
    return distance > max(min_distance, OUTLIER_SCALES * scale)


def quaternion_norms(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(degenerate, off): (M,) bool masks of (M, 4) quaternions with (near) zero or non-finite norm, and
    of the others whose norm differs from 1 by more than ``QUATERNION_TOLERANCE``. The norm is taken of
    the quaternion scaled by its largest component, so 1e-300-sized ones do not underflow to zero."""
    q = np.asarray(q, dtype=np.float64)
    with np.errstate(invalid='ignore', over='ignore', divide='ignore'):
        largest = np.abs(q).max(axis=1)
        norm = largest * np.linalg.norm(q / np.where(largest > 0, largest, 1.0)[:, None], axis=1)
        degenerate = ~np.isfinite(norm) | (norm < DEGENERATE_QUATERNION)
        off = ~degenerate & (np.abs(norm - 1.0) > QUATERNION_TOLERANCE)
    return degenerate, off


def normalized(q: np.ndarray) -> np.ndarray:
    """(M, 4) quaternions scaled to unit norm (none may be degenerate)."""
    q = np.asarray(q, dtype=np.float64)
    largest = np.abs(q).max(axis=1, keepdims=True)
    scaled = q / largest
    return scaled / np.linalg.norm(scaled, axis=1, keepdims=True)


# -------------------------------------------------------------------------------------------- IMU


#: rad the body may turn between two IMU samples before the rate is worth a warning: below it the
#: strapdown integration's error is far below any IMU's noise; up to ``max_rotation_step`` it may not be
#: (the simulated XV-5 flight at 5 Hz, 0.023 rad, estimates parameters 5 standard errors off, while a real
#: 50-Hz multirotor log at 0.037 rad matches a factor-graph smoother): the fit-quality gate judges.
CAREFUL_ROTATION_STEP = 0.015


def imu_rotation_step(t: np.ndarray, angular_velocity: np.ndarray) -> tuple[float, float]:
    """(rotation between samples rad, median interval s): the 99th percentile of |omega| x the median
    interval of the IMU samples (t (N,) s sorted, rates (N, 3) rad/s body); (0, 0) when not known."""
    t = np.asarray(t, dtype=np.float64)
    if t.size < 3:
        return 0.0, 0.0
    dt = float(np.median(np.diff(t)))
    if not dt > 0:
        return 0.0, 0.0
    rates = np.linalg.norm(np.asarray(angular_velocity, dtype=np.float64), axis=1)
    return float(np.percentile(rates, 99)) * dt, dt


def imu_rate_problem(t: np.ndarray, angular_velocity: np.ndarray, max_rotation_step: float,
                     careful: float = CAREFUL_ROTATION_STEP) -> tuple[str, str] | None:
    """Why the IMU samples are too slow for the dynamics: ('error', text) beyond ``max_rotation_step``
    rad between samples (the strapdown integration cannot follow the body), ('warning', text) beyond
    ``careful`` (its error may reach the error bars), else None; ``max_rotation_step`` 0: not checked.
    The text names the rate and the rate the flight needs."""
    if max_rotation_step <= 0:
        return None
    step, dt = imu_rotation_step(t, angular_velocity)
    careful = min(careful, max_rotation_step)
    if step <= careful:
        return None
    needed = math.ceil(step / careful / dt)
    rate, turns = f'{1.0 / dt:.3g} Hz', f'the body turns up to {step:.3g} rad between two samples'
    if step > max_rotation_step:
        return 'error', (f'{rate} is too slow for the dynamics of this flight: {turns} (99th percentile; '
                         f'imu.max_rotation_step {max_rotation_step:g} rad), too far to integrate: record '
                         f'the IMU at {needed} Hz or more')
    return 'warning', (f'{rate} is slow for the dynamics of this flight: {turns} (99th percentile, above '
                       f'{careful:g} rad): the integration error may reach the error bars (see the '
                       f'fit-quality gate); record the IMU at {needed} Hz or more')


def imu_frame_problem(linear_acceleration: np.ndarray, gravity: float = G) -> str | None:
    """Why the specific force (N, 3) m/s^2 does not fit a body FLU IMU of a vehicle that does not fall.

    Its mean over the flight points up, about +g on body z: a mean z below -g/2 is an IMU in FRD (PX4)
    read as FLU; a mean magnitude outside 0.3 .. 5 g an IMU in other units (g, mg, cm/s^2). None: fits.
    """
    f = np.asarray(linear_acceleration, dtype=np.float64)
    if len(f) < 10:
        return None
    mean = f.mean(axis=0)
    magnitude = float(np.linalg.norm(f, axis=1).mean())
    if mean[2] < -0.5 * gravity:
        return (f'the specific force points down (mean z {mean[2]:.3g} m/s^2; a body FLU IMU of a vehicle '
                'that does not fall reads about +9.81 up): the IMU looks like FRD (PX4) read as FLU; convert '
                'it (y and z negated), or give the body frame in /tf_static')
    if not MIN_G_FRACTION * gravity <= magnitude <= MAX_G_FRACTION * gravity:
        return (f'the specific force averages {magnitude:.4g} m/s^2 over the flight, not about g '
                f'({gravity:.4g}): the IMU looks like it is in other units (g, mg?); linear_acceleration '
                'must be in m/s^2')
    return None
