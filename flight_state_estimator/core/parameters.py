"""The parameter vector gamma = (s_0, m_b, s_b) of the paper (Eq. 14), with names, frames and units.

Internally gamma is a concatenation of blocks in the paper's axes: the kinematic blocks (initial
conditions and IMU biases, ``KINEMATIC_BLOCKS``), the IMU calibration blocks that are estimated (scale
factors, cross-coupling: ``imu_calibration_block``; kinematic-side too: the states depend on them),
and then the blocks each measurement source declares for itself (its biases, and any other
parameters of its model). The initial attitude is the one
exception: it is held as a rotation matrix R0 and updated multiplicatively, R0 <- Exp(B c) R0, where
c are the three attitude coordinates about the heading frame of R0 (forward-level, right-level, down),
so no Euler singularity enters the estimate. Publicly every parameter has a ROS name and unit
(``ParameterBlock``): public = sign * internal for the linear blocks, and roll0, pitch0, yaw0
are the ROS angles of R0 (their standard errors through the Euler-angle Jacobian).

Fixing roll0 / pitch0 / yaw0 fixes the corresponding heading-frame coordinate (yaw0: rotation about the
vertical; at level attitude these are exactly roll, pitch and yaw).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .frames import (
    R_from_euler,
    euler_from_R,
    euler_rate_matrix,
    exp_so3,
    paper_euler_from_ros_rpy,
    ros_rpy_from_paper_euler,
    skew,
    wrap_angle,
)
from .kinematics import IMU_CALIBRATION_BLOCKS
from .options import PARAMETER_UNITS

__all__ = [
    'FRD_AS_FLU',
    'KINEMATIC_BLOCKS',
    'NED_AS_ENU',
    'ParameterBlock',
    'ParameterLayout',
    'ParameterSpec',
    'ParameterValues',
    'heading_basis',
    'imu_calibration_block',
    'platform_drift_block',
    'vector_block',
]

@dataclass(frozen=True)
class ParameterBlock:
    """A group of internal coordinates with their public names.

    key: unique internal name ('accel_bias', 'pose_position_bias', 'radar_a.bias', ...). Public parameter
    ``names[j]`` = ``signs[j]`` * internal[``components[j]``]; the internal size is ``len(names)``.
    ``exists[j]`` False: not part of this estimate (held at 0 and not shown).
    """

    key: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    components: tuple[int, ...]
    signs: tuple[float, ...]
    exists: tuple[bool, ...] | None = None

    @property
    def size(self) -> int:
        return len(self.names)

    def present(self, j: int) -> bool:
        return self.exists is None or bool(self.exists[j])

    def with_exists(self, exists: Iterable[object]) -> ParameterBlock:
        return replace(self, exists=tuple(bool(e) for e in exists))


# Public (component, sign) per ROS axis: public = sign * internal.
Mapping3 = Sequence[tuple[int, float]]  # per public component: (internal component, sign)
NED_AS_ENU = ((1, 1.0), (0, 1.0), (2, -1.0))  # public x (east), y (north), z (up)
FRD_AS_FLU = ((0, 1.0), (1, -1.0), (2, -1.0))
_IDENTITY = ((0, 1.0), (1, 1.0), (2, 1.0))


def vector_block(key: str, names: tuple[str, ...], mapping: Mapping3 = _IDENTITY,
                 exists: Iterable[object] | None = None) -> ParameterBlock:
    """A block of public names (units from ``PARAMETER_UNITS``); mapping: (internal component, sign)."""
    units = tuple(PARAMETER_UNITS.get(n, '') for n in names)
    components, signs = tuple(c for c, _ in mapping), tuple(s for _, s in mapping)
    return ParameterBlock(key, tuple(names), units, components, signs,
                          None if exists is None else tuple(bool(e) for e in exists))


#: The kinematic blocks, always first and in this order (core.kinematics' 15 sensitivity columns).
KINEMATIC_BLOCKS = (
    vector_block('position0', ('x0', 'y0', 'z0'), NED_AS_ENU),  # p0, NED, m
    vector_block('velocity0', ('vx0', 'vy0', 'vz0'), FRD_AS_FLU),  # u0, body FRD, m/s
    vector_block('attitude0', ('roll0', 'pitch0', 'yaw0')),  # heading-frame coordinates of the update of R0
    vector_block('accel_bias', ('accel_bias_x', 'accel_bias_y', 'accel_bias_z'), FRD_AS_FLU),  # m/s^2
    vector_block('gyro_bias', ('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z'), FRD_AS_FLU),  # rad/s
)
N_KINEMATIC_COORDS = 15

_AXIS = 'xyz'
_FLU_SIGN = (1.0, -1.0, -1.0)  # FLU component = sign * FRD component


def imu_calibration_block(key: str, exists: Iterable[object] | None = None) -> ParameterBlock:
    """The block of ``kinematics.IMU_CALIBRATION_BLOCKS[key]``: scale factors ``<triad>_scale_x`` ...
    or cross-coupling ``<triad>_misalignment_<i><j>`` (measured axis i reading true axis j, body FLU;
    dimensionless). An element S[i, j] changes sign from FRD to FLU when exactly one of i, j is y or z.
    """
    triad, elements = IMU_CALIBRATION_BLOCKS[key]
    kind = key.split('_', 1)[1]
    names = tuple(f'{triad}_{kind}_{_AXIS[i]}' if i == j else f'{triad}_{kind}_{_AXIS[i]}{_AXIS[j]}'
                  for i, j in elements)
    mapping = tuple((c, _FLU_SIGN[i] * _FLU_SIGN[j]) for c, (i, j) in enumerate(elements))
    return vector_block(key, names, mapping, exists)


def platform_drift_block(exists: Iterable[object] | None = None) -> ParameterBlock:
    """The gyro-bias coordinates as the paper's platform drift rates gamma_p, gamma_q, gamma_r: with no
    rates measured the platform turns at omega = -b_g; public ``platform_drift_x/y/z`` (rad/s, platform
    FLU axes) = that rate."""
    return vector_block('gyro_bias', ('platform_drift_x', 'platform_drift_y', 'platform_drift_z'),
                        ((0, -1.0), (1, 1.0), (2, 1.0)), exists)


@dataclass(frozen=True)
class ParameterSpec:
    """One public parameter: its name, unit and where it sits in the internal coordinates."""

    name: str
    unit: str
    block: str
    component: int  # internal component within the block
    sign: float
    index: int  # position in the full internal coordinate vector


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
    """Current value of every internal parameter block (internal axes).

    p0 (3,) m NED, u0 (3,) m/s body FRD, R0 (3, 3) body FRD -> NED; ``blocks`` every other block by key
    (the IMU biases and each source's own parameters), also readable as attributes.
    """

    p0: np.ndarray
    u0: np.ndarray
    R0: np.ndarray
    blocks: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key in ('accel_bias', 'gyro_bias'):
            self.blocks.setdefault(key, np.zeros(3))

    def __getattr__(self, name: str) -> np.ndarray:
        blocks = self.__dict__.get('blocks')
        if blocks is not None and name in blocks:
            return blocks[name]
        raise AttributeError(name)

    def copy(self) -> ParameterValues:
        return ParameterValues(self.p0.copy(), self.u0.copy(), self.R0.copy(),
                               {k: v.copy() for k, v in self.blocks.items()})

    def block(self, key: str) -> np.ndarray:
        """The internal vector of a linear block (not attitude0)."""
        if key == 'position0':
            return self.p0
        if key == 'velocity0':
            return self.u0
        return self.blocks[key]


class ParameterLayout:
    """Which parameters exist and which are free, and the public <-> internal mapping.

    The internal coordinate vector is the concatenation of the blocks (kinematic blocks first); its
    length is ``n_full``. ``free`` indexes the estimated coordinates in it.
    """

    def __init__(self, blocks: list[ParameterBlock], fixed: set[str]):
        self.blocks = list(blocks)
        n_kin = len(KINEMATIC_BLOCKS)  # then the IMU calibration blocks, also kinematic-side
        while n_kin < len(self.blocks) and self.blocks[n_kin].key in IMU_CALIBRATION_BLOCKS:
            n_kin += 1
        #: IMU calibration block keys, in the order of their kinematic sensitivity columns.
        self.imu_keys = tuple(b.key for b in self.blocks[len(KINEMATIC_BLOCKS):n_kin])
        self.block_by_key = {b.key: b for b in self.blocks}
        self.offsets: dict[str, int] = {}
        self.specs: list[ParameterSpec] = []
        offset = 0
        for b in self.blocks:
            self.offsets[b.key] = offset
            for j, name in enumerate(b.names):
                if b.present(j):
                    self.specs.append(ParameterSpec(name, b.units[j], b.key, b.components[j], b.signs[j],
                                                    offset + b.components[j]))
            offset += b.size
        self.n_full = offset
        #: Internal coordinates the states depend on: the first n_kinematic (kinematics' columns).
        self.n_kinematic = sum(b.size for b in self.blocks[:n_kin])
        self.by_name = {s.name: s for s in self.specs}
        self.free_specs = [s for s in self.specs if s.name not in fixed]
        self.free = np.array([s.index for s in self.free_specs], dtype=int)
        #: Whether the velocity coordinates step the velocity over ground (NED) and the attitude
        #: coordinates turn the body at a fixed velocity over ground (``velocity_turn``): with both
        #: initial-condition blocks free. In body coordinates a heading step also turns the velocity over
        #: ground, and with a known track heading and body velocity lie on a circle, along which the
        #: straight Gauss-Newton steps only creep (a real fixed wing's 5-s segments: 30 iterations, not
        #: converged).
        free_blocks = [s.block for s in self.free_specs]
        self.world_velocity = free_blocks.count('velocity0') == 3 and free_blocks.count('attitude0') == 3

    @classmethod
    def build(cls, blocks: list[ParameterBlock], fixed: set[str],
              kinematic: tuple[ParameterBlock, ...] = ()) -> ParameterLayout:
        """The kinematic blocks, then the ``kinematic`` extras (IMU calibration; a block with the key
        of a kinematic block replaces it, e.g. the platform drift), then ``blocks`` (one per key:
        sources may share a block)."""
        unique: dict[str, ParameterBlock] = {b.key: b for b in KINEMATIC_BLOCKS}
        for b in kinematic:
            unique[b.key] = b
        for b in blocks:
            unique.setdefault(b.key, b)
        return cls(list(unique.values()), fixed)

    @property
    def free_names(self) -> list[str]:
        return [s.name for s in self.free_specs]

    def span(self, key: str) -> slice:
        """Internal coordinates of a block."""
        i = self.offsets[key]
        return slice(i, i + self.block_by_key[key].size)

    def initial(self, p0: np.ndarray, u0: np.ndarray, R0: np.ndarray) -> ParameterValues:
        """Values with every non-kinematic block at zero."""
        blocks = {b.key: np.zeros(b.size) for b in self.blocks[len(KINEMATIC_BLOCKS):]}
        blocks.update(accel_bias=np.zeros(3), gyro_bias=np.zeros(3))
        return ParameterValues(np.asarray(p0, float), np.asarray(u0, float), np.asarray(R0, float), blocks)

    def theta(self, values: ParameterValues, keys: tuple[str, ...]) -> np.ndarray:
        """The concatenated internal values of some linear blocks."""
        return np.concatenate([values.block(k) for k in keys]) if keys else np.zeros(0)

    def stepped(self, values: ParameterValues, step: np.ndarray) -> ParameterValues:
        """A copy with ``step`` (one per free coordinate) added; R0 multiplicatively, and with
        ``world_velocity`` the velocity over ground (u0 turned with the body)."""
        out = values.copy()
        full = np.zeros(self.n_full)
        full[self.free] = step
        out.R0 = exp_so3(heading_basis(values.R0) @ full[self.span('attitude0')]) @ values.R0
        for b in self.blocks:
            if b.key != 'attitude0' and not (self.world_velocity and b.key == 'velocity0'):
                out.block(b.key)[...] += full[self.span(b.key)]
        if self.world_velocity:
            out.u0 = out.R0.T @ (values.R0 @ values.u0 + full[self.span('velocity0')])
        return out

    def velocity_turn(self, values: ParameterValues) -> np.ndarray:
        """(3, 3) d u0 / d(attitude coordinates) at a fixed velocity over ground: R0^T [v_n]x B."""
        return values.R0.T @ skew(values.R0 @ values.u0) @ heading_basis(values.R0)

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
        """T (n_specs, n_full): d(public values) / d(internal coordinates) at ``values``."""
        T = np.zeros((len(self.specs), self.n_full))
        euler = euler_from_R(values.R0)
        # d(theta, phi, psi) = E^-1 dphi_n, dphi_n = B dc; ROS roll = phi, pitch = -theta, yaw = -psi + c.
        with np.errstate(all='ignore'):
            d_euler = np.linalg.solve(euler_rate_matrix(euler), heading_basis(values.R0))
        d_rpy = np.array([d_euler[1], -d_euler[0], -d_euler[2]])
        att, vel = self.span('attitude0'), self.span('velocity0')
        turn = self.velocity_turn(values) if self.world_velocity else None
        for row, s in enumerate(self.specs):
            if s.block == 'attitude0':
                T[row, att] = d_rpy[s.component]
            elif s.block == 'velocity0' and turn is not None:  # u0 = R0^T v_n: d u0 = R0^T dv + turn dc
                T[row, vel] = s.sign * values.R0.T[s.component]
                T[row, att] = s.sign * turn[s.component]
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
