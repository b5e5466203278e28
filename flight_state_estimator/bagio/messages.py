"""The ROS message types of the interface: their names, the ROS 2 Jazzy typestore that defines them, and
the type each additional source kind is written as.

The message conversions are beside it: ``decoding`` (messages -> arrays), ``encoding`` (arrays ->
messages), ``cdr`` (single payloads without deserializing), ``bulk`` (whole topics with numpy), with
``stamps`` (ns <-> s) and ``checks`` (the input rules). The topic and frame names of the contract
(``TopicNames``, ``FrameNames``, the output types) are in the block below.
"""

from __future__ import annotations

from dataclasses import dataclass

from rosbags.typesys import Stores, get_typestore

__all__ = [
    'DIAGNOSTIC_ARRAY',
    'FLUID_PRESSURE',
    'IMU',
    'MAGNETIC_FIELD',
    'NAV_SAT_FIX',
    'NAV_PATH',
    'ODOMETRY',
    'POINT_STAMPED',
    'POSE_WITH_COVARIANCE_STAMPED',
    'RANGE',
    'POSE_STAMPED',
    'SOURCE_WRITE_TYPES',
    'TF_MESSAGE',
    'TWIST_STAMPED',
    'TWIST_WITH_COVARIANCE_STAMPED',
    'TYPESTORE',
    'VECTOR3_STAMPED',
    'FrameNames',
    'TopicNames',
]

#: The ROS 2 Jazzy message definitions; used to write, and to read bags that carry no definitions.
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)

IMU = 'sensor_msgs/msg/Imu'
POSE_STAMPED = 'geometry_msgs/msg/PoseStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
POSE_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/PoseWithCovarianceStamped'
POINT_STAMPED = 'geometry_msgs/msg/PointStamped'
NAV_SAT_FIX = 'sensor_msgs/msg/NavSatFix'
FLUID_PRESSURE = 'sensor_msgs/msg/FluidPressure'
RANGE = 'sensor_msgs/msg/Range'
TWIST_WITH_COVARIANCE_STAMPED = 'geometry_msgs/msg/TwistWithCovarianceStamped'
TWIST_STAMPED = 'geometry_msgs/msg/TwistStamped'
MAGNETIC_FIELD = 'sensor_msgs/msg/MagneticField'
ODOMETRY = 'nav_msgs/msg/Odometry'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
NAV_PATH = 'nav_msgs/msg/Path'

PARAMETERS_STATUS = 'fse/parameters'  # DiagnosticStatus.name of the parameter table
SUMMARY_STATUS = 'fse/summary'  # DiagnosticStatus.name of the estimate summary (JSON values)

_NS = 1_000_000_000
_INT32_MAX = 2**31 - 1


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


#: The message type each additional source type is written as (radar: Vector3Stamped; docs/configuration.md).
SOURCE_WRITE_TYPES = {
    'pose': POSE_STAMPED, 'pose_covariance': POSE_WITH_COVARIANCE_STAMPED, 'point': POINT_STAMPED,
    'navsatfix': NAV_SAT_FIX, 'radar': VECTOR3_STAMPED, 'baro': FLUID_PRESSURE, 'altitude': RANGE,
    'gnss_velocity': TWIST_WITH_COVARIANCE_STAMPED, 'magnetometer': MAGNETIC_FIELD,
}
