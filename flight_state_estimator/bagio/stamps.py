"""Stamps at the bag boundary: float seconds (``core.records``) <-> integer nanoseconds (bags, headers), and
as exact text for messages."""

from __future__ import annotations

from typing import Any

import numpy as np

from flight_state_estimator.errors import InputError

__all__ = ['NS_PER_SECOND', 'format_stamp', 'header_stamp_ns', 'ns_to_seconds', 'seconds_to_ns']

NS_PER_SECOND = 1_000_000_000
_INT32_MAX = 2**31 - 1


def seconds_to_ns(t: np.ndarray | float, *, name: str = 't') -> np.ndarray:
    """Float seconds -> int64 nanoseconds, rounded to the nearest ns (never truncated).

    Same as ``round(t * 1e9)`` wherever ``t * 1e9`` is exact in float64 (t < ~100 days); for epoch-sized
    stamps it splits off whole seconds first, so the result is within 0.5 ns (+1e-7 ns) of the exact
    value of ``t`` where ``round(t * 1e9)`` can be off by 100 ns. Raises InputError (naming ``name``)
    for non-finite or negative stamps or ones past 2038 (int32 sec).
    """
    t = np.asarray(t, dtype=np.float64)
    bad = ~np.isfinite(t) | (t < 0) | (t > _INT32_MAX)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        label = name + (str(list(index)) if index else '')
        value = float(t[index])
        if not np.isfinite(value):
            raise InputError(f'{label} is {value}: stamps must be finite')
        raise InputError(
            f'{label} = {value!r} s is outside 0 .. {_INT32_MAX} s: ROS stamps and bag record times are '
            'unsigned seconds since the epoch; shift the time axis'
        )
    sec = np.floor(t)
    return sec.astype(np.int64) * NS_PER_SECOND + np.rint((t - sec) * 1e9).astype(np.int64)


def ns_to_seconds(ns: np.ndarray | int) -> np.ndarray:
    """Integer nanoseconds -> float seconds: sec + nanosec / 1e9 (the nearest float when sec == 0)."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // NS_PER_SECOND).astype(np.float64) + (ns % NS_PER_SECOND) / 1e9


def format_stamp(ns: int) -> str:
    """A stamp as exact decimal seconds for messages: ``12.000000001 s``."""
    ns = int(ns)
    return f'{ns // NS_PER_SECOND}.{ns % NS_PER_SECOND:09d} s'


def header_stamp_ns(header: Any) -> int:
    """std_msgs/Header -> int ns."""
    return header.stamp.sec * NS_PER_SECOND + header.stamp.nanosec
