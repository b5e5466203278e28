"""Live mode without ROS: what the node's live session does that touches no rclpy object.

The node (``node.live_session``) subscribes, publishes and runs the timers; everything else is here,
unit-testable without ROS:

- ``buffers``: bounded ring buffers of the input topics and the intake rules per sample;
- ``estimating``: front-door checks, the warm start, one window's estimate, the estimating process;
- ``pacing``: each stamp of the series topics published once, in stamp order, at an even pace;
- ``scheduler``: estimates on request, one at a time on a worker thread, and the status they leave.
"""
