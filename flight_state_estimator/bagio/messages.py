"""The ROS message types of the interface: their names, the ROS 2 Jazzy typestore that defines them, and
the type each additional source kind is written as.

The message conversions are beside it: ``decoding`` (messages -> arrays), ``encoding`` (arrays ->
messages), ``cdr`` (single payloads without deserializing), ``bulk`` (whole topics with numpy), with
``stamps`` (ns <-> s) and ``checks`` (the input rules). The topic and frame names of the contract
(``TopicNames``, ``FrameNames``, the output types) are plain names: ``params.names``.
"""

from __future__ import annotations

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



#: The message type each additional source type is written as (radar: Vector3Stamped; docs/configuration.md).
SOURCE_WRITE_TYPES = {
    'pose': POSE_STAMPED, 'pose_covariance': POSE_WITH_COVARIANCE_STAMPED, 'point': POINT_STAMPED,
    'navsatfix': NAV_SAT_FIX, 'radar': VECTOR3_STAMPED, 'baro': FLUID_PRESSURE, 'altitude': RANGE,
    'gnss_velocity': TWIST_WITH_COVARIANCE_STAMPED, 'magnetometer': MAGNETIC_FIELD,
}
