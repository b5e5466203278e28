"""A config that writes itself: `fse info IN --config-skeleton`, and what `fse estimate IN` uses without -c.

From what a bag or log holds, one parameters file that loads as it stands and is a sensible first try:

* the IMU noise densities estimated from the data (``core.imu_noise``: rest spans, else second
  differences), marked as estimates;
* every source the data carry, with its sigma from the data where the data give one (a GNSS receiver's
  reported accuracy per sample: ``sigma_from_covariance``; external vision's observation variance) and a
  typical value otherwise, marked EDIT; ``solver.noise: estimated`` whenever a sigma is such a guess, so
  the fit sets every fitted sigma to its residual level;
* what the log's parameters say (GNSS delay and antenna offset, declination: ``importers``), each with
  the parameter it came from;
* attitude measured only where an independent attitude sensor is recorded (an AHRS orientation, a
  /pose attitude that varies): an autopilot's own attitude is a reference, never a measurement;
* multiple shooting for drone logs, by the core's automatic segmenting (``segments.length: 0``: one
  segment, halved while the fit cannot follow the IMU's drift, down to ``segments.min_length``; a
  fixed length of 10 s stalled short of convergence on every public log) and a logging dropout
  starting a new segment (``imu.gap_policy: segment``).

``GeneratedConfig.text()`` is the YAML with a comment per value; ``values()`` the flat keys, which
`fse estimate` loads as the lowest layer (the command line's --set still goes on top).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from . import bagio, importers
from .bagio import messages as m
from .bagio.log_config import ConfigValue, read_log_config
from .bagio.references import read_references
from .config_suggestion import POSITION_CONSTANT, YAW_CONSTANT
from .core.imu_noise import estimate_imu_noise
from .core.options import SOURCE_KINDS, SourceOptions
from .errors import BagError, ConfigError, InputError
from .importers import TOPICS, ImportedFlight
from .params import check_runnable
from .params.names import TopicNames

__all__ = ['GeneratedConfig', 'check_generated', 'for_input', 'for_log']

log = logging.getLogger('flight_state_estimator')

#: Typical sigmas where the data give none (all marked EDIT; solver.noise: estimated refines them).
GUESS = {
    'navsatfix': [1.5, 1.5, 3.0],
    'gnss_velocity': [0.3, 0.3, 0.5],
    'baro': [1.0],
    'magnetometer': [2e-6] * 3,
    'pose': [1.0, 1.0, 1.0],
    'pose_covariance': [1.0, 1.0, 1.0],
    'point': [1.0, 1.0, 1.0],
    'radar': [3.0, 0.0005, 0.0005],
    'altitude': [0.3],
    'imu_orientation': [0.005, 0.005, 0.017],
}
_UNITS = {
    'navsatfix': 'm ENU x, y, z',
    'gnss_velocity': 'm/s ENU x, y, z',
    'baro': 'm of altitude',
    'magnetometer': 'T body FLU x, y, z',
    'pose': 'm ENU x, y, z',
    'pose_covariance': 'm ENU x, y, z',
    'point': 'm ENU x, y, z',
    'radar': 'range m, azimuth rad, elevation rad',
    'altitude': 'm of height',
    'imu_orientation': 'rad about body x, y, z',
}


@dataclass
class GeneratedConfig:
    """A generated parameters file: (key, value, comment) entries in file order, and notes (one line each)
    on what the data lack or what to check."""

    source: str
    entries: list[tuple[str, Any, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    #: Why an estimate with this config cannot tell where the vehicle went ('' = it can): nothing measures
    #: the horizontal position or velocity (``unmeasured_position``).
    unmeasured: str = ''

    def set(self, key: str, value: Any, comment: str = '') -> None:
        """Set (or replace) one key."""
        for i, (k, _, c) in enumerate(self.entries):
            if k == key:
                self.entries[i] = (key, value, comment or c)
                return
        self.entries.append((key, value, comment))

    def get(self, key: str, default: Any = None) -> Any:
        return next((v for k, v, _ in self.entries if k == key), default)

    def values(self) -> dict[str, Any]:
        """Flat key -> value (a config layer)."""
        return {k: v for k, v, _ in self.entries}

    def text(self) -> str:
        """The parameters file (``estimator: ros__parameters:``), one comment per value."""
        lines = [
            f'# flight_state_estimator config generated for {self.source}',
            '# (fse info IN --config-skeleton); values marked EDIT are guesses, "estimate" ones come',
            '# from the data; check them against your installation.',
        ]
        lines += [f'# note: {n}' for n in self.notes]
        lines += ['estimator:', '  ros__parameters:']
        written: list[str] = []
        for key, value, comment in self._grouped():
            parts = key.split('.')
            common = 0
            while common < min(len(parts) - 1, len(written)) and parts[common] == written[common]:
                common += 1
            for depth in range(common, len(parts) - 1):
                lines.append('    ' + '  ' * depth + parts[depth] + ':')
            written = parts[:-1]
            line = '    ' + '  ' * (len(parts) - 1) + f'{parts[-1]}: {_yaml(value)}'
            lines.append(line + (f'  # {comment}' if comment else ''))
        return '\n'.join(lines) + '\n'

    def _grouped(self) -> list[tuple[str, Any, str]]:
        """The entries with every section together, in the order its first key came (a section written
        twice would be a duplicate YAML key, the later one replacing the first)."""
        order: dict[tuple[str, ...], int] = {}
        for key, _, _ in self.entries:
            parts = tuple(key.split('.')[:-1])
            for depth in range(1, len(parts) + 1):
                order.setdefault(parts[:depth], len(order))

        def rank(entry: tuple[str, Any, str]) -> tuple[int, ...]:
            parts = tuple(entry[0].split('.')[:-1])
            return tuple(order[parts[:depth]] for depth in range(1, len(parts) + 1))

        return sorted(self.entries, key=rank)


def _yaml(value: Any) -> str:
    if isinstance(value, float):
        return repr(float(value)) if value == value else '.nan'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml(v) for v in value) + ']'
    if isinstance(value, str) and value == '':
        return "''"
    text = yaml.safe_dump(value, default_flow_style=True).strip()
    return text[:-4].strip() if text.endswith('...') else text


def for_input(path: str | Path) -> GeneratedConfig:
    """The generated config of a bag or an autopilot log (``importers.is_log``)."""
    if importers.is_log(path):
        return for_log(importers.read_log(path))
    flight = importers.read_px4_bag(path) or imported_bag(path)
    if flight is not None:
        return for_log(flight)
    return for_bag(path)


def check_generated(settings: Any, generated: GeneratedConfig) -> None:
    """A one-line error naming what to set when the generated config has nothing to fit (ConfigError) or
    nothing that says where the vehicle went (InputError: the data lack it)."""
    try:
        check_runnable(settings)
    except ConfigError as err:
        why = '; '.join(generated.notes) or str(err)
        raise ConfigError(f'{settings.input_bag}: the generated config has nothing to fit ({why}); give -c '
                          'CONFIG with a position, velocity or attitude source (docs/logs.md)') from err
    if generated.unmeasured and unmeasured_position(settings.values, ''):
        raise InputError(f'{settings.input_bag}: {generated.unmeasured}')


#: Source name -> type of the sources `fse import` writes (``importers.TOPICS``).
IMPORTED_KINDS = {
    'gnss': 'navsatfix',
    'gnss_velocity': 'gnss_velocity',
    'baro': 'baro',
    'mag': 'magnetometer',
}


def imported_bag(path: str | Path) -> Any:
    """A bag `fse import` wrote (it carries /autopilot/parameters) as the ImportedFlight it came from, so
    that its generated config is the log's; None for any other bag."""
    found = read_log_config(path)
    if found is None:
        return None
    parameters, config, notes = found
    present = {t.name for t in bagio.describe_bag(path).topics}
    sources = [
        SourceOptions(
            name,
            kind,
            TOPICS[name],
            (1.0,) * SOURCE_KINDS[kind].dimension,
            (False,) * SOURCE_KINDS[kind].dimension,
        )
        for name, kind in IMPORTED_KINDS.items()
        if TOPICS[name] in present
    ]
    names = TopicNames(imu=TOPICS['imu'], pose=TOPICS['pose'], air_data=TOPICS['air_data'])
    record = bagio.read_flight(path, names, need_pose=False, need_air_data=False, sources=sources)
    record.references = read_references(path)
    origin = next((c.value for c in config if c.key == 'sources.map_origin'), None)
    record.map_origin = tuple(origin) if origin else None
    status = 'fixed' if record.source_named('gnss') is not None else 'absent'
    return ImportedFlight(
        record, 'imported bag', 'from fse import', parameters, list(config), list(notes), status
    )


# ---------------------------------------------------------------------------------------------- logs


def for_log(flight: Any) -> GeneratedConfig:
    """The generated config of an ``importers.ImportedFlight`` (its topics: ``importers.TOPICS``)."""
    r = flight.record
    out = GeneratedConfig(f'{r.source} ({flight.autopilot or flight.log_format})')
    out.notes += flight.notes
    given = {c.key: c for c in flight.config}

    def from_log(key: str, default: Any, comment: str) -> None:
        c = given.get(key)
        out.set(key, c.value if c is not None else default, f'from {c.origin}' if c is not None else comment)

    out.set('topics.imu', TOPICS['imu'], 'sensor_msgs/Imu, base_link FLU')
    _imu_noise(out, given)
    _imu_priors(out)
    guessed = False
    if r.pose is not None:
        out.set('topics.pose', TOPICS['pose'], 'external vision (EKF2 aid sources): position and yaw')
        from_log('pose.position_sigma', [0.1] * 3, 'EDIT: m ENU x, y, z')
        from_log('pose.attitude_sigma', [0.0, 0.0, 0.1], 'EDIT: rad roll, pitch, yaw; 0 = not measured')
        out.set(
            'pose.estimate_attitude_bias',
            [False, False, False],
            'the vision frame is the map frame (its positions are in it): its yaw has no offset to it',
        )
    if r.air_data is not None:
        out.set('topics.air_data', TOPICS['air_data'], 'Vector3Stamped: x = airspeed m/s')
        out.set('air_data.encoding', 'airspeed')
        out.set('air_data.sigma', [1.0, 0.0, 0.0], 'EDIT: m/s of airspeed (y, z unused)')
        out.set('air_data.estimate_scale', [True, False, False], 'pitot calibration (and EAS -> TAS)')
        out.set('air_data.estimate_wind', [True, True, False], 'a constant horizontal wind')
        guessed = True
    names = []
    for s in r.sources:
        names.append(s.name)
    if names:
        out.set('sources.names', names)
    if 'sources.map_origin' in given:
        from_log('sources.map_origin', [], '')
    for s in r.sources:
        guessed |= _log_source(out, s, from_log)
    for key in ('window.end', 'imu.accel_range', 'imu.gyro_range'):
        if key in given:
            from_log(key, 0.0, '')
    _solver(out, r.imu.t[-1] - r.imu.t[0], guessed or r.pose is not None, segments=True)
    out.set(
        'imu.gap_policy', 'segment', 'a logging dropout starts a new segment instead of costing the flight'
    )
    _nothing_to_fit(out, flight)
    return out


def _imu_noise(out: GeneratedConfig, given: dict) -> None:
    """The IMU noise densities left at 0: the estimator estimates them from the data itself (the samples,
    then the continuity defects of the fit, core.noise_estimation), which a value here would stop; the
    data's own figure is in the comment, for a datasheet comparison."""
    for key in ('imu.accel_noise_density', 'imu.gyro_noise_density'):
        c = given.get(key)
        if c is not None:
            unit = 'm/s^2/sqrt(Hz)' if 'accel' in key else 'rad/s/sqrt(Hz)'
            method = 'at rest' if 'at rest' in c.origin else 'second differences, reads high in flight'
            out.set(key, 0.0, f'0 = estimated by the fit; the data show {c.value:.3g} {unit} ({method})')


#: Priors on the IMU biases of an autopilot (calibrated onboard): without them a hover cannot tell a
#: tilt from an accelerometer bias (correlation 0.997 on sample_px4_events.ulg; the fit then drifts to
#: 2 deg of roll against EKF2, which holds the same prior knowledge in its bias process model).
IMU_BIAS_PRIOR = {'accel': 0.1, 'gyro': 0.02}  # m/s^2, rad/s (1 sigma)


def _imu_priors(out: GeneratedConfig) -> None:
    for triad, sigma in IMU_BIAS_PRIOR.items():
        unit = 'm/s^2' if triad == 'accel' else 'rad/s'
        for axis in 'xyz':
            out.set(
                f'prior.{triad}_bias_{axis}',
                [0.0, sigma],
                f'{unit}: an autopilot calibrates its IMU; a hover cannot tell tilt from accel bias',
            )


def _log_source(out: GeneratedConfig, s: Any, from_log: Any) -> bool:
    """The keys of one imported source; True when its sigma is a guess."""
    p = f'sources.{s.name}'
    out.set(f'{p}.type', s.kind)
    out.set(f'{p}.topic', s.topic)
    if s.kind == 'navsatfix':
        out.set(f'{p}.sigma', GUESS['navsatfix'], 'm ENU x, y, z; used where a fix reports no accuracy')
        out.set(
            f'{p}.sigma_from_covariance', True, "per fix from the receiver's reported accuracy (eph, epv)"
        )
        from_log(f'{p}.lever_arm', [0.0, 0.0, 0.0], 'EDIT: m body FLU, IMU to the antenna')
        from_log(f'{p}.delay', 0.0, 'EDIT: s, the receiver lag')
        return False
    if s.kind == 'gnss_velocity':
        out.set(f'{p}.sigma', GUESS['gnss_velocity'], 'm/s ENU; used where a sample reports no accuracy')
        out.set(f'{p}.sigma_from_covariance', True, "per sample from the receiver's speed accuracy")
        from_log(f'{p}.lever_arm', [0.0, 0.0, 0.0], 'EDIT: m body FLU, IMU to the antenna')
        from_log(f'{p}.delay', 0.0, 'EDIT: s, the receiver lag')
        return False
    if s.kind == 'baro':
        out.set(f'{p}.sigma', GUESS['baro'], 'EDIT: m of altitude (propeller wash makes it worse)')
        out.set(f'{p}.estimate_bias', [True], 'the altitude offset of the standard atmosphere')
        from_log(f'{p}.origin_altitude', 0.0, 'm')
        return True
    if s.kind == 'magnetometer':
        out.set(f'{p}.sigma', GUESS['magnetometer'], 'EDIT: T body FLU x, y, z')
        from_log(f'{p}.estimate_bias', [False, False, False], 'hard-iron bias (calibrated onboard: false)')
        from_log(f'{p}.declination', 0.0, 'EDIT: rad, magnetic north east of true north')
        return True
    out.set(f'{p}.sigma', GUESS[s.kind], f'EDIT: {_UNITS[s.kind]}')
    return True


def _solver(out: GeneratedConfig, duration: float, guessed: bool, segments: bool = False) -> None:
    """solver.noise estimated where sigmas are guesses; for a drone log (``segments``) the automatic
    multiple shooting said explicitly (a bag keeps the default, the same automatic choice)."""
    if guessed:
        out.set('solver.noise', 'estimated', 'the sigmas marked EDIT are guesses: fit them to the residuals')
    out.set('solver.max_iterations', 50)
    if segments:
        out.set('segments.length', 0.0, 'automatic multiple shooting: one segment, halved while the fit '
                'cannot follow the IMU drift (a drone IMU drifts within seconds)')


def _nothing_to_fit(out: GeneratedConfig, flight: Any) -> None:
    v = out.values()
    if (
        not v.get('sources.names')
        and not any(v.get('pose.position_sigma', [0]))
        and not any(v.get('air_data.sigma', [0]))
    ):
        out.notes.append(
            'nothing but the IMU: no GNSS fix, vision, baro or magnetometer to fit; record a '
            'position or attitude source, or add one under sources.*'
        )
    out.unmeasured = unmeasured_position(
        v, f'GNSS {flight.gnss_status.replace("_", " ")}, no external vision'
    )


#: Source types that measure where the vehicle is (or how fast it goes) horizontally.
_HORIZONTAL = ('navsatfix', 'gnss_velocity', 'pose', 'pose_covariance', 'point', 'radar')


def unmeasured_position(values: dict, what: str) -> str:
    """'' when the config measures the horizontal position or velocity, else the one-line reason and what
    to set (without it x0, y0, vx0, vy0 are not identifiable)."""
    kinds = [values.get(f'sources.{n}.type') for n in values.get('sources.names', [])]
    pose = values.get('pose.position_sigma', [0.0, 0.0, 0.0])
    if any(k in _HORIZONTAL for k in kinds) or pose[0] > 0 or pose[1] > 0:
        return ''
    if {'x0', 'y0', 'vx0', 'vy0'} <= set(values.get('parameters.fixed', [])):
        return ''
    return (
        f'nothing measures the horizontal position or velocity ({what}); give -c CONFIG with a position '
        'source, or --set parameters.fixed=[x0,y0,vx0,vy0] for an attitude and height estimate from rest'
    )


# ---------------------------------------------------------------------------------------------- bags


def for_bag(path: str | Path) -> GeneratedConfig:
    """The generated config of a ROS bag (its topics as ``bagio.describe_bag`` finds them)."""
    info = bagio.describe_bag(path)
    if info.refused:  # a topic read too short of what the bag lists: no config from what is left
        raise BagError(info.refused[0])
    out = GeneratedConfig(str(path))
    imu_topic = bagio.choose_imu_topic(info)
    if imu_topic is None:
        out.set('topics.imu', info.topic_names.imu, 'EDIT: no sensor_msgs/Imu topic in the bag')
        out.notes.append('no sensor_msgs/Imu topic: the estimator needs one (body rates and specific force)')
        return out
    out.set('topics.imu', imu_topic, 'sensor_msgs/Imu')
    record = bagio.read_flight(
        path, info.topic_names.__class__(imu=imu_topic), need_pose=False, need_air_data=False, check=False
    )
    given = _bag_imu_noise(record.imu)
    _imu_noise(out, given)
    guessed = False
    pose = info.topic(info.topic_names.pose)
    if pose is not None and pose.msgtype == m.POSE_STAMPED and info.pose is not None:
        guessed |= _bag_pose(out, info)
    candidates = [c for c in info.sources if not c.reference]
    air = info.topic(info.topic_names.air_data)
    if air is not None and air.msgtype == m.VECTOR3_STAMPED and air.count:
        out.set('topics.air_data', air.name, 'Vector3Stamped: body FLU air-relative velocity (the contract)')
        positions = any(out.get('pose.position_sigma', [0.0])) or any(
            c.kind in _HORIZONTAL for c in candidates
        )
        if positions:  # the air data then give the wind: fitting them assumes a calm air mass
            out.set(
                'air_data.sigma',
                [0.0, 0.0, 0.0],
                'not fitted, the wind output only (positions are '
                'measured); EDIT: m/s to fit them, with air_data.estimate_wind',
            )
        else:
            out.set('air_data.sigma', [0.5, 0.5, 0.5], 'EDIT: m/s body FLU x, y, z; 0 = not fitted')
            guessed = True
            out.set(
                'parameters.fixed', ['x0', 'y0', 'z0'], 'no position is measured: the map origin is the start'
            )
    if candidates:
        out.set('sources.names', [c.name for c in candidates])
    known = {c.topic: c for c in candidates}
    if any(c.kind == 'navsatfix' for c in candidates):
        out.set('sources.map_origin', [], '[lat deg, lon deg, height m] of the map; [] = the first fix')
    for c in known.values():
        guessed |= _bag_source(out, c, imu_topic)
    references = [c.topic for c in info.sources if c.reference]
    if references:
        out.notes.append(f"{', '.join(references)}: the autopilot's own estimate, compared with, not fitted")
    duration = float(record.imu.t[-1] - record.imu.t[0]) if record.imu.t.size > 1 else 0.0
    _solver(out, duration, guessed)
    v = out.values()
    out.unmeasured = (
        '' if any(v.get('air_data.sigma', [0])) else unmeasured_position(v, 'no position topic in the bag')
    )
    if (
        not candidates
        and not any(v.get('pose.position_sigma', [0]))
        and not any(v.get('pose.attitude_sigma', [0]))
        and not any(v.get('air_data.sigma', [0]))
    ):
        out.notes.append(
            'nothing to fit besides the IMU: no position, attitude, air-data or other source '
            'topic; add one (topics.pose, sources.*)'
        )
    return out


def _bag_imu_noise(imu: Any) -> dict:
    try:
        noise = estimate_imu_noise(imu)
    except ValueError:
        return {}
    return {
        'imu.accel_noise_density': ConfigValue(
            'imu.accel_noise_density', float(f'{noise.accel_density:.3g}'), noise.note
        ),
        'imu.gyro_noise_density': ConfigValue(
            'imu.gyro_noise_density', float(f'{noise.gyro_density:.3g}'), noise.note
        ),
    }


def _bag_pose(out: GeneratedConfig, info: Any) -> bool:
    """/pose: positions where they vary, attitude components where they vary (a placeholder is not
    measured); True (the sigmas are guesses) when anything is measured."""
    p = info.pose
    positions = p.position_range >= POSITION_CONSTANT
    ranges = (p.roll_range, p.pitch_range, p.yaw_range) if p.orientation_valid else (0.0, 0.0, 0.0)
    attitude = [0.01 if r >= YAW_CONSTANT else 0.0 for r in ranges]
    attitude[2] = 0.03 if attitude[2] else 0.0
    if not positions and not any(attitude):
        out.notes.append(
            f'{info.topic_names.pose}: constant position and orientation (placeholders?): not used'
        )
        return False
    out.set('topics.pose', info.topic_names.pose, 'PoseStamped, map ENU')
    out.set(
        'pose.position_sigma',
        [1.0, 1.0, 1.0] if positions else [0.0, 0.0, 0.0],
        'EDIT: m ENU x, y, z; 0 = not measured' + ('' if positions else ' (constant in the bag)'),
    )
    out.set(
        'pose.attitude_sigma', attitude, 'EDIT: rad roll, pitch, yaw; 0 = not measured (constant in the bag)'
    )
    if attitude[2] and not positions:  # nothing else tells the heading: its offset would be yaw0's twin
        out.set(
            'pose.estimate_attitude_bias',
            [True, True, False],
            'no position measured: the yaw bias is not separable from yaw0 (give prior.pose_yaw_bias)',
        )
    return True


def _bag_source(out: GeneratedConfig, c: Any, imu_topic: str) -> bool:
    p = f'sources.{c.name}'
    out.set(
        f'{p}.type',
        c.kind,
        f'{c.msgtype}, {c.count} messages, {c.mean_rate:.1f} Hz' + (f'; {c.note}' if c.note else ''),
    )
    out.set(
        f'{p}.topic',
        c.topic if c.topic != imu_topic or c.kind != 'imu_orientation' else '',
        'the IMU topic' if c.kind == 'imu_orientation' and c.topic == imu_topic else '',
    )
    covariance = c.kind in ('navsatfix', 'gnss_velocity', 'pose_covariance') and c.covariance
    out.set(
        f'{p}.sigma',
        GUESS[c.kind],
        ('used where a message gives no covariance; ' if covariance else 'EDIT: ') + _UNITS[c.kind],
    )
    if c.kind in ('navsatfix', 'gnss_velocity', 'pose_covariance', 'magnetometer'):
        out.set(
            f'{p}.sigma_from_covariance',
            bool(covariance),
            'per sample from the message covariance' if covariance else 'the messages carry no covariance',
        )
    if c.kind == 'radar':
        out.set(f'{p}.site', [0.0, 0.0, 0.0], 'EDIT: m map ENU of the antenna (or site_geodetic)')
        out.set(f'{p}.estimate_bias', [True, True, True], 'range, azimuth, elevation')
    elif c.kind == 'baro':
        out.set(f'{p}.reference_pressure', 101325.0, 'EDIT: Pa, QNH (101325 = pressure altitude)')
        out.set(
            f'{p}.origin_altitude',
            float(round(c.first_altitude, 3)),
            "estimate: m, the first sample's altitude in that reference (the offset is estimated)",
        )
        out.set(f'{p}.estimate_bias', [True])
    elif c.kind == 'altitude':
        out.set(f'{p}.ground_height', 0.0, 'EDIT: m, ENU z of the ground plane')
    elif c.kind == 'imu_orientation':
        out.set(f'{p}.estimate_bias', [True, True, True], 'misalignment x, y, z')
    elif c.kind == 'magnetometer':
        out.set(f'{p}.declination', 0.0, 'EDIT: rad, magnetic north east of true north')
    if c.kind not in ('imu_orientation', 'magnetometer'):
        out.set(
            f'{p}.lever_arm', [0.0, 0.0, 0.0], 'EDIT: m body FLU, IMU to the antenna (a TF tree overrides 0)'
        )
    return not covariance
