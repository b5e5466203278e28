"""The input rules of a topic read from a bag: every used value finite, stamps strictly increasing, the
samples a message marks invalid dropped, and nothing read short of what the bag lists.

Each rule raises a one-line ``InputError`` / ``BagError`` naming source, topic, stamp, index and field,
or records a ``core.repair.Repair`` for what it let through."""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from flight_state_estimator.core.repair import Repair, stamp_offset_repair
from flight_state_estimator.errors import BagError, InputError

from .decoding import Decoded
from .stamps import format_stamp, ns_to_seconds

__all__ = ['DEFAULT_MAX_BAD_FRACTION', 'check_series', 'compare_counts', 'source_fields',
           'stamps_against_record_times', 'usable_samples']

_log = logging.getLogger(__name__)


def check_series(
    topic: str, stamps_ns: np.ndarray, fields: Mapping[str, np.ndarray | None], *, source: str = ''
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


def source_fields(kind: str, decoded: Decoded) -> dict[str, np.ndarray | None]:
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


#: ``input.max_bad_fraction``'s default: most of a topic that may be lost before it is refused.
DEFAULT_MAX_BAD_FRACTION = 0.01


def compare_counts(path: Path, topic: str, record_ns: Sequence[int] | np.ndarray, listed: int,
                   bag_span_ns: tuple[int, int] | None = None,
                   max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> Repair | None:
    """What was read of ``topic`` (its record times, int ns) against the ``listed`` count of the bag's
    metadata.yaml / mcap statistics: None when they agree; a counted Repair naming the time span lost
    when fewer messages than listed could be read, up to ``max_bad_fraction`` of them (or when the
    bag lists fewer than it holds); above it a BagError. Logged as a warning."""
    read = len(record_ns)
    if read == listed:
        return None
    times = np.sort(np.asarray(record_ns, dtype=np.int64))
    if read > listed:
        repair = Repair(topic, 'unlisted', read - listed, None,
                        f'{path}: topic {topic}: {read} messages read, but the bag lists {listed} (its '
                        'metadata is out of date): all of them are used')
    else:
        lost = listed - read
        first, where = _lost_span(times, bag_span_ns)
        if lost > max_bad_fraction * listed:
            raise BagError(f'{path}: topic {topic}: only {read} of the {listed} messages the bag lists could '
                           f'be read ({100.0 * lost / listed:.3g}% lost{where}), more than '
                           f'input.max_bad_fraction ({100.0 * max_bad_fraction:g}%): the file is damaged; '
                           're-copy it from the recorder')
        repair = Repair(topic, 'unread', lost, first,
                        f'{path}: topic {topic}: {lost} of the {listed} messages the bag lists could not be '
                        f'read (the file is damaged{where}); using the {read} read')
    _log.warning('%s', repair.detail)
    return repair


def _lost_span(times: np.ndarray, bag_span_ns: tuple[int, int] | None) -> tuple[float | None, str]:
    """(start of the lost span in s or None, where it is in words) from the sorted record times read."""
    if times.size == 0:
        return None, ': none could be read: written by a tool rosbags cannot read, or truncated'
    steps = np.diff(times)
    typical = float(np.median(steps)) if steps.size else 0.0
    spans = []  # (length ns, start ns, end ns)
    if steps.size:
        i = int(np.argmax(steps))
        spans.append((int(steps[i]), int(times[i]), int(times[i + 1])))
    if bag_span_ns is not None:
        spans += [(int(times[0]) - bag_span_ns[0], bag_span_ns[0], int(times[0])),
                  (bag_span_ns[1] - int(times[-1]), int(times[-1]), bag_span_ns[1])]
    length, start, end = max(spans) if spans else (0, 0, 0)
    if length <= 1.5 * typical or length <= 0:
        return None, ''
    return float(ns_to_seconds(start)), (f'; the largest stretch without it: record times '
                                         f'{format_stamp(start)} to {format_stamp(end)}')


def stamps_against_record_times(decoded: dict[str, Decoded],
                                record_ns: Mapping[str, Sequence[int] | np.ndarray],
                                topics: dict[str, str], use_record_times: bool, limit: float | None,
                                repairs: list[Repair]) -> dict[str, Decoded]:
    """Header stamps checked against (or, with ``use_record_times``, replaced by) the record times."""
    if limit is None and not use_record_times:
        return decoded
    out = {}
    for key, d in decoded.items():
        recorded = np.asarray(record_ns[key], dtype=np.int64)
        with np.errstate(invalid='ignore'):
            repair = stamp_offset_repair(topics[key], ns_to_seconds(d.stamps_ns), ns_to_seconds(recorded),
                                         limit if limit is not None else float('inf'), use_record_times)
        if repair is not None:
            _log.warning('%s: %s: %s', repair.topic, repair.kind, repair.detail)
            repairs.append(repair)
        out[key] = Decoded(recorded, d.fields) if use_record_times else d
    return out
