"""Record-level repairs: the one place where recorded data are cleaned before the estimator sees them.

``repair_record`` takes a ``FlightRecord`` as read (samples in any order, non-finite values, repeated
stamps, IMU gaps) and returns a record the core can use as it is, the options re-referenced to it, and
a ``Repair`` for every kind of change (counted, logged once per kind with its first stamp, and put into
the estimate's summary). The policy (docs/bad-input.md), per topic:

- a sample with a non-finite value or stamp is dropped: one bad sample must not cost a flight;
- an IMU sample at or beyond the measuring range (``accel_range``, ``gyro_range``) is saturated: its
  true value is unknown, so it is dropped, never integrated as if true. A run of them becomes an IMU
  gap and the gap policy decides: bridge a short one, refuse or split at a long one;
- a stamp behind its predecessor by less than ``clock_jump`` is re-sorted (a reordered message); a
  repeated stamp keeps its first sample;
- more than ``max_bad_fraction`` of a topic dropped or re-sorted: InputError (the recording is broken,
  not a stray sample);
- a stamp ``clock_jump`` or more behind its predecessor is a clock jump: InputError, or with the
  ``split`` gap policy only the longest part of the IMU (and the part of each other topic that
  overlaps it) is kept;
- IMU gaps (``find_imu_gaps``): ``bridge`` interpolates across gaps up to ``max_bridge`` s at the local
  sample interval, ``error`` refuses, ``split`` keeps the longest gap-free part, ``segment`` keeps them
  all (multiple shooting starts an unlinked segment after each gap). With manoeuvre windows
  (``segments.windows``) only gaps that touch a window count: the data between windows is not used.

The estimated window (``options.window``) is cut here, so gaps and jumps outside it do not matter; the
returned options then have no window and zero-weight windows relative to the first sample kept.
Stamps are float s on the header clock; messages show them to the microsecond (float s resolve no finer
at epoch times).

One module of ~690 lines on purpose: it is the one place where recorded data are changed, so that the
policy above reads top to bottom in one file; every part (the per-topic cleaner, the window, the IMU gap
policies, the checks of the whole record) makes the same ``Repair`` records from the same sample helpers.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ..errors import InputError
from . import plausibility
from .options import EstimatorOptions, RepairOptions, SourceOptions
from .records import FlightRecord, SourceSeries

__all__ = ['Gap', 'Repair', 'Repaired', 'find_imu_gaps', 'repair_record', 'stamp_offset_repair']

log = logging.getLogger('flight_state_estimator')

MIN_IMU_SAMPLES = 10  # = problem.MIN_IMU_SAMPLES (problem imports this module's users, not this module)
_GAP_NEIGHBOURS = 8  # intervals on each side that give the local sample interval
_FIELDS = {'imu': ('angular_velocity', 'linear_acceleration'), 'pose': ('position', 'orientation'),
           'air_data': ('velocity',)}
#: The measured arrays of each additional source kind (``SourceSeries.data``) that must be finite.
_SOURCE_FIELDS = {'pose': ('position',), 'pose_covariance': ('position', 'position_covariance'),
                  'point': ('position',), 'navsatfix': ('latitude', 'longitude', 'altitude'),
                  'radar': ('range', 'azimuth', 'elevation'), 'baro': ('fluid_pressure',),
                  'altitude': ('range',), 'imu_orientation': ('orientation',), 'gnss_velocity': ('velocity',),
                  'magnetometer': ('magnetic_field',)}


@dataclass(frozen=True)
class Repair:
    """One kind of change to one topic: ``count`` samples from ``first_stamp`` (s, None if unknown)."""

    topic: str
    kind: str  # non_finite, stamp_out_of_range, implausible, saturated, out_of_order, duplicate, outlier,
    # bad_quaternion, quaternion_normalized, sigma_floor, frame_id, clock_jump, gap_bridged, split,
    # gap_segmented, slow_imu (a warning, nothing changed);
    # from the reader: no_metadata, mcap_salvaged, unread, unlisted, stamp_offset, record_times
    count: int
    first_stamp: float | None
    detail: str  # one line, what was done and why

    def line(self) -> str:
        return f'{self.topic}: {self.detail}'

    def as_dict(self) -> dict[str, Any]:
        """JSON-able: topic, kind, count, first_stamp, detail."""
        return dataclasses.asdict(self)


class Gap(NamedTuple):
    """An IMU interval from sample ``sample`` (at ``start``) to the next (at ``end``), s; ``interval``:
    the local sample interval it was compared with."""

    sample: int  # not ``index``: that would shadow tuple.index
    start: float
    end: float
    interval: float

    @property
    def length(self) -> float:
        return self.end - self.start


class Repaired(NamedTuple):
    """What ``repair_record`` returns."""

    record: FlightRecord
    options: EstimatorOptions
    repairs: list[Repair]


def _stamp(t: float | None) -> str:
    return 'unknown' if t is None or not math.isfinite(t) else f'{t:.6f} s'


# ------------------------------------------------------------------------------------------ gaps


def find_imu_gaps(t: np.ndarray, factor: float) -> list[Gap]:
    """The intervals of sorted stamps ``t`` (s) longer than ``factor`` times the local sample interval.

    The local interval of each interval is the larger of the medians of the 8 intervals before and the
    8 after it, so a change of rate (either way) is never a gap, while a dropout is measured against
    the rate on both of its sides. Fewer than 3 intervals: no gaps can be told.
    """
    t = np.asarray(t, dtype=np.float64)
    dt = np.diff(t)
    if dt.size < 3 or not factor > 0:
        return []
    smallest = float(dt[dt > 0].min()) if (dt > 0).any() else 0.0
    candidates = np.flatnonzero(dt > factor * smallest)  # necessary for a gap; usually few
    gaps = []
    k = _GAP_NEIGHBOURS
    for i in candidates.tolist():  # Python ints: max(0, np.intp) is no slice index to mypy
        before, after = dt[max(0, i - k):i], dt[i + 1:i + 1 + k]
        medians = [float(np.median(side)) for side in (before, after) if side.size]
        interval = max(medians)
        if interval > 0 and dt[i] > factor * interval:
            gaps.append(Gap(i, float(t[i]), float(t[i + 1]), interval))
    return gaps


def _describe_gap(topic: str, gap: Gap, opts: RepairOptions) -> str:
    what = 'clock jump forward (or gap)' if gap.length >= opts.clock_jump else 'gap'
    return (f'{topic}: IMU {what} of {gap.length:.6f} s from stamp {_stamp(gap.start)} to {_stamp(gap.end)} '
            f'(local sample interval {gap.interval:.6f} s; imu.gap_factor {opts.gap_factor:g})')


# ---------------------------------------------------------------------------------------- series


def _arrays(series: Any) -> dict[str, np.ndarray]:
    """Every per-sample array of a series (IMU orientation only when present)."""
    if isinstance(series, SourceSeries):
        return {name: np.asarray(a, dtype=np.float64) for name, a in series.data.items()}
    out = {}
    for f in dataclasses.fields(series):
        value = getattr(series, f.name)
        if f.name != 't' and value is not None and not isinstance(value, str):  # not frame_id
            out[f.name] = np.asarray(value, dtype=np.float64)
    return out


def _take(series: Any, index: np.ndarray) -> Any:
    changes = {name: a[index] for name, a in _arrays(series).items()}
    t = np.asarray(series.t, dtype=np.float64)[index]
    if isinstance(series, SourceSeries):
        return dataclasses.replace(series, t=t, data=changes)
    return dataclasses.replace(series, t=t, **changes)


def _checked_fields(series: Any, key: str) -> tuple[str, ...]:
    return _SOURCE_FIELDS[series.kind] if isinstance(series, SourceSeries) else _FIELDS[key]


def _first_bad_field(series: Any, key: str, i: int) -> str:
    if not math.isfinite(float(series.t[i])):
        return f'stamp is {float(series.t[i])}'
    arrays = _arrays(series)
    for name in _checked_fields(series, key):
        row = np.asarray(arrays[name][i], dtype=np.float64).ravel()
        bad = np.flatnonzero(~np.isfinite(row))
        if bad.size:
            i = int(bad[0])
            part = '' if row.size == 1 else f'.{"xyzw"[i]}' if row.size <= 4 else f'[{i}]'
            return f'{name}{part} is {row[i]}'
    return 'a value is not finite'


def _last_finite_before(t: np.ndarray, i: int) -> float | None:
    finite = np.flatnonzero(np.isfinite(t[:i + 1]))
    return float(t[finite[-1]]) if finite.size else None


#: What each kind of bad sample counts as in the max_bad_fraction rule (kinds that drop a sample).
_BAD_KINDS = ('non_finite', 'stamp_out_of_range', 'implausible', 'out_of_order', 'duplicate', 'outlier',
              'bad_quaternion')


@dataclass(frozen=True)
class _Checks:
    """The plausibility checks of one topic beyond its finite values (``core.plausibility``).

    attitude: its orientation is used (quaternions checked); positions: its positions are measured
    (outliers); encoding: of the air data; source: the options of an additional source.
    """

    attitude: bool = False
    positions: bool = False
    encoding: str = 'velocity'
    source: SourceOptions | None = None


class _Cleaner:
    """Cleans one topic and collects its repairs."""

    def __init__(self, key: str, topic: str, opts: RepairOptions, checks: _Checks = _Checks()) -> None:
        self.key, self.topic, self.opts, self.checks = key, topic, opts, checks
        self.repairs: list[Repair] = []

    def add(self, kind: str, count: int, first: float | None, detail: str) -> None:
        self.repairs.append(Repair(self.topic, kind, int(count), first, detail))

    def clean(self, series: Any, overlap: tuple[float, float] | None = None) -> Any:
        """Drop non-finite, out-of-range, implausible and saturated samples, resolve clock jumps, sort,
        drop repeated stamps, positions off the track and empty quaternions; normalize quaternions and
        raise covariance sigmas to the floor."""
        t = np.asarray(series.t, dtype=np.float64)
        n = t.size
        if n == 0:
            return series
        ok = np.isfinite(t)
        arrays = _arrays(series)
        for name in _checked_fields(series, self.key):
            if name in arrays:
                ok &= np.isfinite(arrays[name]).reshape(n, -1).all(axis=1)
        non_finite = int((~ok).sum())
        if non_finite:
            i = int(np.argmax(~ok))
            self.add('non_finite', non_finite, _last_finite_before(t, i),
                     f'{non_finite} samples with a non-finite value dropped (first at index {i}, stamp '
                     f'{_stamp(_last_finite_before(t, i))}: {_first_bad_field(series, self.key, i)})')
        out_of_range = plausibility.stamps_out_of_range(t) & ok
        if out_of_range.any():
            i = int(np.argmax(out_of_range))
            self.add('stamp_out_of_range', int(out_of_range.sum()), None,
                     f'{int(out_of_range.sum())} samples stamped outside 0 .. {plausibility.MAX_STAMP} s '
                     f'dropped (first at index {i}: {float(t[i])!r} s): no ROS time or bag record time is '
                     'negative or past 2038 (int32 seconds)')
        ok &= ~out_of_range
        implausible = self._implausible(series, t, ok)
        saturated = self._saturated(series) & ok & ~implausible
        if saturated.any():
            i = int(np.argmax(saturated))
            self.add('saturated', int(saturated.sum()), float(t[i]),
                     f'{int(saturated.sum())} saturated samples (at or beyond imu.accel_range / '
                     f'imu.gyro_range) dropped, first at stamp {_stamp(t[i])}: their true values are '
                     'unknown; the intervals they leave are bridged or split by imu.gap_policy')
        index = np.flatnonzero(ok & ~saturated & ~implausible)
        index = self._clock_jumps(t, index, overlap)
        steps = np.diff(t[index])
        backwards = int((steps < 0).sum())
        if backwards:
            j = int(np.argmax(steps < 0)) + 1
            self.add('out_of_order', backwards, float(t[index[j]]),
                     f'{backwards} header stamps going backwards (first {_stamp(t[index[j]])} after '
                     f'{_stamp(t[index[j - 1]])}): sorted by header stamp')
            index = index[np.argsort(t[index], kind='stable')]
        repeated = np.concatenate([[False], np.diff(t[index]) == 0])
        if repeated.any():
            first = float(t[index[int(np.argmax(repeated))]])
            self.add('duplicate', int(repeated.sum()), first,
                     f'{int(repeated.sum())} samples with a repeated header stamp dropped (first '
                     f'{_stamp(first)}; the first sample of each stamp is kept)')
            index = index[~repeated]
        index = self._off_track(series, t, index)
        index = self._empty_quaternions(series, t, index)
        self._check_fraction(n, sum(r.count for r in self.repairs if r.kind in _BAD_KINDS))
        return self._floors(self._normalized(_take(series, index)))

    def _saturated(self, series: Any) -> np.ndarray:
        n = np.asarray(series.t).size
        out = np.zeros(n, dtype=bool)
        if self.key != 'imu':
            return out
        with np.errstate(invalid='ignore'):
            if self.opts.gyro_range > 0:
                out |= (np.abs(series.angular_velocity) >= self.opts.gyro_range).any(axis=1)
            if self.opts.accel_range > 0:
                out |= (np.abs(series.linear_acceleration) >= self.opts.accel_range).any(axis=1)
        return out

    def _implausible(self, series: Any, t: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """Samples no instrument on a flying vehicle gives (``core.plausibility``), counted."""
        bad, what = self._implausible_values(series)
        bad &= ok
        if bad.any():
            i = int(np.argmax(bad))
            self.add('implausible', int(bad.sum()), float(t[i]),
                     f'{int(bad.sum())} physically implausible samples dropped ({what}), first at stamp '
                     f'{_stamp(t[i])}')
        return bad

    def _implausible_values(self, series: Any) -> tuple[np.ndarray, str]:
        n = np.asarray(series.t).size
        opts, a = self.opts, _arrays(series)
        if self.key == 'imu':
            bad = np.zeros(n, dtype=bool)
            limits = []
            if opts.gyro_range <= 0:
                bad |= plausibility.beyond(a['angular_velocity'], plausibility.DEFAULT_GYRO_LIMIT)
                limits.append('rates beyond 2000 deg/s')
            if opts.accel_range <= 0:
                bad |= plausibility.beyond(a['linear_acceleration'], plausibility.DEFAULT_ACCEL_LIMIT)
                limits.append('specific forces beyond 16 g')
            return bad, (' or '.join(limits) + ', the full scale of common MEMS IMUs; set imu.accel_range / '
                         "imu.gyro_range to your IMU's")
        if self.key == 'air_data':
            return (plausibility.air_data_implausible(a['velocity'], self.checks.encoding, opts.max_speed),
                    f'air data faster than air_data.max_speed {opts.max_speed:g} m/s or angles beyond +-pi, '
                    f'+-pi/2 rad ({self.checks.encoding})')
        kind = series.kind if isinstance(series, SourceSeries) else 'pose'
        if kind == 'navsatfix':
            return (plausibility.geodetic_implausible(a['latitude'], a['longitude'], a['altitude']),
                    'fixes off the Earth: |latitude| > 90 deg, |longitude| > 180 deg or height outside '
                    '-2 .. 100 km')
        if 'position' in a:
            return plausibility.beyond(a['position'], 1e8), 'positions more than 1e8 m from the map origin'
        if kind == 'baro':
            p = a['fluid_pressure']
            with np.errstate(invalid='ignore'):
                return (p <= 0) | (p > 2e5), 'static pressures outside 0 .. 200 kPa'
        if kind in ('altitude', 'radar'):
            r = a['range']
            with np.errstate(invalid='ignore'):
                return (r < 0) | (r > 1e7), 'ranges below 0 or beyond 10 000 km'
        return np.zeros(n, dtype=bool), ''

    def _off_track(self, series: Any, t: np.ndarray, index: np.ndarray) -> np.ndarray:
        """``index`` without the positions far from the track (``plausibility.position_outliers``)."""
        if not self.checks.positions or index.size == 0:
            return index
        a = _arrays(series)
        if 'position' in a:
            p = a['position'][index]
        elif 'latitude' in a:  # degrees: to metres about the first fix, for the distance rule only
            lat, lon = a['latitude'][index], a['longitude'][index]
            p = np.column_stack([np.radians(lon - lon[0]) * 6.371e6 * np.cos(np.radians(lat[0])),
                                 np.radians(lat - lat[0]) * 6.371e6, a['altitude'][index]])
        else:
            return index
        off = plausibility.position_outliers(p, self.opts.outlier_distance)
        if off.any():
            i = int(index[np.argmax(off)])
            self.add('outlier', int(off.sum()), float(t[i]),
                     f'{int(off.sum())} positions far from the track dropped (more than '
                     f'input.outlier_distance {self.opts.outlier_distance:g} m and '
                     f'{plausibility.OUTLIER_SCALES:g} robust scales from the median of their neighbours), '
                     f'first at stamp {_stamp(t[i])}')
        return index[~off]

    def _empty_quaternions(self, series: Any, t: np.ndarray, index: np.ndarray) -> np.ndarray:
        """``index`` without the samples whose quaternion is (near) zero, where the attitude is used."""
        if not self.checks.attitude or index.size == 0:
            return index
        degenerate, _ = plausibility.quaternion_norms(_arrays(series)['orientation'][index])
        if degenerate.any():
            i = int(index[np.argmax(degenerate)])
            self.add('bad_quaternion', int(degenerate.sum()), float(t[i]),
                     f'{int(degenerate.sum())} samples with a zero (or near zero) orientation quaternion '
                     f'dropped, first at stamp {_stamp(t[i])}: they carry no attitude')
        return index[~degenerate]

    def _normalized(self, series: Any) -> Any:
        """Quaternions of norm other than 1 scaled to it, counted (the attitude is used)."""
        if not self.checks.attitude or np.asarray(series.t).size == 0:
            return series
        q = _arrays(series)['orientation']
        _, off = plausibility.quaternion_norms(q)
        if not off.any():
            return series
        i = int(np.argmax(off))
        norm = float(np.linalg.norm(q[i]))
        self.add('quaternion_normalized', int(off.sum()), float(series.t[i]),
                 f'{int(off.sum())} orientation quaternions of a norm other than 1 normalized (first at '
                 f'stamp {_stamp(series.t[i])}: norm {norm:.6g})')
        fixed = plausibility.normalized(q)
        if isinstance(series, SourceSeries):
            return dataclasses.replace(series, data={**series.data, 'orientation': fixed})
        return dataclasses.replace(series, orientation=fixed)

    def _floors(self, series: Any) -> Any:
        """Covariance sigmas below ``plausibility.SIGMA_FLOOR`` raised to it, counted (where used)."""
        source = self.checks.source
        if source is None or not source.sigma_from_covariance or 'position_covariance' not in series.data:
            return series
        cov = np.array(series.data['position_covariance'], dtype=np.float64)
        diag = np.einsum('...ii->...i', cov)  # a writable view of the diagonals
        floor = plausibility.SIGMA_FLOOR ** 2
        low = (diag > 0.0) & (diag < floor)
        if not low.any():
            return series
        rows = low.any(axis=1)
        i = int(np.argmax(rows))
        self.add('sigma_floor', int(rows.sum()), float(series.t[i]),
                 f'{int(rows.sum())} covariances with a sigma below {plausibility.SIGMA_FLOOR:g} m raised to '
                 f'it (first at stamp {_stamp(series.t[i])}): no instrument is that precise')
        diag[low] = floor
        return dataclasses.replace(series, data={**series.data, 'position_covariance': cov})

    def _clock_jumps(self, t: np.ndarray, index: np.ndarray,
                     overlap: tuple[float, float] | None) -> np.ndarray:
        """Steps back by clock_jump or more: an error, or (split) the part kept."""
        steps = np.diff(t[index])
        jumps = np.flatnonzero(steps <= -self.opts.clock_jump)
        if not jumps.size:
            return index
        j = int(jumps[0])
        text = (f'{self.topic}: clock jump: header stamp {_stamp(t[index[j + 1]])} '
                f'(index {int(index[j + 1])}) is {-steps[j]:.6f} s behind its predecessor '
                f'{_stamp(t[index[j]])} (input.clock_jump {self.opts.clock_jump:g} s)')
        if self.opts.gap_policy != 'split':
            raise InputError(f'{text}; two time bases cannot be estimated as one: fix the recorder clock, '
                             'cut the bag, or set imu.gap_policy: split to estimate the longest part')
        parts = np.split(index, jumps + 1)
        if overlap is None:
            kept = max(parts, key=lambda p: np.ptp(t[p]) if p.size else -1.0)
        else:
            def shared(p: np.ndarray) -> float:
                return max(0.0, min(overlap[1], t[p].max()) - max(overlap[0], t[p].min())) if p.size else -1.0

            kept = max(parts, key=shared)
        self.add('clock_jump', int(jumps.size), float(t[index[j + 1]]),
                 f'{text}; imu.gap_policy split: kept the part {_stamp(t[kept].min())} to '
                 f'{_stamp(t[kept].max())} ({kept.size} of {index.size} samples)')
        return kept

    def _check_fraction(self, total: int, bad: int) -> None:
        if bad and bad > self.opts.max_bad_fraction * total:
            kinds = ', '.join(f'{r.count} {r.kind.replace("_", " ")} from stamp {_stamp(r.first_stamp)}'
                              for r in self.repairs if r.kind in _BAD_KINDS)
            raise InputError(
                f'{self.topic}: {bad} of {total} samples ({100.0 * bad / total:.3g}%) are bad ({kinds}); '
                f'more than input.max_bad_fraction ({100.0 * self.opts.max_bad_fraction:g}%): the recording '
                'is broken, not a stray sample; fix the recorder or the bag, or raise input.max_bad_fraction')


# ------------------------------------------------------------------------------------------- IMU


def _window(imu: Any, options: EstimatorOptions, topic: str) -> tuple[Any, float]:
    """The IMU cut to options.window (s from its first sample); also returns that first stamp."""
    t = np.asarray(imu.t, dtype=np.float64)
    t_rec0 = float(t[0]) if t.size else 0.0
    if options.window is None or t.size == 0:
        return imu, t_rec0
    start, end = options.window
    rel = t - t_rec0
    keep = (rel >= start) & ((rel <= end) if end > start else True)
    if keep.sum() < MIN_IMU_SAMPLES:
        raise InputError(f'window [{start}, {end}] s holds {int(keep.sum())} samples of {topic}; the record '
                         f'spans 0 to {rel[-1]:.3f} s (from its first IMU sample)')
    return _take(imu, np.flatnonzero(keep)), t_rec0


def _bridge(imu: Any, gaps: list[Gap], topic: str, opts: RepairOptions) -> tuple[Any, list[Repair]]:
    """Samples inserted across each gap at its local interval, linearly interpolated."""
    too_long = [g for g in gaps if g.length > opts.max_bridge]
    if too_long:
        raise InputError(f'{_describe_gap(topic, too_long[0], opts)} is longer than imu.max_bridge '
                         f'({opts.max_bridge:g} s): too long to interpolate; set imu.gap_policy: split to '
                         'estimate the longest gap-free part, or raise imu.max_bridge')
    t = np.asarray(imu.t, dtype=np.float64)
    pieces_t, pieces = [t], {name: [a] for name, a in _arrays(imu).items() if name != 'orientation'}
    for g in gaps:
        count = max(1, int(round(g.length / g.interval)) - 1)
        inserted = np.linspace(g.start, g.end, count + 2)[1:-1]
        pieces_t.append(inserted)
        for name, parts in pieces.items():
            a = parts[0]
            frac = ((inserted - g.start) / g.length)[:, None]
            parts.append(a[g.sample] + frac * (a[g.sample + 1] - a[g.sample]))
    t_all = np.concatenate(pieces_t)
    order = np.argsort(t_all, kind='stable')
    changes = {name: np.concatenate(parts)[order] for name, parts in pieces.items()}
    bridged = dataclasses.replace(imu, t=t_all[order], orientation=None, **changes)
    total = sum(g.length for g in gaps)
    listed = '; '.join(f'{_stamp(g.start)} to {_stamp(g.end)} ({g.length:.6f} s)' for g in gaps[:3])
    more = f' and {len(gaps) - 3} more' if len(gaps) > 3 else ''
    repair = Repair(topic, 'gap_bridged', len(gaps), gaps[0].start,
                    f'{len(gaps)} IMU gaps ({total:.6f} s in all) bridged by linear interpolation at the '
                    f'local sample interval (imu.gap_policy bridge): {listed}{more}; the states there rest '
                    'on interpolated rates and specific forces')
    return bridged, [repair]


def _split(imu: Any, gaps: list[Gap], topic: str) -> tuple[Any, list[Repair]]:
    """The longest gap-free part of the IMU."""
    t = np.asarray(imu.t, dtype=np.float64)
    bounds = [0] + [g.sample + 1 for g in gaps] + [t.size]
    parts = [(bounds[i], bounds[i + 1]) for i in range(len(bounds) - 1)]
    a, b = max(parts, key=lambda p: t[p[1] - 1] - t[p[0]])
    kept = _take(imu, np.arange(a, b))
    listed = '; '.join(f'{_stamp(g.start)} to {_stamp(g.end)} ({g.length:.6f} s)' for g in gaps[:3])
    more = f' and {len(gaps) - 3} more' if len(gaps) > 3 else ''
    repair = Repair(topic, 'split', len(gaps), gaps[0].start,
                    f'{len(gaps)} IMU gaps ({listed}{more}); imu.gap_policy split: estimating the longest '
                    f'gap-free part {_stamp(t[a])} to {_stamp(t[b - 1])} ({t[b - 1] - t[a]:.3f} s of '
                    f'{t[-1] - t[0]:.3f} s)')
    return kept, [repair]


def _resolve_gaps(imu: Any, topic: str, opts: RepairOptions, windows: tuple[tuple[float, float], ...] = (),
                  t_rec0: float = 0.0) -> tuple[Any, list[Repair]]:
    """The IMU after the gap policy; ``windows`` (s from ``t_rec0``): only gaps touching one count."""
    gaps = find_imu_gaps(imu.t, opts.gap_factor)
    if windows:
        gaps = [g for g in gaps if any(g.start - t_rec0 <= b and g.end - t_rec0 >= a for a, b in windows)]
    if not gaps:
        return imu, []
    if opts.gap_policy == 'segment':
        listed = '; '.join(f'{_stamp(g.start)} to {_stamp(g.end)} ({g.length:.6f} s)' for g in gaps[:3])
        more = f' and {len(gaps) - 3} more' if len(gaps) > 3 else ''
        return imu, [Repair(topic, 'gap_segmented', len(gaps), gaps[0].start,
                            f'{len(gaps)} IMU gaps ({listed}{more}); imu.gap_policy segment: each starts a '
                            'new, unlinked segment (its own initial conditions, the biases shared)')]
    if opts.gap_policy == 'error':
        raise InputError(f'{_describe_gap(topic, gaps[0], opts)}; imu.gap_policy is error'
                         f'{f" ({len(gaps)} gaps in all)" if len(gaps) > 1 else ""}: set imu.gap_policy: '
                         'bridge (interpolate gaps up to imu.max_bridge) or split (longest gap-free part)')
    if opts.gap_policy == 'split':
        return _split(imu, gaps, topic)
    return _bridge(imu, gaps, topic, opts)


# ------------------------------------------------------------------------------------------- all


def _sources_in_window(record: FlightRecord, options: EstimatorOptions, topics: Mapping[str, str]) -> None:
    """A measured source with no sample in the IMU span is an error, an unmeasured one a warning."""
    t = record.imu.t
    if t.size < 2:
        return
    span = f'{_stamp(t[0])} to {_stamp(t[-1])}'
    measured = {'pose': any(options.pose.position_sigma) or any(options.pose.attitude_sigma),
                'air_data': any(options.air_data.sigma)}
    for key, needed in measured.items():
        series = getattr(record, key)
        if series is None:
            continue  # absent altogether: build_problem names the missing topic when it is needed
        inside = (series.t >= t[0]) & (series.t <= t[-1])
        if inside.any():
            continue
        have = (f'its {series.t.size} samples span {_stamp(series.t[0])} to {_stamp(series.t[-1])}'
                if series.t.size else 'it has no usable samples')
        if needed:
            raise InputError(f'{topics[key]}: no samples inside the estimated IMU window {span} ({have}); '
                             'check window.start / window.end, the stamps (input.use_record_times) or the '
                             'sigmas of this source')
        log.warning('%s: no samples inside the estimated IMU window %s (%s): not used (no wind output)',
                    topics[key], span, have)
        setattr(record, key, None)


def repair_record(record: FlightRecord, options: EstimatorOptions,
                  topics: Mapping[str, str] | None = None,
                  frames: Mapping[str, str] | None = None) -> Repaired:
    """Clean a record for the estimator (see the module docstring); InputError where it cannot.

    ``topics``: key ('imu', 'pose', 'air_data') -> the name used in messages (the topic). ``frames``:
    key -> the frame_id the contract expects of it (``frames.base_link`` for the IMU and the air data,
    ``frames.map`` for /pose), compared with ``record.frame_ids`` (a warning). The result's options have
    ``window`` None and zero-weight windows from the first IMU sample kept; repairs recorded by the reader
    (``record.repairs``) come first in the list.
    """
    names = {'imu': 'imu', 'pose': 'pose', 'air_data': 'air_data', **(topics or {})}
    opts = options.repair
    repairs = list(getattr(record, 'repairs', []))
    already_logged = len(repairs)  # the reader logged its own
    imu_cleaner = _Cleaner('imu', names['imu'], opts)
    imu = record.imu
    if imu.orientation is not None and not np.isfinite(imu.orientation).all():
        imu = dataclasses.replace(imu, orientation=None)  # not used by the estimate: not worth a sample
    imu = imu_cleaner.clean(imu)
    repairs += imu_cleaner.repairs
    imu, t_rec0 = _window(imu, options, names['imu'])
    imu_label = _with_frame(names['imu'], getattr(record, 'frame_ids', {}).get('imu'))
    repairs += _check_imu(imu, options, imu_label, names['imu'])
    imu, gap_repairs = _resolve_gaps(imu, names['imu'], opts, options.segments.windows, t_rec0)
    repairs += gap_repairs
    span = (float(imu.t[0]), float(imu.t[-1])) if imu.t.size else None
    out = dataclasses.replace(record, imu=imu, repairs=repairs)
    pose = options.pose
    checks = {'pose': _Checks(attitude=any(pose.attitude_sigma), positions=any(pose.position_sigma)),
              'air_data': _Checks(encoding=options.air_data.encoding)}
    for key in ('pose', 'air_data'):
        series = getattr(record, key)
        if series is not None:
            cleaner = _Cleaner(key, names[key], opts, checks[key])
            setattr(out, key, cleaner.clean(series, overlap=span))
            repairs += cleaner.repairs
    sources = []
    configured = {s.name: s for s in options.sources}
    for series in getattr(record, 'sources', ()):
        source = configured.get(series.name)
        check = _Checks(attitude=series.kind == 'imu_orientation', source=source,
                        positions=series.kind in ('pose', 'pose_covariance', 'point', 'navsatfix'))
        cleaner = _Cleaner(f'sources.{series.name}', series.topic, opts, check)
        sources.append(cleaner.clean(series, overlap=span))
        repairs += cleaner.repairs
    out = dataclasses.replace(out, sources=tuple(sources))
    repairs += _frame_repairs(out, names, frames or {})
    _sources_in_window(out, options, names)
    for r in repairs[already_logged:]:
        log.warning(f'%s: {r.kind}: %s', r.topic, r.detail.removeprefix(f'{r.topic}: '))
    shift = (float(imu.t[0]) if imu.t.size else t_rec0) - t_rec0
    return Repaired(out, _rereferenced(options, shift), repairs)


def _with_frame(topic: str, frame_id: str | None) -> str:
    return f'{topic} (frame_id {frame_id})' if frame_id else topic


def _check_imu(imu: Any, options: EstimatorOptions, label: str, topic: str) -> list[Repair]:
    """The IMU against physics (``core.plausibility``): its frame and units from the mean specific force,
    its rate against the rotation between samples; InputError naming topic and frame_id, or a warning
    (a Repair of kind slow_imu, no sample changed) for a rate that may be too slow."""
    if imu.t.size < MIN_IMU_SAMPLES:
        return []  # too few to judge: build_problem says so
    problem = plausibility.imu_frame_problem(imu.linear_acceleration, options.gravity)
    if problem:
        raise InputError(f'topic {label}: {problem}')
    if options.imu.mode != 'strapdown':
        return []
    found = plausibility.imu_rate_problem(imu.t, imu.angular_velocity, options.repair.max_rotation_step)
    if found is None:
        return []
    level, text = found
    if level == 'error':
        raise InputError(f'topic {label}: {text}')
    return [Repair(topic, 'slow_imu', 0, float(imu.t[0]), text)]


def _frame_repairs(record: FlightRecord, names: Mapping[str, str], frames: Mapping[str, str]) -> list[Repair]:
    """A warning per contract topic whose recorded frame_id is not the one the contract expects."""
    out = []
    for key, expected in frames.items():
        got = getattr(record, 'frame_ids', {}).get(key, '')
        series = getattr(record, key, None)
        if not got or got == expected or series is None:
            continue
        what = 'frames.map' if key == 'pose' else 'frames.base_link'
        text = (f"frame_id '{got[:60]}', not '{expected}' ({what}), as the contract expects: used as if it "
                f"were '{expected}'; transform the data into it, or set {what} if that is its name")
        out.append(Repair(names[key], 'frame_id', int(np.asarray(series.t).size), None, text))
    return out


def _rereferenced(options: EstimatorOptions, shift: float) -> EstimatorOptions:
    """Options for a record that now starts ``shift`` s after the original first IMU sample."""
    def moved(windows: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
        return tuple((a - shift, b - shift) for a, b in windows if b - shift > 0.0)

    pose = dataclasses.replace(options.pose, zero_weight_windows=moved(options.pose.zero_weight_windows))
    air = dataclasses.replace(options.air_data,
                              zero_weight_windows=moved(options.air_data.zero_weight_windows))
    # manoeuvre windows all moved, none dropped: an empty list would mean the whole record
    segments = dataclasses.replace(options.segments,
                                   windows=tuple((a - shift, b - shift) for a, b in options.segments.windows))
    return dataclasses.replace(options, pose=pose, air_data=air, segments=segments, window=None)


def stamp_offset_repair(topic: str, header: np.ndarray, recorded: np.ndarray, limit: float,
                        use_record_times: bool) -> Repair | None:
    """Header stamps against record (log) times, both (N,) s: a Repair when they differ by more than
    ``limit`` s (median), or when record times replace the header stamps; else None."""
    header, recorded = np.asarray(header, dtype=np.float64), np.asarray(recorded, dtype=np.float64)
    if header.size == 0:
        return None
    offset = header - recorded
    finite = offset[np.isfinite(offset)]
    median = float(np.median(finite)) if finite.size else 0.0
    worst = float(finite[np.argmax(np.abs(finite))]) if finite.size else 0.0
    far = int((np.abs(finite) > limit).sum())
    what = (f'header stamps differ from the record times by {median:+.6f} s (median; up to {worst:+.6f} s, '
            f'{far} of {header.size} samples beyond input.stamp_offset_limit {limit:g} s)')
    if use_record_times:
        return Repair(topic, 'record_times', int(header.size), float(recorded[0]),
                      f'record times used instead of header stamps (input.use_record_times); {what}')
    if abs(median) <= limit:
        return None
    return Repair(topic, 'stamp_offset', far, float(header[0]),
                  f'{what}: the sensor clock is not the recorder clock; the estimate uses header stamps, so '
                  'every topic must share one clock (set input.use_record_times: true to use record times)')
