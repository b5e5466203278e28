"""The fit-quality gate's remedies as settings: the configuration keys its causes name, and the first
step of each remedy as flat keys and values that a user (``--set``) or a script can apply and refit.

``first_fix`` picks, of a failing fit's fixes in the gate's order, the first that changes the configuration
in effect; a fix that is in effect already (a delay estimated, a walk set) is passed over, so that applying
the fixes one by one walks down the gate's list instead of repeating the first.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .measurements import Measurement

__all__ = ['MEMS_WALK', 'NOISE_FIX', 'WALK_FIX', 'bias_fix', 'bias_key', 'config_prefix', 'delay_key',
           'first_fix', 'sigma_key', 'subject']

#: Bias random walks of a consumer MEMS IMU (m/s^2/sqrt(s), rad/s/sqrt(s); the real-data benchmark's
#: smoother uses them): the walk fix's densities where none are configured (the data do not resolve them,
#: ``core.noise_estimation``), given ones stay.
MEMS_WALK: dict[str, float] = {'imu.accel_bias_random_walk': 1e-3, 'imu.gyro_bias_random_walk': 1e-4}
#: The settings that are the first step of the remedies (``Test.fix``): biases that drift between segments
#: for the drift symptoms (automatic segments already go shorter), the sigmas from the residuals for a
#: sigma that is wrong.
WALK_FIX: dict[str, Any] = {'segments.bias_model': 'random_walk', **MEMS_WALK}
NOISE_FIX: dict[str, Any] = {'solver.noise': 'estimated'}


def subject(m: Measurement) -> str:
    """The measurement as users know it: its source, and for /pose which part."""
    if m.name == 'pose':
        return 'pose.position' if m.kind == 'position' else 'pose.attitude'
    return m.name


def config_prefix(m: Measurement) -> str:
    return m.name if m.name in ('pose', 'air_data') else f'sources.{m.name}'


def sigma_key(m: Measurement) -> str:
    if m.name == 'pose':
        return 'pose.position_sigma' if m.kind == 'position' else 'pose.attitude_sigma'
    return f'{config_prefix(m)}.sigma'


def delay_key(m: Measurement) -> str:
    return f'{config_prefix(m)}.estimate_delay'


def bias_key(m: Measurement) -> str:
    if m.name == 'pose':
        return 'pose.estimate_position_bias' if m.kind == 'position' else 'pose.estimate_attitude_bias'
    return f'{config_prefix(m)}.estimate_bias'


def bias_fix(m: Measurement, column: int) -> dict[str, Any]:
    """The bias flag of the configured component behind internal ``column``: axis labels (x, y, z,
    rot_x, ...) name it, whatever the internal order; other components keep the configured order."""
    name = m.labels[column].rsplit('.', 1)[-1]
    axis = 'xyz'.index(name[-1]) if name[-1:] in ('x', 'y', 'z') and name[-2:-1] in ('', '_') else column
    return {bias_key(m): [k == axis for k in range(max(len(m.labels), axis + 1))]}


def first_fix(fixes: Sequence[Mapping[str, Any]], current: Callable[[str], Any]) -> dict[str, Any]:
    """The first of ``fixes`` (``FitQuality.fixes``) that changes the configuration, merged with it:
    ``current(key)`` is the value in effect (``options.setting``); a flag list turns its components on
    beside the configured ones, a bias random walk that is given stays. {} when every fix is in effect."""
    for fix in fixes:
        merged = {key: _merged(key, value, current(key)) for key, value in fix.items()}
        if any(_plain(current(key)) != _plain(value) for key, value in merged.items()):
            return merged
    return {}


def _merged(key: str, value: Any, current: Any) -> Any:
    if key in MEMS_WALK:
        return current if isinstance(current, (int, float)) and current > 0 else value
    if not (isinstance(value, list) and all(isinstance(v, bool) for v in value)):
        return value
    now = [bool(v) for v in current] if isinstance(current, (list, tuple)) else []
    now += [False] * (len(value) - len(now))
    return [a or (k < len(value) and value[k]) for k, a in enumerate(now)]


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value
