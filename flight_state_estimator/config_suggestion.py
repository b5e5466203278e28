"""Which shipped config fits a bag (`fse info`'s suggestion), from the ranges of its pose and its sources.

- ``wake_vortex``: pose positions all (near) zero / constant, i.e. not measured, but a valid attitude
  and air data exist (the paper's Learjet wake-vortex probe: theta, phi, psi + air-data u, v, w);
- ``xv5_transition``: positions vary and the pose yaw is constant (a vertical gyro gives no yaw, so
  recorders write yaw 0: the paper's XV-5 case with radar x, y, h + theta, phi);
- ``gnss_ahrs``: positions vary and yaw varies (GNSS + AHRS);
- ``multi_source``: no pose, but radars, altimeters and GNSS on that config's topics.
"""

from __future__ import annotations

from pathlib import Path

from .bagio import messages as m
from .bagio.info import BagInfo, describe_bag, is_output_bag

__all__ = ['POSITION_CONSTANT', 'YAW_CONSTANT', 'suggest_config']

POSITION_CONSTANT = 1e-3  # m: peak-to-peak below this = position not measured (all zero or placeholder)
YAW_CONSTANT = 1e-3  # rad: peak-to-peak of the unwrapped yaw below this = yaw not measured


def suggest_config(path_or_info: str | Path | BagInfo) -> tuple[str | None, str]:
    """(shipped config name or None, one-line reason) for a bag or its BagInfo (rules: module docstring)."""
    info = path_or_info if isinstance(path_or_info, BagInfo) else describe_bag(path_or_info)
    names, pose = info.topic_names, info.pose
    if is_output_bag(info):
        return None, (f'an output bag of flight_state_estimator ({names.odometry}, {names.parameters}), not '
                      'a recorded flight: read it with fse report, fse export or replay')
    multi = {'/radar_a': 'radar', '/radar_b': 'radar', '/baro': 'baro', '/radalt': 'altitude',
             '/gnss': 'navsatfix'}
    if pose is None and multi.items() <= {(c.topic, c.kind) for c in info.sources}:
        return 'multi_source', ('no /pose; radars, altimeters and GNSS on the topics of the shipped '
                                'multi_source config')
    if pose is None:
        return None, (
            f'no {m.POSE_STAMPED} messages on {names.pose}: every shipped config takes the attitude '
            f'from it (remap topics.pose)'
        )
    if not pose.orientation_valid:
        return None, (
            f'{names.pose} orientations are not unit quaternions (position only?): no shipped config '
            'fits; write a config with attitude sigmas 0'
        )
    positions_measured = pose.position_range >= POSITION_CONSTANT
    if not positions_measured:
        if info.air_data_count == 0:
            return None, (
                f'{names.pose} positions are constant (max |p| {pose.position_max_abs:.3g} m) and there '
                f'is no air data on {names.air_data}: nothing measures the translation'
            )
        return 'wake_vortex', (
            f'{names.pose} positions are constant (not measured) while attitude and '
            f'{info.air_data_count} air-data samples on {names.air_data} exist'
        )
    if pose.yaw_range < YAW_CONSTANT and max(pose.roll_range, pose.pitch_range) < YAW_CONSTANT:
        return None, (
            f'{names.pose} positions vary ({pose.position_range:.3g} m) but its orientation is constant '
            '(roll, pitch and yaw): a placeholder, not an attitude measurement; no shipped config fits (fse '
            'info IN --config-skeleton writes one with the attitude not measured)'
        )
    if pose.yaw_range < YAW_CONSTANT:
        return 'xv5_transition', (
            f'{names.pose} positions vary ({pose.position_range:.3g} m) and yaw is constant '
            f'({pose.yaw_range:.2g} rad peak-to-peak): vertical gyro, yaw not measured'
        )
    return 'gnss_ahrs', (
        f'{names.pose} positions vary ({pose.position_range:.3g} m) and yaw varies '
        f'({pose.yaw_range:.3g} rad peak-to-peak): position fixes with a full attitude (AHRS)'
    )
