"""Our series -> ROS messages: one encoder per written type, each yielding (stamp ns, CDR payload) in stamp
order, so the bulk numpy CDR codec (``bulk``) can replace it topic by topic.

Quaternions are (x, y, z, w); frames and units are REP-103 (body FLU, world ENU, m, s, rad), exactly as
in ``core.records``. Unknown covariances follow REP-145 (first element -1)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np

from flight_state_estimator.core.records import (
    BiasEstimate,
    GeodeticSeries,
    ImuSeries,
    OdometrySeries,
    ParameterRow,
    PoseSeries,
    SourceSeries,
)
from flight_state_estimator.errors import InputError

from ..params.names import PARAMETERS_STATUS, SUMMARY_STATUS, FrameNames
from .messages import (
    DIAGNOSTIC_ARRAY,
    IMU,
    NAV_PATH,
    NAV_SAT_FIX,
    ODOMETRY,
    POSE_STAMPED,
    SOURCE_WRITE_TYPES,
    TF_MESSAGE,
    TWIST_WITH_COVARIANCE_STAMPED,
    TYPESTORE,
    VECTOR3_STAMPED,
)
from .stamps import NS_PER_SECOND, seconds_to_ns

__all__ = [
    'NAVSAT_COVARIANCE_KNOWN', 'NAVSAT_SERVICE_NONE', 'NAVSAT_STATUS_FIX',
    'encode_bias_imu', 'encode_geodetic', 'encode_imu', 'encode_odometry', 'encode_parameters', 'encode_path',
    'encode_pose', 'encode_source', 'encode_tf', 'encode_twist_covariance', 'encode_vector3',
    'quaternion_from_bias',
]

# Encoders yield (stamp ns, CDR payload) in stamp order. Arrays go through .tolist() once: building
# message objects from Python floats is much faster than from numpy scalars.

_T = TYPESTORE.types
_Time = _T['builtin_interfaces/msg/Time']
_Header = _T['std_msgs/msg/Header']
_Vector3 = _T['geometry_msgs/msg/Vector3']
_Point = _T['geometry_msgs/msg/Point']
_Quaternion = _T['geometry_msgs/msg/Quaternion']
_Pose = _T['geometry_msgs/msg/Pose']
_Twist = _T['geometry_msgs/msg/Twist']
_Transform = _T['geometry_msgs/msg/Transform']
_KeyValue = _T['diagnostic_msgs/msg/KeyValue']
_DiagnosticStatus: Any = _T['diagnostic_msgs/msg/DiagnosticStatus']  # generated: its constants are untyped
_ZERO9 = np.zeros(9)
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)


def _header(ns: int, frame_id: str) -> Any:
    return _Header(stamp=_Time(sec=ns // NS_PER_SECOND, nanosec=ns % NS_PER_SECOND), frame_id=frame_id)


def _serialize(msg: Any, msgtype: str) -> memoryview:
    return TYPESTORE.serialize_cdr(msg, msgtype)


def encode_imu(imu: ImuSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """ImuSeries -> sensor_msgs/Imu; without orientation: zero quaternion, orientation_covariance[0] = -1."""
    Imu = _T[IMU]
    stamps = seconds_to_ns(imu.t, name='imu.t').tolist()
    omega, accel = imu.angular_velocity.tolist(), imu.linear_acceleration.tolist()
    if imu.orientation is not None:
        quats, qcov = imu.orientation.tolist(), _ZERO9
    else:
        quats, qcov = [(0.0, 0.0, 0.0, 0.0)] * len(stamps), _NO_ORIENTATION
    for ns, q, w, a in zip(stamps, quats, omega, accel, strict=True):
        msg = Imu(
            header=_header(ns, frame_id),
            orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=qcov,
            angular_velocity=_Vector3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=_ZERO9,
            linear_acceleration=_Vector3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=_ZERO9,
        )
        yield ns, _serialize(msg, IMU)


def encode_pose(pose: PoseSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """PoseSeries -> geometry_msgs/PoseStamped in frame_id (map)."""
    PoseStamped = _T[POSE_STAMPED]
    stamps = seconds_to_ns(pose.t, name='pose.t').tolist()
    for ns, p, q in zip(stamps, pose.position.tolist(), pose.orientation.tolist(), strict=True):
        msg = PoseStamped(
            header=_header(ns, frame_id),
            pose=_Pose(
                position=_Point(x=p[0], y=p[1], z=p[2]),
                orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        yield ns, _serialize(msg, POSE_STAMPED)


def encode_vector3(
    t: np.ndarray, vectors: np.ndarray, frame_id: str, *, name: str = 't'
) -> Iterator[tuple[int, memoryview]]:
    """(N,) s and (N, 3) -> geometry_msgs/Vector3Stamped in frame_id."""
    Vector3Stamped = _T[VECTOR3_STAMPED]
    stamps = seconds_to_ns(t, name=name).tolist()
    for ns, v in zip(stamps, np.asarray(vectors, dtype=np.float64).reshape(-1, 3).tolist(), strict=True):
        yield (
            ns,
            _serialize(
                Vector3Stamped(header=_header(ns, frame_id), vector=_Vector3(x=v[0], y=v[1], z=v[2])),
                VECTOR3_STAMPED,
            ),
        )


def encode_odometry(odom: OdometrySeries, frames: FrameNames, *,
                    name: str = 'odometry.t') -> Iterator[tuple[int, memoryview]]:
    """OdometrySeries -> nav_msgs/Odometry (frame map, child base_link; covariances row-major 36);
    ``name``: of the stamps, in the message of a stamp out of range."""
    Odometry = _T[ODOMETRY]
    PoseWithCovariance = _T['geometry_msgs/msg/PoseWithCovariance']
    TwistWithCovariance = _T['geometry_msgs/msg/TwistWithCovariance']
    stamps = seconds_to_ns(odom.t, name=name).tolist()
    pose_cov = np.ascontiguousarray(odom.pose_covariance, dtype=np.float64).reshape(-1, 36)
    twist_cov = np.ascontiguousarray(odom.twist_covariance, dtype=np.float64).reshape(-1, 36)
    rows = zip(
        stamps,
        odom.position.tolist(),
        odom.orientation.tolist(),
        odom.velocity.tolist(),
        odom.angular_velocity.tolist(),
        pose_cov,
        twist_cov,
        strict=True,
    )
    for ns, p, q, v, w, pc, tc in rows:
        msg = Odometry(
            header=_header(ns, frames.map),
            child_frame_id=frames.base_link,
            pose=PoseWithCovariance(
                pose=_Pose(
                    position=_Point(x=p[0], y=p[1], z=p[2]),
                    orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
                covariance=pc,
            ),
            twist=TwistWithCovariance(
                twist=_Twist(
                    linear=_Vector3(x=v[0], y=v[1], z=v[2]), angular=_Vector3(x=w[0], y=w[1], z=w[2])
                ),
                covariance=tc,
            ),
        )
        yield ns, _serialize(msg, ODOMETRY)


def encode_tf(odom: OdometrySeries, frames: FrameNames) -> Iterator[tuple[int, memoryview]]:
    """OdometrySeries -> tf2_msgs/TFMessage, one ``frames.tf_frames`` TransformStamped per sample."""
    TFMessage = _T[TF_MESSAGE]
    TransformStamped = _T['geometry_msgs/msg/TransformStamped']
    parent, child = frames.tf_frames
    stamps = seconds_to_ns(odom.t, name='odometry.t').tolist()
    for ns, p, q in zip(stamps, odom.position.tolist(), odom.orientation.tolist(), strict=True):
        transform = TransformStamped(
            header=_header(ns, parent),
            child_frame_id=child,
            transform=_Transform(
                translation=_Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            ),
        )
        yield ns, _serialize(TFMessage(transforms=[transform]), TF_MESSAGE)


def encode_twist_covariance(t: np.ndarray, linear: np.ndarray, covariance: np.ndarray, frame_id: str, *,
                            name: str = 't') -> Iterator[tuple[int, memoryview]]:
    """(N,) s, (N, 3) linear velocity and its (N, 3, 3) covariance -> TwistWithCovarianceStamped.

    angular = 0; the covariance is row-major 6x6 over (linear x, y, z, angular x, y, z) with the
    linear block given and the rest 0 (the angular part carries nothing)."""
    Stamped = _T[TWIST_WITH_COVARIANCE_STAMPED]
    TwistWithCovariance = _T['geometry_msgs/msg/TwistWithCovariance']
    stamps = seconds_to_ns(t, name=name).tolist()
    full = np.zeros((len(stamps), 6, 6))
    full[:, :3, :3] = np.asarray(covariance, dtype=np.float64).reshape(-1, 3, 3)
    for ns, v, c in zip(stamps, np.asarray(linear, dtype=np.float64).reshape(-1, 3).tolist(),
                        full.reshape(-1, 36), strict=True):
        twist = _Twist(linear=_Vector3(x=v[0], y=v[1], z=v[2]), angular=_Vector3(x=0.0, y=0.0, z=0.0))
        msg = Stamped(header=_header(ns, frame_id), twist=TwistWithCovariance(twist=twist, covariance=c))
        yield ns, _serialize(msg, TWIST_WITH_COVARIANCE_STAMPED)


def _covariance_or_absent(cov: np.ndarray, estimated: bool) -> np.ndarray:
    """Row-major 9 of a 3x3 covariance; REP-145's 'no estimate' (element 0 = -1) when not estimated."""
    return np.asarray(cov, dtype=np.float64).reshape(9) if estimated else _NO_ORIENTATION


def quaternion_from_bias(attitude: np.ndarray, model: str) -> tuple[float, float, float, float]:
    """(x, y, z, w) of an attitude bias: ROS roll, pitch, yaw (tf2's setRPY) for the euler model, a
    rotation vector for misalignment."""
    a = np.asarray(attitude, dtype=np.float64)
    if model == 'misalignment':
        angle = float(np.linalg.norm(a))
        axis = a / angle if angle > 0 else np.zeros(3)
        s = math.sin(angle / 2.0)
        return float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), math.cos(angle / 2.0)
    cr, sr = math.cos(a[0] / 2), math.sin(a[0] / 2)
    cp, sp = math.cos(a[1] / 2), math.sin(a[1] / 2)
    cy, sy = math.cos(a[2] / 2), math.sin(a[2] / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def encode_bias_imu(biases: BiasEstimate, frame_id: str,
                    model: str = 'euler') -> Iterator[tuple[int, memoryview]]:
    """The instrument biases as one sensor_msgs/Imu (body FLU), stamped at biases.t, with covariances.

    linear_acceleration = accelerometer bias (m/s^2), angular_velocity = rate-gyro bias (rad/s),
    orientation = the attitude bias as a quaternion (``quaternion_from_bias``); each *_covariance is the
    3x3 covariance of that bias from the estimate (cross terms included), or REP-145's element 0 = -1
    where none of its components was estimated.
    """
    ns = int(seconds_to_ns(biases.t, name='biases.t'))
    estimated = {key: bool(np.any(np.asarray(getattr(biases, f'{key}_std')) > 0))
                 for key in ('accel', 'gyro', 'attitude')}
    q = quaternion_from_bias(biases.attitude, model) if estimated['attitude'] else (0.0, 0.0, 0.0, 1.0)
    a, w = np.asarray(biases.accel, dtype=float), np.asarray(biases.gyro, dtype=float)
    msg = _T[IMU](
        header=_header(ns, frame_id),
        orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
        orientation_covariance=_covariance_or_absent(biases.covariance('attitude'), estimated['attitude']),
        angular_velocity=_Vector3(x=float(w[0]), y=float(w[1]), z=float(w[2])),
        angular_velocity_covariance=_covariance_or_absent(biases.covariance('gyro'), estimated['gyro']),
        linear_acceleration=_Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2])),
        linear_acceleration_covariance=_covariance_or_absent(biases.covariance('accel'), estimated['accel']),
    )
    yield ns, _serialize(msg, IMU)


#: NavSatFix of the smoothed trajectory: status STATUS_FIX, no GNSS service claimed, covariance known.
NAVSAT_STATUS_FIX, NAVSAT_SERVICE_NONE, NAVSAT_COVARIANCE_KNOWN = 0, 0, 3


def encode_geodetic(track: GeodeticSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """GeodeticSeries -> sensor_msgs/NavSatFix (status fix, covariance type known, ENU at the point)."""
    NavSatFix, Status = _T[NAV_SAT_FIX], _T['sensor_msgs/msg/NavSatStatus']
    stamps = seconds_to_ns(track.t, name='geodetic.t').tolist()
    rows = zip(stamps, track.latitude.tolist(), track.longitude.tolist(), track.altitude.tolist(),
               np.asarray(track.position_covariance, dtype=np.float64).reshape(-1, 9), strict=True)
    for ns, lat, lon, alt, cov in rows:
        msg = NavSatFix(header=_header(ns, frame_id),
                        status=Status(status=NAVSAT_STATUS_FIX, service=NAVSAT_SERVICE_NONE),
                        latitude=lat, longitude=lon, altitude=alt, position_covariance=cov,
                        position_covariance_type=NAVSAT_COVARIANCE_KNOWN)
        yield ns, _serialize(msg, NAV_SAT_FIX)


def encode_path(t_stamp: float, odom: OdometrySeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """The whole smoothed trajectory as one nav_msgs/Path (frame map), stamped at ``t_stamp``: one
    PoseStamped per odometry sample, with its own stamp."""
    Path, PoseStamped = _T[NAV_PATH], _T[POSE_STAMPED]
    ns = int(seconds_to_ns(t_stamp, name='path.t'))
    stamps = seconds_to_ns(odom.t, name='odometry.t').tolist()
    poses = [PoseStamped(header=_header(n, frame_id),
                         pose=_Pose(position=_Point(x=p[0], y=p[1], z=p[2]),
                                    orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])))
             for n, p, q in zip(stamps, odom.position.tolist(), odom.orientation.tolist(), strict=True)]
    yield ns, _serialize(Path(header=_header(ns, frame_id), poses=poses), NAV_PATH)


def _json_default(value: object) -> object:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def encode_parameters(
    t: float, rows: Sequence[ParameterRow], summary: Mapping[str, object]
) -> Iterator[tuple[int, memoryview]]:
    """Parameter rows + summary -> one diagnostic_msgs/DiagnosticArray.

    Status ``fse/parameters``: level OK if summary['converged'] else WARN, message summary['message'];
    per row keys ``<name>`` = value, ``<name>.std_error``, ``<name>.unit``, ``<name>.free`` (true/false),
    ``<name>.std_error_cramer_rao``, ``<name>.std_error_coloured`` (Cramer-Rao corrected for coloured
    residuals) and, for simulated flights, ``<name>.true_value``. Floats are
    written as repr (shortest exact round trip). Status ``fse/summary``: every summary item as JSON.
    """
    ns = int(seconds_to_ns(t, name='biases.t'))
    values = []
    for row in rows:
        values += [
            _KeyValue(key=row.name, value=repr(float(row.value))),
            _KeyValue(key=f'{row.name}.std_error', value=repr(float(row.std_error))),
            _KeyValue(key=f'{row.name}.unit', value=str(row.unit)),
            _KeyValue(key=f'{row.name}.free', value='true' if row.free else 'false'),
            _KeyValue(key=f'{row.name}.std_error_cramer_rao', value=repr(float(row.std_error_cramer_rao))),
            _KeyValue(key=f'{row.name}.std_error_coloured', value=repr(float(row.std_error_coloured))),
        ]
        if row.true_value is not None:
            values.append(_KeyValue(key=f'{row.name}.true_value', value=repr(float(row.true_value))))
    level = _DiagnosticStatus.OK if summary.get('converged') else _DiagnosticStatus.WARN
    parameters = _DiagnosticStatus(
        level=level,
        name=PARAMETERS_STATUS,
        message=str(summary.get('message', '')),
        hardware_id='',
        values=values,
    )
    summary_values = []
    for key, value in summary.items():
        try:
            text = json.dumps(value, default=_json_default, allow_nan=False)
        except ValueError as err:
            raise InputError(
                f'outputs.summary[{key!r}] holds a non-finite number ({err}): no NaN is written'
            ) from err
        summary_values.append(_KeyValue(key=str(key), value=text))
    summary_status = _DiagnosticStatus(
        level=level,
        name=SUMMARY_STATUS,
        message='',
        hardware_id='',
        values=summary_values,
    )
    msg = _T[DIAGNOSTIC_ARRAY](header=_header(ns, ''), status=[parameters, summary_status])
    yield ns, _serialize(msg, DIAGNOSTIC_ARRAY)


def encode_source(series: SourceSeries, frame_id: str) -> Iterator[tuple[int, memoryview]]:
    """SourceSeries -> its message type (``SOURCE_WRITE_TYPES``), header frame ``frame_id``.

    Optional data: navsatfix ``status`` (default 0, STATUS_FIX); altitude ``min_range``, ``max_range``
    (default 0 and 10 km); pose kinds ``orientation`` (default identity).
    """
    kind, d = series.kind, series.data
    msgtype = SOURCE_WRITE_TYPES[kind]
    stamps = seconds_to_ns(series.t, name=f'sources.{series.name}.t').tolist()
    n = len(stamps)
    cls = _T[msgtype]

    def column(name: str, default: float) -> list:
        return np.broadcast_to(np.asarray(d.get(name, default), dtype=np.float64), (n,)).tolist()

    if kind in ('pose', 'pose_covariance', 'point'):
        positions = d['position'].tolist()
        quats = d.get('orientation', np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))).tolist()
        covs = d.get('position_covariance', np.zeros((n, 3, 3)))
        for ns, p, q, c in zip(stamps, positions, quats, covs, strict=True):
            header = _header(ns, frame_id)
            point = _Point(x=p[0], y=p[1], z=p[2])
            if kind == 'point':
                msg = cls(header=header, point=point)
            else:
                pose = _Pose(position=point, orientation=_Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
                if kind == 'pose':
                    msg = cls(header=header, pose=pose)
                else:
                    full = np.zeros((6, 6))
                    full[:3, :3] = c
                    msg = cls(header=header, pose=_T['geometry_msgs/msg/PoseWithCovariance'](
                        pose=pose, covariance=full.reshape(36)))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'navsatfix':
        Status = _T['sensor_msgs/msg/NavSatStatus']
        covs = d.get('position_covariance', np.zeros((n, 3, 3))).reshape(n, 9)
        known = column('covariance_known', 0.0)
        rows = zip(stamps, d['latitude'].tolist(), d['longitude'].tolist(), d['altitude'].tolist(),
                   column('status', 0.0), covs, known, strict=True)
        for ns, lat, lon, alt, status, cov, k in rows:
            msg = cls(header=_header(ns, frame_id), status=Status(status=int(status), service=1),
                      latitude=lat, longitude=lon, altitude=alt, position_covariance=np.asarray(cov),
                      position_covariance_type=2 if k else 0)
            yield ns, _serialize(msg, msgtype)
    elif kind == 'radar':
        triples = np.column_stack([d['range'], d['azimuth'], d['elevation']])
        yield from encode_vector3(series.t, triples, frame_id, name=f'sources.{series.name}.t')
    elif kind == 'baro':
        for ns, p in zip(stamps, d['fluid_pressure'].tolist(), strict=True):
            yield ns, _serialize(cls(header=_header(ns, frame_id), fluid_pressure=p, variance=0.0), msgtype)
    elif kind == 'gnss_velocity':
        covs = d.get('velocity_covariance', np.zeros((n, 3, 3)))
        Twist, Vector3 = _T['geometry_msgs/msg/Twist'], _T['geometry_msgs/msg/Vector3']
        TwistCov = _T['geometry_msgs/msg/TwistWithCovariance']
        for ns, v, c in zip(stamps, d['velocity'].tolist(), covs, strict=True):
            full = np.zeros((6, 6))
            full[:3, :3] = c
            twist = Twist(linear=Vector3(x=v[0], y=v[1], z=v[2]), angular=Vector3(x=0.0, y=0.0, z=0.0))
            msg = cls(header=_header(ns, frame_id), twist=TwistCov(twist=twist, covariance=full.reshape(36)))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'magnetometer':
        covs = d.get('magnetic_field_covariance', np.zeros((n, 3, 3))).reshape(n, 9)
        Vector3 = _T['geometry_msgs/msg/Vector3']
        for ns, b, c in zip(stamps, d['magnetic_field'].tolist(), covs, strict=True):
            msg = cls(header=_header(ns, frame_id), magnetic_field=Vector3(x=b[0], y=b[1], z=b[2]),
                      magnetic_field_covariance=np.asarray(c, dtype=np.float64))
            yield ns, _serialize(msg, msgtype)
    elif kind == 'altitude':
        rows = zip(stamps, d['range'].tolist(), column('min_range', 0.0), column('max_range', 1e4),
                   strict=True)
        for ns, r, lo, hi in rows:
            msg = cls(header=_header(ns, frame_id), radiation_type=0, field_of_view=0.5, min_range=lo,
                      max_range=hi, range=r, variance=0.0)
            yield ns, _serialize(msg, msgtype)
    else:
        raise ValueError(f'source {series.name}: type {kind} is not written as a topic of its own')
