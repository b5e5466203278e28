"""Axis conventions: the one place where ROS frames meet the paper's axes.

Inside the core everything is in the paper's axes:

* body ``b``: FRD (x forward, y right, z down); the paper's u, v, w, p, q, r, a_x, a_y, a_z.
* navigation ``n``: NED (x north, y east, z down); the paper's altitude is h = -z_n, x = north, y = east.
* attitude: rotation matrix ``R_nb`` (body FRD -> NED); the paper's Euler angles are
  R_nb = Rz(psi) Ry(theta) Rx(phi).

At the boundary (``core.records``) everything is ROS (REP-103): body FLU, world ENU, quaternions
(x, y, z, w) rotating FLU into ENU, and ROS roll, pitch, yaw = intrinsic Z-Y-X angles of that rotation.
Then ROS roll = phi, ROS pitch = -theta, ROS yaw = pi/2 - psi.

Rotation helpers (exp/log maps and the right Jacobian of SO(3)) are batched over leading axes.
Attitude errors are left (navigation-frame) rotation vectors: R_true = Exp(dphi_n) R.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = [
    'FLU_FROM_FRD',
    'ENU_FROM_NED',
    'R_nb_from_ros_quaternion',
    'euler_from_R',
    'euler_rate_matrix',
    'exp_so3',
    'log_so3',
    'paper_euler_from_ros_rpy',
    'R_from_euler',
    'right_jacobian',
    'right_jacobian_inv',
    'ros_quaternion_from_R_nb',
    'ros_rpy_covariance',
    'ros_rpy_from_paper_euler',
    'skew',
    'wrap_angle',
]

#: v_flu = FLU_FROM_FRD @ v_frd (and back: the matrix is its own inverse).
FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])
#: v_enu = ENU_FROM_NED @ v_ned (and back).
ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def wrap_angle(a: ArrayLike) -> np.ndarray:
    """Angle(s) wrapped into [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices [v]x of shape (..., 3, 3) for v of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def _angle_terms(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """sin(t)/t, (1-cos t)/t^2, (t - sin t)/t^3 with Taylor series near 0 (no division by ~0)."""
    t2 = theta * theta
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (safe - np.sin(safe)) / (safe**3))
    return a, b, c


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices Exp(phi) (Rodrigues) for rotation vectors phi (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    a, b, _ = _angle_terms(theta)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors Log(R) (..., 3) of rotation matrices (..., 3, 3); robust near 0 and pi."""
    q = quaternion_from_R(R)
    w = np.clip(q[..., 3], -1.0, 1.0)
    sign = np.where(w < 0.0, -1.0, 1.0)
    w = w * sign
    xyz = q[..., :3] * sign[..., None]
    s = np.linalg.norm(xyz, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = s < 1e-12
    scale = np.where(small, 2.0 / np.where(w == 0.0, 1.0, w), angle / np.where(small, 1.0, s))
    return xyz * scale[..., None]


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian Jr(phi) of SO(3): Exp(phi + d) = Exp(phi) Exp(Jr(phi) d) to first order."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    _, b, c = _angle_terms(theta)
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye - b[..., None, None] * k + c[..., None, None] * (k @ k)


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse of the right Jacobian: Log(Exp(phi) Exp(d)) = phi + Jr^-1(phi) d to first order."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    small = theta < 1e-4
    safe = np.where(small, 1.0, theta)
    coef = np.where(
        small,
        1.0 / 12.0 + theta**2 / 720.0,
        1.0 / safe**2 - (1.0 + np.cos(safe)) / (2.0 * safe * np.sin(np.where(small, 1.0, safe))),
    )
    k = skew(phi)
    eye = np.broadcast_to(np.eye(3), k.shape)
    return eye + 0.5 * k + coef[..., None, None] * (k @ k)


def quaternion_from_R(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (x, y, z, w) with w >= 0 of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    shape = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    m00, m11, m22 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    traces = np.stack([1.0 + m00 - m11 - m22, 1.0 - m00 + m11 - m22, 1.0 - m00 - m11 + m22,
                       1.0 + m00 + m11 + m22], axis=-1)
    # Shepperd's method: of four algebraically equal forms, use the one with the largest divisor; each
    # form is evaluated only on its own matrices.
    best = np.argmax(traces, axis=-1)
    q = np.empty((R.shape[0], 4))
    for form in range(4):
        sel = np.flatnonzero(best == form)
        if sel.size == 0:
            continue
        r = R[sel]
        s = 2.0 * np.sqrt(np.maximum(traces[sel, form], 1e-30))
        d10, d01 = r[:, 1, 0] + r[:, 0, 1], r[:, 1, 0] - r[:, 0, 1]
        d20, d02 = r[:, 2, 0] + r[:, 0, 2], r[:, 0, 2] - r[:, 2, 0]
        d21, d12 = r[:, 2, 1] + r[:, 1, 2], r[:, 2, 1] - r[:, 1, 2]
        forms = ((0.25 * s, d10 / s, d20 / s, d12 / s), (d10 / s, 0.25 * s, d21 / s, d02 / s),
                 (d20 / s, d21 / s, 0.25 * s, d01 / s), (d12 / s, d02 / s, d01 / s, 0.25 * s))
        q[sel] = np.stack(forms[form], axis=-1)
    q = q * np.where(q[:, 3:4] < 0.0, -1.0, 1.0)
    return (q / np.linalg.norm(q, axis=-1, keepdims=True)).reshape(shape + (4,))


def R_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) as (x, y, z, w); normalised first."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def R_nb_from_ros_quaternion(q_enu_flu: np.ndarray) -> np.ndarray:
    """Body FRD -> NED rotation matrices from ROS quaternions (x, y, z, w) FLU -> ENU."""
    return ENU_FROM_NED @ R_from_quaternion(q_enu_flu) @ FLU_FROM_FRD


def ros_quaternion_from_R_nb(R_nb: np.ndarray) -> np.ndarray:
    """ROS quaternions (x, y, z, w), FLU -> ENU, from body FRD -> NED rotation matrices."""
    return quaternion_from_R(ENU_FROM_NED @ R_nb @ FLU_FROM_FRD)


def R_from_euler(theta: ArrayLike, phi: ArrayLike, psi: ArrayLike) -> np.ndarray:
    """R_nb = Rz(psi) Ry(theta) Rx(phi) for the paper's pitch theta, roll phi, heading psi (rad)."""
    theta, phi, psi = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (theta, phi, psi)))
    ct, st, cf, sf, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi), np.cos(psi), np.sin(psi)
    R = np.empty(theta.shape + (3, 3))
    R[..., 0, 0] = ct * cp
    R[..., 0, 1] = sf * st * cp - cf * sp
    R[..., 0, 2] = cf * st * cp + sf * sp
    R[..., 1, 0] = ct * sp
    R[..., 1, 1] = sf * st * sp + cf * cp
    R[..., 1, 2] = cf * st * sp - sf * cp
    R[..., 2, 0] = -st
    R[..., 2, 1] = sf * ct
    R[..., 2, 2] = cf * ct
    return R


def euler_from_R(R_nb: np.ndarray) -> np.ndarray:
    """The paper's (theta, phi, psi) (..., 3) in rad of R_nb; psi in [-pi, pi)."""
    R_nb = np.asarray(R_nb, dtype=float)
    theta = np.arcsin(np.clip(-R_nb[..., 2, 0], -1.0, 1.0))
    phi = np.arctan2(R_nb[..., 2, 1], R_nb[..., 2, 2])
    psi = np.arctan2(R_nb[..., 1, 0], R_nb[..., 0, 0])
    return np.stack([theta, phi, wrap_angle(psi)], axis=-1)


def euler_rate_matrix(euler: np.ndarray) -> np.ndarray:
    """E (..., 3, 3) with dphi_n = E @ d(theta, phi, psi): Euler increments as a nav rotation vector.

    Columns: heading-rotated pitch axis Rz(psi) e_y, body roll axis Rz(psi) Ry(theta) e_x, and e_z.
    Singular at theta = +/-90 deg (the Euler angles are, not the attitude).
    """
    theta, psi = euler[..., 0], euler[..., 2]
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    E = np.zeros(euler.shape[:-1] + (3, 3))
    E[..., 0, 0], E[..., 1, 0] = -sp, cp
    E[..., 0, 1], E[..., 1, 1], E[..., 2, 1] = ct * cp, ct * sp, -st
    E[..., 2, 2] = 1.0
    return E


def ros_rpy_from_paper_euler(euler: np.ndarray) -> np.ndarray:
    """ROS (roll, pitch, yaw) of FLU in ENU from the paper's (theta, phi, psi) of FRD in NED."""
    euler = np.asarray(euler, dtype=float)
    return np.stack([euler[..., 1], -euler[..., 0], wrap_angle(np.pi / 2 - euler[..., 2])], axis=-1)


def ros_rpy_covariance(rpy: np.ndarray, rotation_covariance: np.ndarray) -> np.ndarray:
    """(..., 3, 3) covariance of ROS (roll, pitch, yaw) from that of a rotation error about the fixed
    (ENU) axes, R' = Exp(d) R, as the odometry's pose covariance holds it.

    d = E d(roll, pitch, yaw) with the columns of E the roll axis Rz(yaw) Ry(pitch) e_x, the pitch axis
    Rz(yaw) e_y and e_z; so Cov = E^-1 C E^-T. At pitch +/-90 deg E is singular (the angles are, not the
    attitude): the pitch is clipped 1e-6 rad short of it.
    """
    rpy = np.asarray(rpy, dtype=float)
    pitch = np.clip(rpy[..., 1], -np.pi / 2 + 1e-6, np.pi / 2 - 1e-6)
    cy, sy, cp, sp = np.cos(rpy[..., 2]), np.sin(rpy[..., 2]), np.cos(pitch), np.sin(pitch)
    E = np.zeros(rpy.shape[:-1] + (3, 3))
    E[..., 0, 0], E[..., 1, 0], E[..., 2, 0] = cy * cp, sy * cp, -sp
    E[..., 0, 1], E[..., 1, 1] = -sy, cy
    E[..., 2, 2] = 1.0
    Einv = np.linalg.inv(E)
    cov = Einv @ np.asarray(rotation_covariance, dtype=float) @ np.swapaxes(Einv, -1, -2)
    return 0.5 * (cov + np.swapaxes(cov, -1, -2))


def paper_euler_from_ros_rpy(rpy: np.ndarray) -> np.ndarray:
    """The paper's (theta, phi, psi) from ROS (roll, pitch, yaw); inverse of ros_rpy_from_paper_euler."""
    rpy = np.asarray(rpy, dtype=float)
    return np.stack([-rpy[..., 1], rpy[..., 0], wrap_angle(np.pi / 2 - rpy[..., 2])], axis=-1)


def quaternion_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products a * b of (x, y, z, w) quaternions, batched."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quaternion_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotation vectors (..., 3)."""
    phi = np.asarray(phi, dtype=float)
    half = 0.5 * np.linalg.norm(phi, axis=-1)
    small = half < 1e-8
    k = np.where(small, 0.5 - half**2 / 12.0, np.sin(half) / np.where(small, 1.0, 2.0 * half))
    return np.concatenate([phi * k[..., None], np.cos(half)[..., None]], axis=-1)


def cumulative_quaternion_product(q: np.ndarray) -> np.ndarray:
    """Prefix products P_k = q_0 * q_1 * ... * q_k of (N, 4) quaternions, vectorised.

    Hillis-Steele scan: log2(N) batched passes, no Python loop per sample; rounding grows with
    log N rather than N.
    """
    out = np.array(q, dtype=float, copy=True)
    n = out.shape[0]
    shift = 1
    while shift < n:
        out[shift:] = quaternion_multiply(out[:-shift], out[shift:])
        shift *= 2
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
