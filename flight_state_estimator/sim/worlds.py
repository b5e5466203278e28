"""Scenario worlds: each scenario's true motion (a jet-valued path and attitude) and air (wind field).

The wind is a mean plus first-order (Dryden-like) Gauss-Markov turbulence, plus, in ``wake_vortex``, a
Lamb-Oseen vortex pair. ``WORLDS`` maps every scenario of ``sim.flight.SCENARIOS`` to its world maker
(duration s, random generator of the turbulence) -> ``World``; the scenarios themselves are described
in ``sim.flight``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq
from scipy.signal import lfilter
from scipy.special import jv

from .jets import Jet, atan2, bump, cos, sin, step, step_integral, time_jet
from .kinematics import (
    GRAVITY,
    Motion,
    MotionFn,
    coordinated_roll,
    fixed_wing_motion,
    heading_frame,
    rotate_plane,
)

_DEG = math.pi / 180.0
_TURBULENCE_DT = 1e-3  # s, grid on which the turbulence is generated (then interpolated)

WindFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


# ----------------------------------------------------------------------------------------------
# Wind
# ----------------------------------------------------------------------------------------------

def _turbulence(rng: np.random.Generator, duration: float, sigma: tuple[float, float, float],
                correlation_time: tuple[float, float, float],
                dt: float = _TURBULENCE_DT) -> Callable[[np.ndarray], np.ndarray]:
    """First-order Gauss-Markov (Dryden-like) turbulence, stationary, per ENU axis.

    sigma m/s and correlation_time s per axis. Generated exactly on a grid of dt s (1 ms), linearly
    interpolated. Returns tau (N,) -> (N, 3) m/s ENU.
    """
    grid = np.arange(-0.1, duration + 0.1, dt)
    sigma_a, tc = np.asarray(sigma, dtype=float), np.asarray(correlation_time, dtype=float)
    decay = np.exp(-dt / tc)
    series = np.empty((grid.size, 3))
    for i in range(3):
        drive = rng.standard_normal(grid.size) * sigma_a[i] * math.sqrt(1.0 - decay[i] ** 2)
        start = decay[i] * sigma_a[i] * rng.standard_normal()
        series[:, i] = lfilter([1.0], [1.0, -decay[i]], drive, zi=[start])[0]
    return lambda tau: np.column_stack([np.interp(tau, grid, series[:, i]) for i in range(3)])


@dataclass(frozen=True)
class _VortexPair:
    """Two counter-rotating Lamb-Oseen vortices parallel to a horizontal axis, sinking together.

    axis: rad from east (ENU yaw of the vortex axes); cross: (2,) m lateral (left of the axis)
    positions; height: m ENU z of both cores at tau_ref s; circulation: (2,) m^2/s about the axis
    direction; core_radius m; sink m/s.
    """

    axis: float
    cross: tuple[float, float]
    height: float
    tau_ref: float
    circulation: tuple[float, float]
    core_radius: float
    sink: float

    def induced(self, tau: np.ndarray, position: np.ndarray) -> np.ndarray:
        """Induced air velocity (N, 3) m/s ENU at times tau (N,) and positions (N, 3) m ENU."""
        e_cross = np.array([-math.sin(self.axis), math.cos(self.axis)])
        c = position[:, :2] @ e_cross
        z_core = self.height - self.sink * (np.asarray(tau) - self.tau_ref)
        v_cross = np.zeros_like(c)
        v_up = np.zeros_like(c)
        for c_core, gamma in zip(self.cross, self.circulation, strict=True):
            dc, dz = c - c_core, position[:, 2] - z_core
            r2 = np.maximum(dc * dc + dz * dz, 1e-12)
            k = gamma / (2.0 * math.pi * r2) * -np.expm1(-r2 / self.core_radius ** 2)
            v_cross -= k * dz
            v_up += k * dc
        return np.column_stack([v_cross * e_cross[0], v_cross * e_cross[1], v_up])


@dataclass
class World:
    """A scenario's truth: the motion, the wind field and the wake windows."""

    motion: MotionFn
    wind: WindFn
    wake_windows: list[tuple[float, float]]
    mean_wind: np.ndarray = field(default_factory=lambda: np.zeros(3))  # m/s ENU, the constant part


def _steady_wind(mean: np.ndarray, turbulence: Callable[[np.ndarray], np.ndarray]) -> WindFn:
    return lambda tau, position: mean + turbulence(tau)


# ----------------------------------------------------------------------------------------------
# Scenarios: truth
# ----------------------------------------------------------------------------------------------

_XV5_HEADING = 30.0 * _DEG  # approach direction and initial yaw, ROS (from east, counter-clockwise)
_XV5_SPEED = 25.0  # m/s initial ground speed
_XV5_WIND = -6.0 * np.array([math.cos(_XV5_HEADING), math.sin(_XV5_HEADING), 0.0])  # 6 m/s headwind


def _xv5_world(duration: float, rng: np.random.Generator) -> World:
    """XV-5 transition: decelerate from 25 m/s at 55 m to a 3 m hover at the map origin.

    The transition takes 40 s (time-compressed for shorter flights, then hover for longer ones).
    The lift fans point the specific force along body z: pitch and roll follow the acceleration
    (flare to ~11 deg nose-up, including a 2 deg nose-up trim); crossrange weaving of +/- 3 m gives
    roll activity of +/- 7 deg; the heading turns slowly from 30 to 34 deg. 6 m/s headwind with
    turbulence of 1 m/s (horizontal, 2 s) and 0.6 m/s (vertical, 1 s).
    """
    s = min(duration, 40.0) / 40.0

    def motion(t: Jet) -> Motion:
        c_dec, w_dec = 18.0 * s, 8.0 * s
        along = _XV5_SPEED * (t - step_integral(t, c_dec, w_dec) - c_dec - 0.5 * w_dec * math.log(2.0))
        weave = 2.5 * sin(2.0 * math.pi * t / 12.0 + 0.5) + 0.6 * sin(2.0 * math.pi * t / 6.0 + 1.0)
        cross = (1.0 - step(t, 32.0 * s, 3.0 * s)) * weave
        up = 3.0 + 52.0 * (1.0 - step(t, 16.0 * s, 6.0 * s))
        east, north = rotate_plane(along, cross, _XV5_HEADING)
        yaw = _XV5_HEADING + 4.0 * _DEG * step(t, 20.0 * s, 8.0 * s)
        ae, an, au = (c.deriv().deriv() for c in (east, north, up))
        f1, _ = heading_frame(ae, an, yaw)
        pitch = atan2(f1, au + GRAVITY) - 2.0 * _DEG
        roll = coordinated_roll((east, north, up), yaw, pitch)
        return Motion((east, north, up), roll, pitch, yaw)

    turbulence = _turbulence(rng, duration, (1.0, 1.0, 0.6), (2.0, 2.0, 1.0))
    return World(motion, _steady_wind(_XV5_WIND, turbulence), [], _XV5_WIND)


_WAKE_SPEED = 120.0  # m/s
_WAKE_AXIS = 20.0 * _DEG  # vortex axes and initial heading (ROS yaw)
_WAKE_TURN = 10.0 * _DEG  # heading change across the wake
_WAKE_SPACING = 40.0  # m between the cores
_WAKE_CORE_RADIUS = 4.0  # m
_WAKE_PEAK = 10.0  # m/s peak tangential velocity of each vortex (at 1.121 core radii)
_WAKE_REACH = 40.0  # m beyond the cores where the induced velocity has fallen to ~1 m/s
_WAKE_NEAR = 3.0  # s added on each side of the crossing: 'near' the wake
_WAKE_MISS = 2.0  # m, the probe passes this far above the cores
_WAKE_ROLL = 15.0 * _DEG  # roll upset at each core


def _wake_path(t: Jet, duration: float) -> tuple[Jet, Jet, Jet]:
    """ENU position of the probe: 120 m/s, a 10 deg left turn, crossing the wake axis at D/2."""
    lateral = _WAKE_SPEED * math.tan(_WAKE_TURN)
    t_turn, w_turn, t_cross = 0.2 * duration, 0.13 * duration, 0.5 * duration
    ramp = step_integral(t, t_turn, w_turn)
    ramp_at_cross = step_integral(time_jet(np.array([t_cross]), 0), t_turn, w_turn).value[0]
    cross = lateral * (ramp - ramp_at_cross)
    east, north = rotate_plane(_WAKE_SPEED * t, cross, _WAKE_AXIS)
    up = 3000.0 + 6.0 * sin(2.0 * math.pi * t / 25.0)
    return east, north, up


def _wake_crossing_time(duration: float, cross: float) -> float:
    """When the probe is ``cross`` m left of the wake axis (its lateral motion is monotonic)."""
    e_cross = np.array([-math.sin(_WAKE_AXIS), math.cos(_WAKE_AXIS)])

    def lateral(tau: float) -> float:
        east, north, _ = _wake_path(time_jet(np.array([tau]), 0), duration)
        return float(east.value[0] * e_cross[0] + north.value[0] * e_cross[1]) - cross

    return brentq(lateral, 0.0, duration, xtol=1e-9)


def _wake_world(duration: float, rng: np.random.Generator) -> World:
    """Learjet probe crossing a transport's vortex pair (Lamb-Oseen, 4 m cores, 10 m/s peak).

    The cores lie 40 m apart on a horizontal axis along the initial heading; a slow 10 deg left turn
    takes the probe across them at ~21 m/s lateral speed around D/2, 2 m above the (sinking) cores. The
    upset adds a +/-15 deg roll excursion at each core; wake windows are the crossing (cores +/- 40 m)
    widened by 3 s each side: the paper zeroes the air-data weight "within (or near)" the wake, and the
    pair's far field stays above the air-data noise (0.3 m/s) for about 3 s on either side.
    """
    half = 0.5 * _WAKE_SPACING
    t_right, t_left = (_wake_crossing_time(duration, c) for c in (-half, half))
    t_in, t_out = (_wake_crossing_time(duration, c) for c in (-half - _WAKE_REACH, half + _WAKE_REACH))
    gamma = _WAKE_PEAK * 2.0 * math.pi * _WAKE_CORE_RADIUS / 0.63817  # peak of Lamb-Oseen profile
    t_mid = 0.5 * duration
    probe_height = _wake_path(time_jet(np.array([t_mid]), 0), duration)[2].value[0]
    pair = _VortexPair(axis=_WAKE_AXIS, cross=(-half, half), height=probe_height - _WAKE_MISS,
                       tau_ref=t_mid, circulation=(-gamma, gamma), core_radius=_WAKE_CORE_RADIUS,
                       sink=gamma / (2.0 * math.pi * _WAKE_SPACING))

    def motion(t: Jet) -> Motion:
        upset = _WAKE_ROLL * (bump(t, t_right, 0.4) - bump(t, t_left, 0.4))
        weave = 2.0 * _DEG * sin(2.0 * math.pi * t / 7.0 + 0.3)
        alpha = 2.5 * _DEG + 0.5 * _DEG * sin(2.0 * math.pi * t / 11.0)
        return fixed_wing_motion(_wake_path(t, duration), np.zeros(3), alpha, upset + weave)

    turbulence = _turbulence(rng, duration, (0.05, 0.05, 0.05), (1.0, 1.0, 1.0))

    def wind(tau: np.ndarray, position: np.ndarray) -> np.ndarray:
        return pair.induced(tau, position) + turbulence(tau)

    return World(motion, wind, [(max(t_in - _WAKE_NEAR, 0.0), min(t_out + _WAKE_NEAR, duration))])


_GNSS_AIRSPEED = 15.0  # m/s
_GNSS_SWING = 2.404825557695773  # rad, heading swing: first zero of J0, so the eight closes
_GNSS_BANK = 30.0 * _DEG  # bank at the tips of the eight
_GNSS_AXIS = 20.0 * _DEG  # mean heading (ROS yaw)
_GNSS_WIND = 5.0 * np.array([math.sqrt(0.5), math.sqrt(0.5), 0.0])  # from the south-west
_GNSS_TERMS = 30  # Bessel terms kept (J_30(2.4) ~ 1e-30)


def _gnss_eight(t: Jet) -> tuple[Jet, Jet]:
    """Air-relative figure-of-eight flown at constant airspeed: heading = axis + swing sin(omega tau).

    Its integral follows from Jacobi-Anger, exp(i A sin x) = sum_n J_n(A) exp(i n x); with J_0(A) = 0
    the eight closes: z = (V / omega) e^{i axis} [sum_even 2 J_n sin(n x) / n - i sum_odd 2 J_n cos(n x) / n].
    Returns (east, north) m relative to the air mass.
    """
    omega = math.tan(_GNSS_BANK) * GRAVITY / (_GNSS_AIRSPEED * _GNSS_SWING)
    scale = _GNSS_AIRSPEED / omega
    along, cross = 0.0 * t, 0.0 * t
    for n in range(1, _GNSS_TERMS + 1):
        weight = 2.0 * scale * float(jv(n, _GNSS_SWING)) / n
        if n % 2 == 0:
            along = along + weight * sin(n * omega * t)
        else:
            cross = cross - weight * cos(n * omega * t)
    return rotate_plane(along, cross, _GNSS_AXIS)


def _gnss_world(duration: float, rng: np.random.Generator, turbulence_dt: float = _TURBULENCE_DT) -> World:
    """Fixed-wing drone: a figure-of-eight (225 m across the mean heading of 20 deg, 85 m along it,
    40 s per eight, bank up to ~31 deg) at 15 m/s airspeed in a 5 m/s south-westerly (so the eight
    drifts north-east over the ground; ground speed 10-20 m/s), with climbs between ~57 m and ~93 m."""

    def motion(t: Jet) -> Motion:
        east, north = _gnss_eight(t)
        up = 75.0 + 14.0 * sin(2.0 * math.pi * t / 60.0) + 4.0 * sin(2.0 * math.pi * t / 23.0 + 1.0)
        position = (east + _GNSS_WIND[0] * t - 150.0, north + _GNSS_WIND[1] * t - 120.0, up)
        return fixed_wing_motion(position, _GNSS_WIND, 4.0 * _DEG)

    turbulence = _turbulence(rng, duration, (0.5, 0.5, 0.3), (3.0, 3.0, 1.5), turbulence_dt)
    return World(motion, _steady_wind(_GNSS_WIND, turbulence), [], _GNSS_WIND)


_CAL_WIND = 6.0 * np.array([-math.sqrt(0.5), math.sqrt(0.5), 0.0])  # from the south-east


def _calibration_world(duration: float, rng: np.random.Generator) -> World:
    """The ``gnss_ahrs`` eight flown with roll doublets (+/-25 deg, 6 s), angle of attack 4 +/- 3 deg
    (5 s) and sideslip +/- 3 deg (7 s), climbing between ~65 m and ~85 m, in a steady 6 m/s wind
    from the south-east: every axis of the IMU and both vanes excited."""

    def motion(t: Jet) -> Motion:
        east, north = _gnss_eight(t)
        up = 75.0 + 10.0 * sin(2.0 * math.pi * t / 30.0)
        position = (east + _CAL_WIND[0] * t - 150.0, north + _CAL_WIND[1] * t - 120.0, up)
        alpha = 4.0 * _DEG + 3.0 * _DEG * sin(2.0 * math.pi * t / 5.0)
        m = fixed_wing_motion(position, _CAL_WIND, alpha, 25.0 * _DEG * sin(2.0 * math.pi * t / 6.0))
        return Motion(m.position, m.roll, m.pitch, m.yaw + 3.0 * _DEG * sin(2.0 * math.pi * t / 7.0 + 1.0))

    def wind(tau: np.ndarray, position: np.ndarray) -> np.ndarray:
        return np.broadcast_to(_CAL_WIND, (np.asarray(tau).size, 3)).copy()

    return World(motion, wind, [], _CAL_WIND)


def _long_flight_world(duration: float, rng: np.random.Generator) -> World:
    """The drone's figure-of-eight for a long record; turbulence on a 10 ms grid (air data at 50 Hz)."""
    return _gnss_world(duration, rng, turbulence_dt=0.01)


WORLDS: dict[str, Callable[[float, np.random.Generator], World]] = {
    'xv5_transition': _xv5_world, 'wake_vortex': _wake_world, 'gnss_ahrs': _gnss_world,
    'multi_source': _gnss_world, 'calibration': _calibration_world, 'platform': _xv5_world,
    'long_flight': _long_flight_world,
}
