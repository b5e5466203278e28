"""The names of the interface contract: node, package, topics, frames and diagnostic status names.

Plain names only (no message encoding: that is ``bagio``), so that the parameters, the bag I/O and the
node agree on them without importing each other. Every topic and frame is remappable through the
config keys ``topics.<field>``, ``frames.*`` and ``tf.*`` (docs/frames-and-outputs.md).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    'DEFAULT_FRAMES',
    'DEFAULT_TOPICS',
    'NODE_NAME',
    'ONCE_PER_ESTIMATE',
    'OUTPUT_TYPES',
    'PACKAGE',
    'PARAMETERS_STATUS',
    'SMOOTHED_SUFFIX',
    'SUMMARY_STATUS',
    'FrameNames',
    'TopicNames',
]

NODE_NAME = 'estimator'
PACKAGE = 'flight_state_estimator'

PARAMETERS_STATUS = 'fse/parameters'  # DiagnosticStatus.name of the parameter table
SUMMARY_STATUS = 'fse/summary'  # DiagnosticStatus.name of the estimate summary (JSON values)


@dataclass(frozen=True)
class TopicNames:
    """Topic names of the interface contract (docs/frames-and-outputs.md); every one remappable (config
    ``topics.<field>``)."""

    imu: str = '/imu'
    pose: str = '/pose'
    air_data: str = '/air_data'
    odometry: str = '/fse/odometry'
    wind: str = '/fse/wind'
    bias_accel: str = '/fse/bias/accel'
    bias_gyro: str = '/fse/bias/gyro'
    bias_attitude: str = '/fse/bias/attitude'
    parameters: str = '/fse/parameters'
    tf: str = '/tf'
    wind_covariance: str = '/fse/wind_with_covariance'
    bias_imu: str = '/fse/bias/imu'
    fix: str = '/fse/fix'
    path: str = '/fse/path'


#: Output topics (``TopicNames`` fields) with one message per estimate: latched (transient_local).
ONCE_PER_ESTIMATE = ('bias_accel', 'bias_gyro', 'bias_attitude', 'bias_imu', 'path', 'parameters')
#: The message type of every output topic (``TopicNames`` field -> type name).
OUTPUT_TYPES = {
    'odometry': 'nav_msgs/msg/Odometry', 'tf': 'tf2_msgs/msg/TFMessage',
    'fix': 'sensor_msgs/msg/NavSatFix', 'wind': 'geometry_msgs/msg/Vector3Stamped',
    'wind_covariance': 'geometry_msgs/msg/TwistWithCovarianceStamped',
    'bias_accel': 'geometry_msgs/msg/Vector3Stamped', 'bias_gyro': 'geometry_msgs/msg/Vector3Stamped',
    'bias_attitude': 'geometry_msgs/msg/Vector3Stamped', 'bias_imu': 'sensor_msgs/msg/Imu',
    'path': 'nav_msgs/msg/Path', 'parameters': 'diagnostic_msgs/msg/DiagnosticArray',
}


@dataclass(frozen=True)
class FrameNames:
    """Frame ids of the contract: world ``map`` (local ENU) and body ``base_link`` (FLU).

    tf_parent, tf_child: the frames of the smoothed trajectory's transforms on /tf ('' = map and
    base_link); a child of its own (``base_link_smoothed``) keeps them apart from a recorded tree.
    """

    map: str = 'map'
    base_link: str = 'base_link'
    tf_parent: str = ''
    tf_child: str = ''

    @property
    def tf_frames(self) -> tuple[str, str]:
        """(parent, child) of the /tf transforms."""
        return self.tf_parent or self.map, self.tf_child or self.base_link


#: The defaults, as module constants (frozen, so safe as default arguments).
DEFAULT_TOPICS = TopicNames()
DEFAULT_FRAMES = FrameNames()

#: The automatic tf.child beside a recorded TF tree: frames.base_link + this.
SMOOTHED_SUFFIX = '_smoothed'
