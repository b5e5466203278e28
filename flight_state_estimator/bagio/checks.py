"""The input rules of a topic read from a bag: every used value finite, stamps strictly increasing, the
samples a message marks invalid dropped, and nothing read short of what the bag lists.

Each rule raises a one-line ``InputError`` / ``BagError`` naming source, topic, stamp, index and field,
or records a ``core.repair.Repair`` for what it let through."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from flight_state_estimator.errors import InputError

from .decoding import Decoded
from .stamps import format_stamp

__all__ = ['check_series', 'source_fields', 'usable_samples']


def check_series(
    topic: str, stamps_ns: np.ndarray, fields: Mapping[str, np.ndarray], *, source: str = ''
) -> None:
    """Apply the input rules to one decoded topic; raise a one-line InputError at the first violation.

    stamps_ns: (N,) int header stamps. fields: message field path -> (N, ...) float array of every
    value that is used. Rules: all values finite; stamps strictly increasing (no step back, no
    duplicate). The message names source, topic, stamp, index and field, and says what to do.
    """
    where = f'{source}: ' if source else ''
    stamps_ns = np.asarray(stamps_ns)
    for name, values in fields.items():
        values = np.asarray(values, dtype=np.float64)
        bad = ~np.isfinite(values)
        if bad.any():
            index = np.argwhere(bad)[0]
            i = int(index[0])
            component = _component_name(values.shape, index[1:])
            raise InputError(
                f'{where}topic {topic}: {name}{component} is {values[tuple(index)]} at stamp '
                f'{format_stamp(stamps_ns[i])} (index {i}); every used field must be finite: '
                'repair or drop those samples (or cut the bag) and re-run'
            )
    if stamps_ns.size < 2:
        return
    steps = np.diff(stamps_ns)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0)) + 1
        if steps[i - 1] == 0:
            raise InputError(
                f'{where}topic {topic}: duplicate header stamp {format_stamp(stamps_ns[i])} at index {i} '
                f'(same as index {i - 1}); stamps must be unique: drop the duplicated samples'
            )
        raise InputError(
            f'{where}topic {topic}: header stamp {format_stamp(stamps_ns[i])} at index {i} goes back '
            f'from {format_stamp(stamps_ns[i - 1])}; stamps must increase: sort the topic by header stamp '
            'or fix the recorder clock'
        )


def _component_name(shape: tuple[int, ...], index: np.ndarray) -> str:
    """'.x' for vectors and quaternions, '[i, j]' for anything else."""
    if len(shape) == 2 and shape[1] in (3, 4):
        return '.' + 'xyzw'[int(index[0])]
    return ''.join(f'[{int(i)}]' for i in index)


def _select_rows(decoded: Decoded, keep: np.ndarray) -> Decoded:
    return Decoded(decoded.stamps_ns[keep], {k: v[keep] for k, v in decoded.fields.items()}, decoded.frame_id)


def usable_samples(kind: str, decoded: Decoded) -> tuple[Decoded, int, str]:
    """Drop the samples a source's message marks as invalid: (kept, how many dropped, why).

    NavSatFix with status < 0 (STATUS_NO_FIX); Range outside [min_range, max_range] or non-finite
    (REP-117: -Inf / +Inf for too close / too far). Everything else is kept (and checked later).
    """
    f = decoded.fields
    if kind == 'navsatfix':
        keep, why = f['status.status'] >= 0, 'without a fix (status < 0)'
    elif kind == 'altitude':
        r = f['range']
        with np.errstate(invalid='ignore'):
            keep = np.isfinite(r) & (r >= f['min_range']) & (r <= f['max_range'])
        why = 'out of range (outside [min_range, max_range] or not finite)'
    else:
        return decoded, 0, ''
    dropped = int(np.count_nonzero(~keep))
    return (_select_rows(decoded, keep) if dropped else decoded), dropped, why


def source_fields(kind: str, decoded: Decoded) -> dict[str, np.ndarray]:
    """The fields of a source kind that must be finite (``check_series``), by message field path."""
    f = decoded.fields
    return {
        'pose': {'pose.position': f.get('pose.position')},
        'pose_covariance': {'pose.pose.position': f.get('pose.position'),
                            'pose.covariance': f.get('pose.covariance')},
        'point': {'point': f.get('point')},
        'navsatfix': {'latitude': f.get('latitude'), 'longitude': f.get('longitude'),
                      'altitude': f.get('altitude')},
        'radar': {'vector': f.get('vector')},
        'baro': {'fluid_pressure': f.get('fluid_pressure')},
        'altitude': {'range': f.get('range')},
        'imu_orientation': {'orientation': f.get('orientation')},
        'gnss_velocity': {'twist.linear': f.get('twist.linear')},
        'magnetometer': {'magnetic_field': f.get('magnetic_field')},
    }[kind]
