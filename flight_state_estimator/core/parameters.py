"""The parameter vector gamma = (s_0, m_b, s_b) of the paper (Eq. 14), with names, frames and units.

Internally gamma is a set of 3-vectors in the paper's axes (blocks below). The initial attitude is the
one exception: it is held as a rotation matrix R0 and updated multiplicatively, R0 <- Exp(B c) R0, where
c are the three attitude coordinates about the heading frame of R0 (forward-level, right-level, down),
so no Euler singularity enters the estimate. Publicly every parameter has a ROS name and unit
(``options.PARAMETER_UNITS``): public = sign * internal for the linear blocks, and roll0, pitch0, yaw0
are the ROS angles of R0 (their standard errors through the Euler-angle Jacobian).

Fixing roll0 / pitch0 / yaw0 fixes the corresponding heading-frame coordinate (yaw0: rotation about the
vertical; at level attitude these are exactly roll, pitch and yaw).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .frames import (
    R_from_euler,
    euler_from_R,
    euler_rate_matrix,
    exp_so3,
    paper_euler_from_ros_rpy,
    ros_rpy_from_paper_euler,
    wrap_angle,
)
from .options import PARAMETER_UNITS

__all__ = ['BLOCKS', 'ParameterLayout', 'ParameterSpec', 'ParameterValues', 'heading_basis']

#: Internal blocks of three in gamma order; frames are internal (NED / FRD).
BLOCKS = (
    'position0',  # p0, NED, m
    'velocity0',  # u0, body FRD, m/s
    'attitude0',  # heading-frame coordinates of the update of R0, rad
    'accel_bias',  # FRD, m/s^2
    'gyro_bias',  # FRD, rad/s
    'pose_position_bias',  # NED, m
    'pose_attitude_bias',  # euler: (theta, phi, psi) rad; misalignment: FRD rotation vector, rad
    'air_data_bias',  # FRD, m/s
)
BLOCK_INDEX = {name: i for i, name in enumerate(BLOCKS)}
N_FULL = 3 * len(BLOCKS)

# Public name, internal component, sign per block: public = sign * internal.
_NED_AS_ENU = ((1, 1.0), (0, 1.0), (2, -1.0))  # public x (east), y (north), z (up)
_FRD_AS_FLU = ((0, 1.0), (1, -1.0), (2, -1.0))
_PUBLIC = {
    'position0': (('x0', 'y0', 'z0'), _NED_AS_ENU),
    'velocity0': (('vx0', 'vy0', 'vz0'), _FRD_AS_FLU),
    'attitude0': (('roll0', 'pitch0', 'yaw0'), ((0, 1.0), (1, 1.0), (2, 1.0))),
    'accel_bias': (('accel_bias_x', 'accel_bias_y', 'accel_bias_z'), _FRD_AS_FLU),
    'gyro_bias': (('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z'), _FRD_AS_FLU),
    'pose_position_bias': (('pose_position_bias_x', 'pose_position_bias_y', 'pose_position_bias_z'),
                           _NED_AS_ENU),
    'air_data_bias': (('air_data_bias_x', 'air_data_bias_y', 'air_data_bias_z'), _FRD_AS_FLU),
}
_ATTITUDE_BIAS_PUBLIC = {
    # ROS roll = phi, pitch = -theta, yaw = pi/2 - psi; internal order (theta, phi, psi).
    'euler': (('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'), ((1, 1.0), (0, -1.0), (2, -1.0))),
    'misalignment': (('pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z'), _FRD_AS_FLU),
}


@dataclass(frozen=True)
class ParameterSpec:
    """One public parameter: its name, unit and where it sits in the internal coordinates."""

    name: str
    unit: str
    block: str
    component: int  # internal component within the block
    sign: float

    @property
    def index(self) -> int:
        """Position in the full internal coordinate vector (length N_FULL)."""
        return 3 * BLOCK_INDEX[self.block] + self.component


def heading_basis(R0: np.ndarray) -> np.ndarray:
    """B (3, 3): NED axes of the heading frame of R0 (forward-level, right-level, down) as columns.

    Falls back to the body z axis projected on the horizontal when the nose points vertically.
    """
    fwd = R0[:, 0].copy()
    fwd[2] = 0.0
    if np.linalg.norm(fwd) < 1e-6:
        fwd = -np.sign(R0[2, 0]) * R0[:, 2].copy()
        fwd[2] = 0.0
    fwd /= np.linalg.norm(fwd)
    down = np.array([0.0, 0.0, 1.0])
    right = np.cross(down, fwd)
    return np.column_stack([fwd, right, down])


@dataclass
class ParameterValues:
    """Current value of every internal parameter block (internal axes)."""

    p0: np.ndarray
    u0: np.ndarray
    R0: np.ndarray
    accel_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gyro_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pose_position_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    pose_attitude_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    air_data_bias: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def copy(self) -> ParameterValues:
        return ParameterValues(**{k: np.array(v, copy=True) for k, v in self.__dict__.items()})

    def block(self, name: str) -> np.ndarray:
        """The internal 3-vector of a linear block (not attitude0)."""
        return {'position0': self.p0, 'velocity0': self.u0}.get(name, getattr(self, name, None))

    def stepped(self, free: np.ndarray, step: np.ndarray) -> ParameterValues:
        """A copy with step (len(free)) added on the free internal coordinates; R0 multiplicatively."""
        out = self.copy()
        full = np.zeros(N_FULL)
        full[free] = step
        att = full[3 * BLOCK_INDEX['attitude0']: 3 * BLOCK_INDEX['attitude0'] + 3]
        out.R0 = exp_so3(heading_basis(self.R0) @ att) @ self.R0
        for name in BLOCKS:
            if name == 'attitude0':
                continue
            i = 3 * BLOCK_INDEX[name]
            out.block(name)[...] += full[i:i + 3]
        return out


class ParameterLayout:
    """Which parameters exist and which are free, and the public <-> internal mapping."""

    def __init__(self, specs: list[ParameterSpec], free_names: set[str], attitude_model: str):
        self.specs = specs
        self.attitude_model = attitude_model
        self.by_name = {s.name: s for s in specs}
        self.free_specs = [s for s in specs if s.name in free_names]
        self.free = np.array([s.index for s in self.free_specs], dtype=int)

    @classmethod
    def build(cls, exists: dict[str, tuple[bool, bool, bool]], fixed: set[str], attitude_model: str):
        """exists: block -> which of its three public components are part of the estimate."""
        specs, free = [], set()
        for block in BLOCKS:
            names, mapping = (_ATTITUDE_BIAS_PUBLIC[attitude_model] if block == 'pose_attitude_bias'
                              else _PUBLIC[block])
            for j, (name, (comp, sign)) in enumerate(zip(names, mapping)):
                if not exists.get(block, (False,) * 3)[j]:
                    continue
                specs.append(ParameterSpec(name, PARAMETER_UNITS[name], block, comp, sign))
                if name not in fixed:
                    free.add(name)
        return cls(specs, free, attitude_model)

    @property
    def free_names(self) -> list[str]:
        return [s.name for s in self.free_specs]

    def public_values(self, values: ParameterValues) -> dict[str, float]:
        """Every existing parameter's public value (ROS frames and units)."""
        rpy = ros_rpy_from_paper_euler(euler_from_R(values.R0))
        out = {}
        for s in self.specs:
            if s.block == 'attitude0':
                out[s.name] = float(rpy[s.component])
            else:
                out[s.name] = float(s.sign * values.block(s.block)[s.component])
        return out

    def public_jacobian(self, values: ParameterValues) -> np.ndarray:
        """T (n_specs, N_FULL): d(public values) / d(internal coordinates) at ``values``."""
        T = np.zeros((len(self.specs), N_FULL))
        euler = euler_from_R(values.R0)
        # d(theta, phi, psi) = E^-1 dphi_n, dphi_n = B dc; ROS roll = phi, pitch = -theta, yaw = -psi + c.
        with np.errstate(all='ignore'):
            d_euler = np.linalg.solve(euler_rate_matrix(euler), heading_basis(values.R0))
        d_rpy = np.array([d_euler[1], -d_euler[0], -d_euler[2]])
        i_att = 3 * BLOCK_INDEX['attitude0']
        for row, s in enumerate(self.specs):
            if s.block == 'attitude0':
                T[row, i_att:i_att + 3] = d_rpy[s.component]
            else:
                T[row, s.index] = s.sign
        return T

    def apply_public(self, values: ParameterValues, public: dict[str, float]) -> ParameterValues:
        """A copy with some public values imposed (initial guesses); roll0/pitch0/yaw0 via R0."""
        out = values.copy()
        rpy = ros_rpy_from_paper_euler(euler_from_R(out.R0))
        att_given = False
        for name, value in public.items():
            s = self.by_name.get(name)
            if s is None:
                continue
            if s.block == 'attitude0':
                rpy[s.component] = value
                att_given = True
            else:
                out.block(s.block)[s.component] = s.sign * value
        if att_given:
            v_n = out.R0 @ values.u0
            out.R0 = R_from_euler(*paper_euler_from_ros_rpy(rpy))
            if not any(self.by_name.get(n) and self.by_name[n].block == 'velocity0' for n in public):
                out.u0 = out.R0.T @ v_n  # the data-derived velocity over ground stays as it was
        return out

    def prior_residuals(
        self, values: ParameterValues, prior: dict[str, tuple[float, float]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Whitened prior residuals (public - prior) / sigma and their Jacobian on the free coordinates.

        With these rows appended, the normal matrix is the paper's Q + sum A^T W A and the right-hand side
        carries Q (gamma_0 - gamma).
        """
        names = [n for n in prior if n in self.by_name]
        if not names:
            return np.zeros(0), np.zeros((0, self.free.size))
        pub = self.public_values(values)
        T = self.public_jacobian(values)
        rows = [self.specs.index(self.by_name[n]) for n in names]
        r = np.empty(len(names))
        for i, n in enumerate(names):
            diff = pub[n] - prior[n][0]
            if self.by_name[n].block == 'attitude0':
                diff = float(wrap_angle(diff))
            r[i] = diff / prior[n][1]
        sig = np.array([prior[n][1] for n in names])
        return r, T[rows][:, self.free] / sig[:, None]
