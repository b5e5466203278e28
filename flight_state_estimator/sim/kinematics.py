"""Truth kinematics: from the jets of a flight path and its attitude to the true state in ROS frames.

A truth flight is a set of smooth analytic functions of tau (s from the first IMU sample): the ENU
position p(tau) and the ROS roll, pitch, yaw (intrinsic Z-Y-X angles of body FLU in ENU), each a
``sim.jets.Jet``, so velocity, acceleration and body rates carry no discretisation error at all. The
attitude itself is built from the path where an aircraft would do so (heading into the relative wind,
coordinated bank, lift-fan thrust along body z), which is why the path needs its third derivative:

    v_n = dp/dtau,   a_n = d2p/dtau2,   f_b = R^T (a_n - g_n)   with g_n = (0, 0, -9.80665) m/s^2
    omega_b = (roll' - yaw' sin(pitch),
               pitch' cos(roll) + yaw' cos(pitch) sin(roll),
               -pitch' sin(roll) + yaw' cos(pitch) cos(roll))     (Z-Y-X Euler rates to FLU rates)

so a level aircraft at rest reads f_b = (0, 0, +g), as ROS IMUs do. None of this uses the paper's
kinematic equations (1)-(9), so a simulated flight is an independent check of the estimator.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .jets import Jet, atan2, cos, sin, sqrt, time_jet

GRAVITY = 9.80665  # m/s^2, g_n = (0, 0, -GRAVITY) in ENU


@dataclass
class Motion:
    """Jets of a truth flight: ENU position (order >= 3) and ROS roll, pitch, yaw (order >= 1)."""

    position: tuple[Jet, Jet, Jet]
    roll: Jet
    pitch: Jet
    yaw: Jet


@dataclass
class State:
    """Truth evaluated at times tau (N,): arrays in ROS frames, SI units."""

    tau: np.ndarray
    position: np.ndarray  # (N, 3) m ENU
    velocity_enu: np.ndarray  # (N, 3) m/s
    acceleration_enu: np.ndarray  # (N, 3) m/s^2
    rpy: np.ndarray  # (N, 3) rad, ROS roll, pitch, yaw
    rotation: Rotation  # body FLU -> ENU
    omega_b: np.ndarray  # (N, 3) rad/s FLU
    specific_force_b: np.ndarray  # (N, 3) m/s^2 FLU
    velocity_b: np.ndarray  # (N, 3) m/s FLU


MotionFn = Callable[[Jet], Motion]


def specific_force(rotation: Rotation, acceleration_enu: np.ndarray) -> np.ndarray:
    """f_b = R^T (a_n - g_n), g_n = (0, 0, -g): (0, 0, +g) when level at rest. FLU, m/s^2."""
    return rotation.inv().apply(np.asarray(acceleration_enu) + np.array([0.0, 0.0, GRAVITY]))


def _body_rates(rpy: np.ndarray, rpy_rate: np.ndarray) -> np.ndarray:
    """FLU body rates (N, 3) rad/s from ROS Z-Y-X angles (N, 3) and their rates (N, 3)."""
    roll, pitch = rpy[:, 0], rpy[:, 1]
    droll, dpitch, dyaw = rpy_rate.T
    return np.column_stack([
        droll - dyaw * np.sin(pitch),
        dpitch * np.cos(roll) + dyaw * np.cos(pitch) * np.sin(roll),
        -dpitch * np.sin(roll) + dyaw * np.cos(pitch) * np.cos(roll),
    ])


def evaluate(motion: MotionFn, tau: np.ndarray) -> State:
    """Evaluate a truth flight at times tau (s from the first IMU sample)."""
    m = motion(time_jet(tau))
    p = np.stack([c.c[:3] for c in m.position], axis=-1)  # (3 derivatives, N, 3 axes)
    angles = (m.roll, m.pitch, m.yaw)
    rpy = np.column_stack([a.value for a in angles])
    rpy_rate = np.column_stack([a.c[1] for a in angles])
    rotation = Rotation.from_euler('ZYX', rpy[:, ::-1])
    return State(
        tau=np.asarray(tau, dtype=float), position=p[0], velocity_enu=p[1], acceleration_enu=p[2],
        rpy=rpy, rotation=rotation, omega_b=_body_rates(rpy, rpy_rate),
        specific_force_b=specific_force(rotation, p[2]), velocity_b=rotation.inv().apply(p[1]),
    )


def heading_frame(east: Jet, north: Jet, yaw: Jet) -> tuple[Jet, Jet]:
    """ENU horizontal components rotated into the yaw-aligned frame (forward, left)."""
    c, s = cos(yaw), sin(yaw)
    return c * east + s * north, c * north - s * east


def coordinated_roll(position: tuple[Jet, Jet, Jet], yaw: Jet, pitch: Jet) -> Jet:
    """Roll that puts the specific force in the body x-z plane (no lateral specific force)."""
    ae, an, au = (c.deriv().deriv() for c in position)
    f1, f2 = heading_frame(ae, an, yaw)
    f3 = au + GRAVITY
    return atan2(-f2, f1 * sin(pitch) + f3 * cos(pitch))


def fixed_wing_motion(position: tuple[Jet, Jet, Jet], wind: np.ndarray, alpha: Jet | float,
                      extra_roll: Jet | None = None) -> Motion:
    """Attitude of an aeroplane on the path: nose into the relative wind (no sideslip w.r.t. the mean
    wind ``wind`` (3,) m/s ENU), pitched up by the angle of attack ``alpha`` (rad) above the flight path,
    banked for a coordinated turn, plus ``extra_roll`` (rad, e.g. an upset)."""
    ve, vn, vu = (c.deriv() for c in position)
    ue, un = ve - wind[0], vn - wind[1]
    yaw = atan2(un, ue)
    pitch = -(atan2(vu - wind[2], sqrt(ue * ue + un * un)) + alpha)
    roll = coordinated_roll(position, yaw, pitch)
    if extra_roll is not None:
        roll = roll + extra_roll
    return Motion(position, roll, pitch, yaw)


def rotate_plane(along: Jet, cross: Jet, angle: float) -> tuple[Jet, Jet]:
    """(along, cross-left) coordinates of an axis at ``angle`` rad from east -> (east, north)."""
    c, s = math.cos(angle), math.sin(angle)
    return c * along - s * cross, s * along + c * cross
