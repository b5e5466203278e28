"""What one run is configured to do: ``Settings`` (I/O, names, live mode, the core's options) from values.

``load_settings`` is the CLI's front door: defaults < generated base < config file < ``--set`` <
command line, validated at once, then ``build_settings``. ``check_runnable`` holds the checks that only
matter when estimating (a bare default configuration is valid but idle).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from ..core.options import (
    STANDARD_PRESSURE,
    AirDataOptions,
    EstimatorOptions,
    ImuOptions,
    PoseOptions,
    RepairOptions,
    SegmentOptions,
    SolverOptions,
    SourceOptions,
)
from ..errors import ConfigError
from .files import parse_set, read_params_file, resolve_config
from .names import SMOOTHED_SUFFIX, FrameNames, TopicNames
from .schema import Entry, entry_by_key
from .validate import pairs, validate

__all__ = [
    'LiveSettings',
    'Settings',
    'build_settings',
    'check_runnable',
    'estimator_options',
    'live_settings',
    'load_settings',
    'with_tf_frames',
]


@dataclass(frozen=True)
class LiveSettings:
    """Live mode (no input bag): the ``live.*`` keys. Times in s, rate in Hz; qos: topic key ->
    'sensor_data' | 'reliable' for the input topics imu, pose, air_data."""

    window: float = 30.0
    period: float = 5.0
    min_window: float = 5.0
    max_rate: float = 2000.0
    queue_depth: int = 10000
    jump_threshold: float = 1.0
    qos: Mapping[str, str] = field(default_factory=lambda: {'imu': 'sensor_data', 'pose': 'reliable',
                                                            'air_data': 'reliable'})

    @property
    def capacity(self) -> int:
        """Samples each input ring buffer holds: a full window at ``max_rate`` (plus one)."""
        return int(math.ceil(self.window * self.max_rate)) + 1


@dataclass(frozen=True)
class Settings:
    """Everything one run needs: I/O settings and the estimator options.

    topics, frames: the names of ``params.names``; estimator: the core's options (``core.options``).
    values: the validated flat key -> value mapping (for printing the effective configuration).
    """

    input_bag: str
    output_bag: str
    output_storage: str
    overwrite: bool
    topics: TopicNames
    frames: FrameNames
    estimator: EstimatorOptions
    keep_alive: bool = False
    linger: float = 1.0
    report: str = ''
    live: LiveSettings = field(default_factory=LiveSettings)
    values: Mapping[str, Any] = field(default_factory=dict)
    use_record_times: bool = False  # input.use_record_times: bag record times instead of header stamps
    stamp_offset_limit: float = 1.0  # input.stamp_offset_limit, s
    output_compression: str = 'zstd'  # output_compression: mcap chunks
    config_files: tuple[str, ...] = ()  # the parameters files read (provenance of the report)


def build_settings(values: Mapping[str, Any]) -> Settings:
    """Settings from validated flat values (the output of ``validate``)."""
    topics = TopicNames(**{k.split('.', 1)[1]: v for k, v in values.items() if k.startswith('topics.')})
    frames = FrameNames(map=values['frames.map'], base_link=values['frames.base_link'],
                        tf_parent=values['tf.parent'], tf_child=values['tf.child'])
    return Settings(
        input_bag=values['input_bag'], output_bag=values['output_bag'],
        output_storage=values['output_storage'], overwrite=values['overwrite'],
        topics=topics, frames=frames, estimator=estimator_options(values),
        keep_alive=values['keep_alive'], linger=values['linger'], report=values['report'],
        live=live_settings(values),
        values=dict(values),
        use_record_times=values['input.use_record_times'],
        stamp_offset_limit=values['input.stamp_offset_limit'],
        output_compression=values['output_compression'],
    )


def with_tf_frames(settings: Settings, input_has_tree: bool) -> Settings:
    """Settings whose ``frames.tf_child`` is resolved: an explicit ``tf.child`` as given; automatic ('')
    = frames.base_link where nothing else publishes that frame (the input has no TF tree), else
    frames.base_link + ``SMOOTHED_SUFFIX``, a child of its own beside the recorded tree."""
    frames = settings.frames
    if frames.tf_child or not input_has_tree:
        return settings
    return dataclasses.replace(settings, frames=dataclasses.replace(
        frames, tf_child=frames.base_link + SMOOTHED_SUFFIX))


def live_settings(values: Mapping[str, Any]) -> LiveSettings:
    """``LiveSettings`` from validated flat values."""
    plain = {k[5:]: v for k, v in values.items() if k.startswith('live.') and not k.startswith('live.qos.')}
    qos = {k[9:]: v for k, v in values.items() if k.startswith('live.qos.')}
    return LiveSettings(**plain, qos=qos)


def estimator_options(values: Mapping[str, Any]) -> EstimatorOptions:
    """The core's ``EstimatorOptions`` from validated flat values."""
    v = values
    start, end = v['window.start'], v['window.end']
    window = None if start == 0.0 and end == 0.0 else (start, end if end > 0.0 else math.inf)
    return EstimatorOptions(
        imu=_section(ImuOptions, 'imu', v),
        pose=_section(PoseOptions, 'pose', v),
        air_data=_section(AirDataOptions, 'air_data', v),
        solver=_section(SolverOptions, 'solver', v),
        segments=_section(SegmentOptions, 'segments', v),
        fixed=tuple(v['parameters.fixed']),
        initial_guess={k.split('.', 1)[1]: x for k, x in v.items() if k.startswith('initial_guess.')},
        prior={k.split('.', 1)[1]: tuple(x) for k, x in v.items() if k.startswith('prior.')},
        window=window,
        gravity=v['gravity'],
        repair=RepairOptions(
            max_bad_fraction=v['input.max_bad_fraction'], clock_jump=v['input.clock_jump'],
            accel_range=v['imu.accel_range'], gyro_range=v['imu.gyro_range'], gap_factor=v['imu.gap_factor'],
            gap_policy=v['imu.gap_policy'], max_bridge=v['imu.max_bridge'], max_speed=v['air_data.max_speed'],
            outlier_distance=v['input.outlier_distance'], max_rotation_step=v['imu.max_rotation_step'],
        ),
        sources=tuple(_source_options(v, name) for name in v.get('sources.names', [])),
        map_origin=tuple(v['sources.map_origin']) if v.get('sources.map_origin') else None,
    )


_Options = TypeVar('_Options', ImuOptions, PoseOptions, AirDataOptions, SolverOptions, SegmentOptions)


def _section(cls: type[_Options], prefix: str, values: Mapping[str, Any]) -> _Options:
    """An options dataclass whose every field is the key ``prefix.<field>``: lists become tuples,
    time windows (start, end) pairs (a schema test checks that every field has its key)."""
    kwargs = {}
    for f in dataclasses.fields(cls):
        key = f'{prefix}.{f.name}'
        value = values[key]
        entry = entry_by_key(key)
        if isinstance(entry, Entry) and entry.kind == 'windows':
            value = pairs(value)
        elif isinstance(value, list):
            value = tuple(value)
        kwargs[f.name] = value
    return cls(**kwargs)


def _source_options(values: Mapping[str, Any], name: str) -> SourceOptions:
    """One ``SourceOptions`` from validated flat values (topic '' = topics.imu for imu_orientation)."""
    def get(field_name: str, default: Any = None) -> Any:
        return values.get(f'sources.{name}.{field_name}', default)

    kind = get('type')
    site, site_geodetic = get('site', []), get('site_geodetic', [])
    return SourceOptions(
        name=name, kind=kind, topic=get('topic') or values['topics.imu'],
        sigma=tuple(get('sigma')), estimate_bias=tuple(get('estimate_bias')),
        sigma_from_covariance=get('sigma_from_covariance', False),
        zero_weight_windows=pairs(get('zero_weight_windows', [])),
        lever_arm=tuple(get('lever_arm', [0.0, 0.0, 0.0])),
        site=tuple(site) if site else None, site_geodetic=tuple(site_geodetic) if site_geodetic else None,
        reference_pressure=get('reference_pressure', STANDARD_PRESSURE),
        origin_altitude=get('origin_altitude', 0.0), ground_height=get('ground_height', 0.0),
        estimate_delay=get('estimate_delay', False), delay=get('delay', 0.0),
        declination=get('declination', 0.0),
    )


def check_runnable(settings: Settings, *, need_input_bag: bool = True) -> None:
    """Checks that only matter when estimating (a bare default configuration is valid but idle)."""
    problems = []
    if need_input_bag and not settings.input_bag:
        problems.append("'input_bag' is required (the recorded bag to estimate from)")
    pose, air = settings.estimator.pose, settings.estimator.air_data
    if (not any(pose.position_sigma) and not any(pose.attitude_sigma) and not any(air.sigma)
            and not settings.estimator.sources):
        problems.append('nothing to fit: pose.position_sigma, pose.attitude_sigma and air_data.sigma are '
                        'all 0 and sources.names is empty (give the noise of what was measured, e.g. -c '
                        'xv5_transition)')
    if problems:
        raise ConfigError('; '.join(problems))


def load_settings(config: str | Path | None = None, sets: Sequence[str] = (),
                  overrides: Mapping[str, Any] | None = None,
                  base: tuple[str, Mapping[str, Any]] | None = None) -> Settings:
    """Settings for the CLI: defaults < ``base`` < config file (path or shipped name) < ``--set`` <
    ``overrides``.

    ``base``: (name, flat values), e.g. the config generated from the input (``autoconfig``);
    ``overrides`` are values from dedicated command-line arguments (input bag, -o, --storage, ...).
    """
    layers: list[tuple[str, Mapping[str, Any]]] = [base] if base is not None else []
    if config:
        path = resolve_config(str(config))
        layers.append((str(path), read_params_file(path)))
    if sets:
        layers.append(('--set', parse_set(sets)))
    if overrides:
        layers.append(('command line', dict(overrides)))
    settings = build_settings(validate(layers))
    return dataclasses.replace(settings, config_files=(str(path),)) if config else settings


