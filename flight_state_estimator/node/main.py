"""``estimator``'s entry point: rclpy set up, the settings from the parameters, bag mode or live mode.

Bag mode (parameter ``input_bag`` set): run the same pipeline as ``fse estimate``, write ``output_bag``
and the flight-test ``report`` (.html or .pdf) if set, publish the results once on the output topics
(latched, ``EstimatorNode.publish_outputs``), then exit 0 after ``linger`` seconds, or keep spinning
until shutdown with ``keep_alive``. Live mode (no ``input_bag``): ``live_session.run_live_mode``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from .. import outputs, params, pipeline
from ..errors import ConfigError, FseError, one_line
from ..outputs import Terminated
from .estimator_node import EstimatorNode
from .live_session import run_live_mode
from .parameters import params_files
from .ros_logging import attach_logging

__all__ = ['main', 'run_bag_mode']


def run_bag_mode(node: EstimatorNode, settings: params.Settings) -> int:
    """Estimate from the bag, publish, then linger or keep alive; returns the exit code."""
    with outputs.terminating():  # SIGTERM while estimating or writing: no temporary is left behind
        result = pipeline.run(settings)
    count = node.publish_outputs(result.outputs, settings, result.frames)
    node.get_logger().info(f'published {count} messages (transient_local) on the output topics')
    code = result.exit_code
    if result.diverged:
        node.get_logger().error(f'{" ".join(result.message.split())} (published: the last good estimate, '
                                'flagged diverged)')
    elif result.status == 'poor_fit':
        node.get_logger().warning(f'{" ".join(result.message.split())} (published, flagged poor_fit)')
    elif not result.converged:
        node.get_logger().warning(f'not converged: {" ".join(result.message.split())}')
    fix = (result.outputs.summary or {}).get('fit_quality', {}).get('fix') if not result.diverged else None
    if fix:
        node.get_logger().warning(f'the first remedy as parameters: {params.set_arguments(fix, ros=True)}')
    node.wait_delivered()
    try:
        if settings.keep_alive:
            rclpy.spin(node)
        else:
            _spin_for(node, settings.linger)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass  # the normal end of keep_alive: the results were published
    return code


def _spin_for(node: Node, seconds: float) -> None:
    end = time.monotonic() + seconds
    while rclpy.ok(context=node.context) and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=min(0.1, max(0.0, end - time.monotonic())))


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run flight_state_estimator estimator``; returns the exit code."""
    try:
        rclpy.init(args=None if args is None else list(args))
    except Exception as err:  # rclpy's RCLError: unparsable --ros-args or params file
        print(f'estimator: error: {" ".join(str(err).split())}', file=sys.stderr)
        return ConfigError.exit_code
    node = None
    code = 0
    try:
        node = EstimatorNode(params_files=params_files(sys.argv if args is None else args))
        attach_logging(node)
        settings = node.settings()
        code = run_bag_mode(node, settings) if settings.input_bag else run_live_mode(node, settings)
    except FseError as err:
        if node is not None:
            node.get_logger().error(one_line(err))
        else:
            print(one_line(err, 'estimator: error: '), file=sys.stderr)
        code = err.exit_code
    except (KeyboardInterrupt, ExternalShutdownException) as err:
        # interrupted before the results were published (live: a second signal); SIGTERM: 143
        code = err.exit_code if isinstance(err, Terminated) else 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
