"""Every sensor into ``frames.base_link``: rotations from the frame ids, lever arms from the TF tree.

An adapter step between reading a bag and the core (like ``geodesy.localize``), using the rigid
transforms the bag carries (/tf_static, and the pairs of /tf that never move; REP-105) and, where a
bag has no tree, the config (``imu.rotation``, ``sources.<name>.lever_arm``):

* the IMU: its header frame's rotation R into base_link turns the body rates and specific force,
  omega_b = R omega_s, f_b = R f_s (an IMU off the body origin would also read the centripetal
  acceleration of the offset; the estimate is then of the IMU's point, and lever arms are taken from
  it), and an Imu orientation q_map_s into q_map_b = q_map_s R^T;
* the air data (velocity encoding) and a magnetometer are rotated alike;
* the position-like sources (GNSS fix, GNSS velocity, trackers, radar reflector, altimeters) get their
  lever arm from the tree, origin of their frame minus the IMU's, in base_link axes, unless the config
  gives one (non-zero ``sources.<name>.lever_arm`` wins, with a warning when the tree disagrees).

A frame that is neither base_link nor in the tree is taken as base_link when the bag has no tree at
all (a warning), and refused when it has one (the tree then misses the sensor: an InputError naming
the frame).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from .core.frames import R_from_quaternion, quaternion_from_R
from .core.options import SOURCE_KINDS, EstimatorOptions
from .core.records import FlightRecord
from .core.transform_tree import TransformTree
from .errors import InputError

__all__ = ['WORLD_FRAMES', 'to_base_link', 'rotation_from_rpy']

log = logging.getLogger('flight_state_estimator')

#: Frame ids that are the world, not the vehicle (a GNSS velocity in ENU, a tracker in map).
WORLD_FRAMES = ('map', 'odom', 'world', 'earth', 'enu', 'ned', 'map_ned', 'odom_ned')
_ROTATED_SOURCES = ('magnetometer', 'imu_orientation')


def rotation_from_rpy(rpy: tuple[float, float, float]) -> np.ndarray:
    """(3, 3) R = Rz(yaw) Ry(pitch) Rx(roll) (ROS roll, pitch, yaw in rad, as tf2's setRPY)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _world(frame: str, world: str) -> bool:
    return frame.lower() in WORLD_FRAMES or frame == world


def to_base_link(
    record: FlightRecord,
    options: EstimatorOptions,
    base_link: str = 'base_link',
    world: str = 'map',
    imu_rotation: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[FlightRecord, EstimatorOptions]:
    """The record with its IMU, air data and magnetometers in base_link, and the options with lever arms
    from the tree (module docstring). Unchanged for a bag whose frames are all base_link (or empty)."""
    tree = TransformTree(record.transforms) if record.transforms else None

    def pose_of(frame: str, what: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(R, t) of a body frame in base_link; None for base_link itself / an empty id / no tree."""
        if frame in ('', base_link) or frame.lstrip('/') == base_link:
            return None
        if tree is None:
            log.warning('%s: frame %s and no TF tree in the bag: taken as %s', what, frame, base_link)
            return None
        found = tree.pose_in(base_link, frame.lstrip('/'))
        if found is None:
            raise InputError(
                f"{what}: frame {frame} is not connected to {base_link} in the bag's /tf_static "
                f'(frames: {", ".join(sorted(tree.frames)) or "none"}); publish its transform or '
                'set frames.base_link'
            )
        return found

    imu = record.imu
    R_imu, t_imu = np.eye(3), np.zeros(3)
    found = pose_of(imu.frame_id, f'IMU ({imu.frame_id})')
    if found is not None:
        R_imu, t_imu = found
    elif any(imu_rotation):
        R_imu = rotation_from_rpy(imu_rotation)
    if not np.allclose(R_imu, np.eye(3)):
        orientation = None if imu.orientation is None else _rotated_quaternions(imu.orientation, R_imu)
        imu = dataclasses.replace(
            imu,
            angular_velocity=imu.angular_velocity @ R_imu.T,
            linear_acceleration=imu.linear_acceleration @ R_imu.T,
            orientation=orientation,
            frame_id=base_link,
        )
        log.info('IMU: rotated from its frame %s into %s', record.imu.frame_id or 'imu.rotation', base_link)
    air = record.air_data
    if air is not None and options.air_data.encoding == 'velocity':
        found = pose_of(air.frame_id, f'air data ({air.frame_id})')
        if found is not None:
            air = dataclasses.replace(air, velocity=air.velocity @ found[0].T, frame_id=base_link)
    sources, source_options = [], {s.name: s for s in options.sources}
    for series in record.sources:
        opts = source_options.get(series.name)
        frame = series.frame_id
        if opts is None or _world(frame, world):
            sources.append(series)
            continue
        if series.kind in _ROTATED_SOURCES:
            found = pose_of(frame, f'source {series.name} ({frame})')
            if found is not None and series.kind == 'magnetometer':
                field = series.data['magnetic_field'] @ found[0].T
                series = dataclasses.replace(series, data={**series.data, 'magnetic_field': field})
            elif found is not None:
                q = _rotated_quaternions(series.data['orientation'], found[0])
                series = dataclasses.replace(series, data={**series.data, 'orientation': q})
        elif SOURCE_KINDS[series.kind].lever_arm and tree is not None:
            found = tree.pose_in(base_link, frame.lstrip('/')) if frame else None
            if found is not None:
                x, y, z = (float(v) for v in np.round(found[1] - t_imu, 9))
                arm = (x, y, z)
                if any(opts.lever_arm) and not np.allclose(opts.lever_arm, arm, atol=1e-3):
                    log.warning(
                        "source %s: sources.%s.lever_arm %s overrides the TF tree's %s (frame %s)",
                        series.name,
                        series.name,
                        list(opts.lever_arm),
                        list(arm),
                        frame,
                    )
                elif not any(opts.lever_arm) and any(arm):
                    source_options[series.name] = dataclasses.replace(opts, lever_arm=arm)
                    log.info(
                        'source %s: lever arm %s m (base_link FLU) from the TF tree (frame %s)',
                        series.name,
                        list(arm),
                        frame,
                    )
        sources.append(series)
    frame_ids = dict(record.frame_ids)  # as recorded, but for the series now rotated into base_link
    for key, rotated in (('imu', imu), ('air_data', air)):
        if rotated is not None and rotated.frame_id == base_link and key in frame_ids:
            frame_ids[key] = base_link
    record = dataclasses.replace(record, imu=imu, air_data=air, sources=tuple(sources), frame_ids=frame_ids)
    options = dataclasses.replace(options, sources=tuple(source_options[s.name] for s in options.sources))
    return record, options


def _rotated_quaternions(q_map_sensor: np.ndarray, R_base_sensor: np.ndarray) -> np.ndarray:
    """q_map_base of q_map_sensor (N, 4) xyzw: R_map_base = R_map_sensor R_base_sensor^T."""
    return quaternion_from_R(R_from_quaternion(q_map_sensor) @ R_base_sensor.T)
