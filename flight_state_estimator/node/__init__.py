"""The ROS 2 node `estimator` (executable ``estimator``); with ``replay`` the only importer of rclpy.

- ``parameters``: every schema key declared as a read-only ROS parameter with its descriptor, read back;
- ``estimator_node``: ``EstimatorNode`` (the parameters as settings) and one estimate's latched topics;
- ``live_session``: the rclpy side of live mode (subscriptions, publishers, timers, the ~/estimate
  service); its ROS-free scheduling, buffers and pacing are in ``flight_state_estimator.live``;
- ``ros_logging``: the package's log records forwarded to the node's logger;
- ``main``: the entry point ``main`` (bag mode or live mode).
"""

from .estimator_node import EstimatorNode
from .main import main

__all__ = ['EstimatorNode', 'main']
