"""References in a bag: the autopilot's own estimate (written by `fse import`, read back by `fse estimate`
/ `fse info`) and the references of other stacks' bags (MAVROS). The log's config values: ``log_config``.

* ``/reference/odometry`` nav_msgs/Odometry, frame map, child base_link: orientation (FLU -> ENU),
  position (ENU) and the velocity in body FLU, as /fse/odometry has them. What the reference does not
  give is zero with the first element of its covariance block -1 (as REP-145 marks an Imu without
  orientation): a reference without position has pose.covariance[0] = -1, without velocity
  twist.covariance[0] = -1.
* ``/reference/bias/accel``, ``/reference/bias/gyro`` geometry_msgs/Vector3Stamped, base_link FLU.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flight_state_estimator.core.frames import R_from_quaternion
from flight_state_estimator.core.records import OdometrySeries, ReferenceSeries
from flight_state_estimator.params.names import FrameNames

from . import messages as m
from .decoding import decode_imu, decode_odometry
from .encoding import encode_odometry, encode_vector3
from .opening import open_bag
from .stamps import ns_to_seconds

__all__ = [
    'ODOMETRY_TOPIC',
    'encode_reference_odometry',
    'read_references',
    'reference_streams',
    'references_of',
]

ODOMETRY_TOPIC = '/reference/odometry'
ACCEL_BIAS_TOPIC = '/reference/bias/accel'
GYRO_BIAS_TOPIC = '/reference/bias/gyro'
MAVROS_ATTITUDE = '/mavros/imu/data'
_T = m.TYPESTORE.types


def encode_reference_odometry(ref: ReferenceSeries, frames: FrameNames) -> Iterator[tuple[int, memoryview]]:
    """A reference 'odometry' series as nav_msgs/Odometry (module docstring)."""
    n = ref.t.size
    d = ref.data
    q = np.asarray(d['orientation'], dtype=np.float64)
    p = np.asarray(d.get('position', np.zeros((n, 3))), dtype=np.float64)
    v_enu = np.asarray(d.get('velocity', np.zeros((n, 3))), dtype=np.float64)
    v_body = np.einsum('mji,mj->mi', R_from_quaternion(q), v_enu)  # ENU -> body FLU: R^T v
    pose_cov = np.zeros((n, 6, 6))
    pose_cov[:, 0, 0] = 0.0 if 'position' in d else -1.0  # -1: not estimated (REP-145 style)
    twist_cov = np.zeros((n, 6, 6))
    twist_cov[:, 0, 0] = 0.0 if 'velocity' in d else -1.0
    odometry = OdometrySeries(t=ref.t, position=p, orientation=q, velocity=v_body,
                              angular_velocity=np.zeros((n, 3)), pose_covariance=pose_cov,
                              twist_covariance=twist_cov)
    return encode_odometry(odometry, frames, name=f'references.{ref.name}.t')


def reference_streams(
    references: Sequence[ReferenceSeries], frames: FrameNames
) -> list[tuple[str, str, Iterator[tuple[int, memoryview]]]]:
    """(topic, type, messages) of every reference (odometry; sensor_bias as two Vector3Stamped topics).
    A simulator's truth goes on its own topic as odometry too."""
    out = []
    for ref in references:
        if 'orientation' in ref.data:
            out.append((ref.topic, m.ODOMETRY, encode_reference_odometry(ref, frames)))
        if 'accel_bias' in ref.data:
            out.append(
                (
                    ACCEL_BIAS_TOPIC,
                    m.VECTOR3_STAMPED,
                    encode_vector3(ref.t, ref.data['accel_bias'], frames.base_link, name='reference.t'),
                )
            )
            out.append(
                (
                    GYRO_BIAS_TOPIC,
                    m.VECTOR3_STAMPED,
                    encode_vector3(ref.t, ref.data['gyro_bias'], frames.base_link, name='reference.t'),
                )
            )
    return out


def read_references(path: str | Path) -> tuple[ReferenceSeries, ...]:
    """The references a bag carries: /reference/odometry (and any /reference/* Odometry) as written by
    `fse import`, else MAVROS's /mavros/imu/data orientation (the autopilot's attitude)."""
    with open_bag(path) as reader:
        return references_of(reader)


def references_of(reader: Any) -> tuple[ReferenceSeries, ...]:
    """``read_references`` of an open bag (``opening.open_bag``)."""
    out = []
    odometry = [c for c in reader.connections
                if c.topic.startswith('/reference/') and c.msgtype == m.ODOMETRY]
    mavros = [c for c in reader.connections if c.topic == MAVROS_ATTITUDE and c.msgtype == m.IMU]
    wanted = odometry or mavros
    msgs: dict[str, list] = {}
    for c, _, raw in reader.messages(connections=wanted) if wanted else ():  # () would read everything
        msgs.setdefault(c.topic, []).append(reader.deserialize(raw, c.msgtype))
    for topic, items in msgs.items():
        if topic == MAVROS_ATTITUDE:
            d = decode_imu(items)
            if 'orientation' in d.fields:
                out.append(
                    ReferenceSeries(
                        'odometry',
                        topic,
                        ns_to_seconds(d.stamps_ns),
                        {'orientation': d.fields['orientation']},
                        'MAVROS /mavros/imu/data',
                    )
                )
            continue
        d = decode_odometry(items)
        q = d.fields['pose.pose.orientation']
        data = {'orientation': q}
        if items and float(items[0].pose.covariance[0]) != -1.0:
            data['position'] = d.fields['pose.pose.position']
        if items and float(items[0].twist.covariance[0]) != -1.0:
            data['velocity'] = np.einsum('mij,mj->mi', R_from_quaternion(q), d.fields['twist.twist.linear'])
        name = 'odometry' if topic == ODOMETRY_TOPIC else topic.rsplit('/', 1)[-1]
        out.append(ReferenceSeries(name, topic, ns_to_seconds(d.stamps_ns), data, topic))
    return tuple(out)
