"""Read recorded flights and our own output bags into ``core.records``: which topics and sources to read,
and the record they make.

Time is the header stamp, never the record time. Each input topic is selected, collected and decoded by
``topics`` (in bulk where the bag allows), then ``checks`` applies the input rules (finite values,
increasing stamps, nothing read short of what the bag lists); the bag itself is opened by ``opening``.
Every failure is a one-line ``BagError`` (the file) or ``InputError`` (its content).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader

from flight_state_estimator.core.options import SOURCE_KINDS, SourceOptions
from flight_state_estimator.core.records import (
    BiasEstimate,
    FlightRecord,
    GeodeticSeries,
    OutputSeries,
    SourceSeries,
    WindSeries,
)
from flight_state_estimator.core.repair import Repair
from flight_state_estimator.errors import BagError, InputError
from flight_state_estimator.params.names import DEFAULT_TOPICS, TopicNames

from . import bulk as bulk_codec
from . import messages as m
from .checks import (
    DEFAULT_MAX_BAD_FRACTION,
    check_series,
    compare_counts,
    source_fields,
    stamps_against_record_times,
    usable_samples,
)
from .decoding import (
    Decoded,
    air_data_series,
    decode_fluid_pressure,
    decode_imu,
    decode_magnetic_field,
    decode_navsatfix,
    decode_odometry,
    decode_parameters,
    decode_point,
    decode_pose,
    decode_pose_with_covariance,
    decode_range,
    decode_triple,
    decode_twist,
    decode_twist_covariance,
    decode_vector3,
    imu_series,
    odometry_series,
    pose_series,
    source_series,
)
from .opening import one_line, open_bag
from .references import references_of
from .stamps import header_stamp_ns, ns_to_seconds
from .tf import static_transforms
from .topics import (
    ProgressHook,
    ReadCounter,
    TopicKind,
    bag_span,
    bulk_mcap,
    connections_of,
    decode_payloads,
    empty_topic_text,
    read_raw,
    read_topics,
    select_topic,
    topics_present,
)

__all__ = ['IMU_KIND', 'POSE_KIND', 'AIR_DATA_KIND', 'read_flight', 'read_output']

_log = logging.getLogger(__name__)


IMU_KIND = TopicKind('imu', m.IMU, decode_imu, bulk_codec.decode_imu)
POSE_KIND = TopicKind('pose', m.POSE_STAMPED, decode_pose, bulk_codec.decode_pose)
AIR_DATA_KIND = TopicKind('air_data', m.VECTOR3_STAMPED, decode_vector3, bulk_codec.decode_vector3)


#: Decoder per additional source type (``core.options.SOURCE_KINDS``; imu_orientation reads an Imu).
_SOURCE_DECODERS: dict[str, Callable[[Iterable[Any]], Decoded]] = {
    'pose': decode_pose,
    'pose_covariance': decode_pose_with_covariance,
    'point': decode_point,
    'navsatfix': decode_navsatfix,
    'radar': decode_triple,
    'baro': decode_fluid_pressure,
    'altitude': decode_range,
    'imu_orientation': decode_imu,
    'gnss_velocity': decode_twist,
    'magnetometer': decode_magnetic_field,
}
#: Bulk decoders of the additional sources whose type has a fixed layout (``bulk.SCHEMAS``).
_SOURCE_BULK: dict[tuple[str, str], Callable[[Sequence[bytes]], Decoded | None]] = {
    ('pose', m.POSE_STAMPED): bulk_codec.decode_pose,
    ('imu_orientation', m.IMU): bulk_codec.decode_imu,
}


def _select_source(reader: AnyReader, path: Path, source: SourceOptions) -> list:
    """The connections of a configured source's topic, after the presence and type checks."""
    spec = SOURCE_KINDS[source.kind]
    key = f'sources.{source.name}'
    connections = [c for c in reader.connections if c.topic == source.topic]
    if not connections:
        raise InputError(
            f'{path}: topic {source.topic} of source {source.name} ({" or ".join(spec.msgtypes)}) not in the '
            f'bag; topics present: {topics_present(reader)}; set {key}.topic or remove {source.name} from '
            'sources.names'
        )
    wrong = sorted({c.msgtype for c in connections if c.msgtype not in spec.msgtypes})
    if wrong:
        raise InputError(
            f'{path}: topic {source.topic} of source {source.name} has type {", ".join(wrong)}, but '
            f'{key}.type {source.kind} reads {" or ".join(spec.msgtypes)}; fix {key}.type or {key}.topic'
        )
    return connections


def _source_series(path: Path, source: SourceOptions, decoded: Decoded, listed: int,
                   check: bool = True) -> SourceSeries:
    """Apply the source's validity rules (dropped samples are counted) and, with ``check``, the input
    rules (else ``core.repair`` repairs what it can)."""
    if source.kind == 'imu_orientation' and 'orientation' not in decoded.fields and len(decoded.stamps_ns):
        raise InputError(
            f'{path}: source {source.name}: the Imu messages on {source.topic} carry no orientation '
            '(orientation_covariance[0] = -1, or zero quaternions); remove the source or record the AHRS '
            'orientation in the Imu messages'
        )
    decoded, dropped, why = usable_samples(source.kind, decoded)
    if dropped:
        _log.warning('%s: source %s (%s): %d of %d samples %s dropped', path, source.name, source.topic,
                     dropped, dropped + len(decoded.stamps_ns), why)
    if len(decoded.stamps_ns) == 0:
        if dropped:
            raise InputError(f'{path}: source {source.name} ({source.topic}): every sample is {why}')
        raise InputError(empty_topic_text(path, source.topic, listed))
    if check:
        check_series(source.topic, decoded.stamps_ns, source_fields(source.kind, decoded),
                     source=str(path))
    return source_series(source.name, source.kind, source.topic, decoded)


def read_flight(
    path: str | Path,
    topics: TopicNames = DEFAULT_TOPICS,
    *,
    need_pose: bool,
    need_air_data: bool,
    sources: Sequence[SourceOptions] = (),
    progress: ProgressHook | None = None,
    bulk: bool = True,
    check: bool = True,
    use_record_times: bool = False,
    stamp_offset_limit: float | None = None,
    max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION,
) -> FlightRecord:
    """Read the input topics of a recorded flight into a FlightRecord (float seconds of header stamps).

    The IMU topic is always required; pose / air data only when asked for. A topic that is not needed
    is still read when present; if it is unusable (wrong type, empty, failing the checks) it is left
    None and a warning is logged. Raises BagError (unreadable file) or InputError (missing topic, wrong
    type, 0 messages, non-finite value, stamps going back or repeated), each one line naming the topic.
    ``sources``: the additional measurement sources (config ``sources.*``), each required, read into
    ``FlightRecord.sources`` (samples their message marks invalid are dropped and counted in a warning).
    ``progress(read, listed)`` is called as messages are read (first with 0, last with all of them).
    ``bulk=False`` reads and decodes every message through rosbags (the fallback path; the same
    arrays); with ``bulk`` an indexed .mcap is read by ``mcap_bulk`` (see ``bulk_mcap``).

    ``check=False`` leaves the input rules (finite values, increasing stamps) of the IMU, pose and air
    data to ``core.repair``, which repairs what it can. ``use_record_times``: the bag's record times
    replace their header stamps. ``stamp_offset_limit`` (s): header stamps that far from the record
    times are a warning. Those and the bag-level repairs of ``open_bag`` go into ``FlightRecord.repairs``,
    and so does every topic read short of what the bag lists (``compare_counts``; more than
    ``max_bad_fraction`` of a topic missing: BagError).
    """
    path = Path(path)
    wanted = [
        (IMU_KIND, topics.imu, True),
        (POSE_KIND, topics.pose, need_pose),
        (AIR_DATA_KIND, topics.air_data, need_air_data),
    ]
    repairs: list[Repair] = []
    record_ns: dict[str, Sequence[int] | np.ndarray] = {}  # lists, or arrays when read in bulk
    with open_bag(path, repairs) as reader:
        selected: dict[str, tuple[str, TopicKind, list]] = {}
        for kind, topic, required in wanted:
            connections = select_topic(reader, path, topic, kind, required=required)
            if connections is not None:
                selected[kind.key] = (topic, kind, connections)
        for source in sources:
            connections = _select_source(reader, path, source)
            msgtype = connections[0].msgtype
            kind = TopicKind(f'sources.{source.name}', msgtype, _SOURCE_DECODERS[source.kind],
                             _SOURCE_BULK.get((source.kind, msgtype)))
            selected[kind.key] = (source.topic, kind, connections)
        listed = {key: sum(c.msgcount for c in conns) for key, (_, _, conns) in selected.items()}
        summary = bulk_mcap(reader, path, repairs) if bulk else None
        frame_ids: dict[str, str] = {}
        decoded = read_topics(reader, selected, progress, bulk_ok=bulk, record_ns=record_ns, summary=summary,
                              frame_ids=frame_ids)
        transforms, references = tuple(static_transforms(reader)), references_of(reader)
        span = bag_span(reader)
    for key, (topic, _, _) in selected.items():
        repair = compare_counts(path, topic, record_ns[key], listed[key], span, max_bad_fraction)
        if repair is not None:
            repairs.append(repair)
    extra = tuple(_source_series(path, s, decoded[f'sources.{s.name}'], listed[f'sources.{s.name}'], check)
                  for s in sources)
    contract = {k.key: t for k, t, _ in wanted if k.key in decoded}
    decoded.update(stamps_against_record_times({k: decoded[k] for k in contract}, record_ns, contract,
                                               use_record_times, stamp_offset_limit, repairs))

    series: dict[str, Any] = {}
    for kind, topic, required in wanted:
        if kind.key not in decoded:
            continue
        d = decoded[kind.key]
        try:
            if len(d.stamps_ns) == 0:
                raise InputError(empty_topic_text(path, topic, listed[kind.key]))
            if check:
                check_series(topic, d.stamps_ns, d.fields, source=str(path))
        except InputError as err:
            if required:
                raise
            _log.warning('%s (topic not needed: ignored)', err)
            continue
        series[kind.key] = d
    imu = imu_series(series['imu'])
    imu.frame_id = frame_ids.get('imu', '')
    air_data = air_data_series(series['air_data']) if 'air_data' in series else None
    if air_data is not None:
        air_data.frame_id = frame_ids.get('air_data', '')
    return FlightRecord(
        imu=imu,
        pose=pose_series(series['pose']) if 'pose' in series else None,
        air_data=air_data,
        source=str(path),
        sources=extra,
        repairs=repairs,
        transforms=transforms,
        references=references,
        frame_ids={key: frame_ids[key] for key in series if key in frame_ids},
    )


_ODOMETRY_KIND = TopicKind('odometry', m.ODOMETRY, decode_odometry, bulk_codec.decode_odometry)
_WIND_KIND = TopicKind('wind', m.VECTOR3_STAMPED, decode_vector3, bulk_codec.decode_vector3)
_WIND_COVARIANCE_KIND = TopicKind('wind_covariance', m.TWIST_WITH_COVARIANCE_STAMPED,
                                  decode_twist_covariance, bulk_codec.decode_twist_covariance)
_FIX_KIND = TopicKind('fix', m.NAV_SAT_FIX, decode_navsatfix, bulk_codec.decode_navsatfix)


def _vector(msg: Any) -> np.ndarray:
    return np.array([msg.vector.x, msg.vector.y, msg.vector.z])


def read_output(path: str | Path, topics: TopicNames = DEFAULT_TOPICS,
                progress: ProgressHook | None = None, *, bulk: bool = True,
                max_bad_fraction: float = DEFAULT_MAX_BAD_FRACTION) -> OutputSeries:
    """Read one of our output bags (``write_output``) back into an OutputSeries.

    Odometry arrays incl. (N, 6, 6) covariances; wind (None when the bag has none); biases from the
    three bias topics with standard errors taken from the matching parameter rows (``accel_bias_x``,
    ``gyro_bias_x``, ``pose_roll_bias`` or ``pose_misalignment_x``, ...; 0 when absent) and their full
    covariances from the bias Imu where the bag has it; the wind covariance (TwistWithCovarianceStamped)
    and the geodetic trajectory (NavSatFix) where the bag has them; parameter rows
    and summary from /fse/parameters. Raises BagError when the odometry or parameters are missing.
    ``progress(read, listed)`` as in ``read_flight`` (the /tf topic is not read). ``bulk=False`` reads
    and decodes every message through rosbags (the fallback path; the same arrays). Every topic is
    compared with what the bag lists (``compare_counts``), and what is read is checked: an odometry
    message and a parameters message at least, finite values, a summary that is a mapping
    (``_check_output``); BagError otherwise.
    """
    path = Path(path)
    repairs: list[Repair] = []
    with open_bag(path, repairs) as reader:
        present = {c.topic for c in reader.connections}
        for topic in (topics.odometry, topics.parameters):
            if topic not in present:
                raise BagError(
                    f'Reading {path}: topic {topic} missing; topics present: {topics_present(reader)}; '
                    'is this an output bag of flight_state_estimator?'
                )
        bias_topics = {key: getattr(topics, f'bias_{key}') for key in ('accel', 'gyro', 'attitude')}
        wanted = [(topics.odometry, m.ODOMETRY), (topics.wind, m.VECTOR3_STAMPED),
                  *((topic, m.VECTOR3_STAMPED) for topic in bias_topics.values()),
                  (topics.parameters, m.DIAGNOSTIC_ARRAY),
                  (topics.wind_covariance, m.TWIST_WITH_COVARIANCE_STAMPED), (topics.fix, m.NAV_SAT_FIX),
                  (topics.bias_imu, m.IMU)]
        listed = sum(c.msgcount for topic, msgtype in wanted for c in connections_of(reader, topic, msgtype))
        counter = ReadCounter(listed, progress)
        mcap_summary = bulk_mcap(reader, path, repairs) if bulk else None
        read = read_raw(reader, wanted, counter, mcap_summary)
        counter.finish()
        span = bag_span(reader)
        for (topic, msgtype), (times, _) in zip(wanted, read, strict=True):
            listed_here = sum(c.msgcount for c in connections_of(reader, topic, msgtype))
            compare_counts(path, topic, times, listed_here, span, max_bad_fraction)
        (odometry_raw, wind_raw, *bias_raw, parameter_raw, wind_cov_raw, fix_raw,
         bias_imu_raw) = (payloads for _, payloads in read)
        odometry_decoded = decode_payloads(reader, _ODOMETRY_KIND, m.ODOMETRY, odometry_raw, bulk)
        wind_decoded = (decode_payloads(reader, _WIND_KIND, m.VECTOR3_STAMPED, wind_raw, bulk)
                        if wind_raw else None)
        wind_cov = (decode_payloads(reader, _WIND_COVARIANCE_KIND, m.TWIST_WITH_COVARIANCE_STAMPED,
                                    wind_cov_raw, bulk) if wind_cov_raw else None)
        fix = decode_payloads(reader, _FIX_KIND, m.NAV_SAT_FIX, fix_raw, bulk) if fix_raw else None
        bias_msgs: dict[str, list[Any]] = {
            key: [reader.deserialize(raw, m.VECTOR3_STAMPED) for raw in raws]
            for key, raws in zip(bias_topics, bias_raw, strict=True)
        }
        bias_imu = reader.deserialize(bias_imu_raw[-1], m.IMU) if bias_imu_raw else None
        parameter_msgs = [reader.deserialize(raw, m.DIAGNOSTIC_ARRAY) for raw in parameter_raw]
    odometry_stamps = odometry_decoded.stamps_ns
    odometry = odometry_series(odometry_decoded)
    if not len(odometry.t):
        raise BagError(f'Reading {path}: topic {topics.odometry} has no message: not the output of a '
                       'finished estimate')
    if not parameter_msgs:
        raise BagError(f'Reading {path}: topic {topics.parameters} has no {m.DIAGNOSTIC_ARRAY} message')
    try:
        rows, summary = decode_parameters(parameter_msgs[-1])
    except (ValueError, TypeError) as err:
        raise BagError(f'Reading {path}: topic {topics.parameters}: unparsable value '
                       f'({one_line(err)[:80]})') from err

    wind = None
    if wind_decoded is not None:
        covariance = None
        if wind_cov is not None and np.array_equal(wind_cov.stamps_ns, wind_decoded.stamps_ns):
            covariance = np.ascontiguousarray(wind_cov.fields['twist.covariance'][:, :3, :3])
        wind = WindSeries(t=ns_to_seconds(wind_decoded.stamps_ns), velocity=wind_decoded.fields['vector'],
                          covariance=covariance)
    geodetic = None
    if fix is not None and np.array_equal(fix.stamps_ns, odometry_stamps):
        f = fix.fields
        geodetic = GeodeticSeries(t=ns_to_seconds(fix.stamps_ns), latitude=f['latitude'],
                                  longitude=f['longitude'], altitude=f['altitude'],
                                  position_covariance=np.ascontiguousarray(f['position_covariance']))

    std = {row.name: row.std_error for row in rows}

    def std_of(*names: str) -> np.ndarray:
        return np.array([std.get(name, 0.0) for name in names])

    attitude_names = (
        ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias')
        if any(name in std for name in ('pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias'))
        else ('pose_misalignment_x', 'pose_misalignment_y', 'pose_misalignment_z')
    )
    stamps = [header_stamp_ns(msgs[-1].header) for msgs in bias_msgs.values() if msgs]
    t_bias = (
        float(ns_to_seconds(max(stamps))) if stamps else float(odometry.t[-1]) if len(odometry.t) else 0.0
    )
    biases = BiasEstimate(
        t=t_bias,
        accel=_vector(bias_msgs['accel'][-1]) if bias_msgs['accel'] else np.zeros(3),
        accel_std=std_of('accel_bias_x', 'accel_bias_y', 'accel_bias_z'),
        gyro=_vector(bias_msgs['gyro'][-1]) if bias_msgs['gyro'] else np.zeros(3),
        gyro_std=std_of('gyro_bias_x', 'gyro_bias_y', 'gyro_bias_z'),
        attitude=_vector(bias_msgs['attitude'][-1]) if bias_msgs['attitude'] else np.zeros(3),
        attitude_std=std_of(*attitude_names),
        **_bias_covariances(bias_imu),
    )
    outputs = OutputSeries(odometry=odometry, wind=wind, biases=biases, parameters=rows, summary=summary,
                           geodetic=geodetic)
    _check_output(path, outputs, topics)
    return outputs


def _bias_covariances(msg: Any) -> dict[str, np.ndarray]:
    """accel_cov, gyro_cov, attitude_cov from the bias Imu (``encoding.encode_bias_imu``); none where the
    message is absent or says 'no estimate' (element 0 = -1)."""
    if msg is None:
        return {}
    out = {}
    fields = (('accel', 'linear_acceleration_covariance'), ('gyro', 'angular_velocity_covariance'),
              ('attitude', 'orientation_covariance'))
    for key, field_name in fields:
        cov = np.asarray(getattr(msg, field_name), dtype=np.float64)
        if cov[0] != -1.0:
            out[f'{key}_cov'] = cov.reshape(3, 3)
    return out


#: Types of the summary entries the report and the CLI use (others are passed on unchecked).
_SUMMARY_TYPES: dict[str, type | tuple[type, ...]] = {
    'converged': bool, 'diverged': bool, 'message': str, 'iterations': int, 'cost': (int, float),
    'attitude_model': str, 'measured': dict, 'residuals': dict, 'priors': dict, 'high_correlations': list,
    'repairs': list, 'correlation': dict, 'segments': list, 'weak_parameters': list, 'status': str,
    'fit_quality': dict,
}


def _check_output(path: Path, outputs: OutputSeries, topics: TopicNames) -> None:
    """What an output bag of ours always holds: finite series and parameters, a summary of known types;
    BagError naming the topic, stamp, parameter or key otherwise (a foreign or damaged bag)."""
    o = outputs.odometry
    names = ('position', 'orientation', 'velocity', 'angular_velocity', 'pose_covariance', 'twist_covariance')
    series = [(topics.odometry, name, o.t, getattr(o, name)) for name in names]
    if outputs.wind is not None:
        series.append((topics.wind, 'vector', outputs.wind.t, outputs.wind.velocity))
    for topic, name, t, values in series:
        bad = ~np.isfinite(np.asarray(values, dtype=np.float64).reshape(len(t), -1)).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            raise BagError(f'Reading {path}: topic {topic}: {name} is not finite at stamp {float(t[i]):.6f} '
                           's: not an output bag of flight_state_estimator (it never writes NaN)')
    for row in outputs.parameters:
        for attr in ('value', 'std_error'):
            if not np.isfinite(float(getattr(row, attr))):
                raise BagError(f'Reading {path}: topic {topics.parameters}: parameter {row.name[:60]} has '
                               f'{attr} {getattr(row, attr)}: not an output bag of flight_state_estimator '
                               '(it never writes NaN)')
    for key, kind in _SUMMARY_TYPES.items():
        value = outputs.summary.get(key)
        if value is not None and (not isinstance(value, kind) or (kind is int and isinstance(value, bool))):
            raise BagError(f'Reading {path}: topic {topics.parameters}: summary entry {key!r} is a '
                           f'{type(value).__name__}, not a {getattr(kind, "__name__", "number")}: not an '
                           'output bag of this version of flight_state_estimator')
