"""The arguments of `fse replay` and of the `replay` executable (defined once), and the --ros-args split.

Imported by ``cli`` (to build `fse replay`) and by ``replay`` (its own executable): argparse only, so that
`fse --help` stays fast and neither imports the other.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

__all__ = ['REPLAY_DESCRIPTION', 'REPLAY_HELP', 'add_replay_args', 'replay_parser', 'split_ros_args']

REPLAY_HELP = 'publish bags at their recorded timing, with /clock (needs ROS 2)'
REPLAY_DESCRIPTION = (
    "Publish an output bag's smoothed odometry, wind, biases, parameters (and /tf where tf2_msgs is "
    'installed) at the recorded timing, and /clock for nodes on sim time; with --input also the raw input '
    'topics of a recorded flight, merged in time. Topics recorded as offered transient_local (biases, path, '
    'parameters; without recorded QoS: topics with a single message) are latched; the others reliable, '
    'volatile. Remap with --ros-args -r FROM:=TO.')


def add_replay_args(p: argparse.ArgumentParser) -> None:
    """The replay arguments (bags, rate, loop, start, wait-for, delay, clock) on ``p``."""
    p.add_argument('output', nargs='?', metavar='OUTPUT_BAG', help='output bag of the estimator to replay')
    p.add_argument('--input', metavar='BAG', help='also replay this bag (the raw inputs), merged in time')
    p.add_argument('--rate', type=float, default=1.0, metavar='R',
                   help='playback speed factor (2 = twice as fast; default 1)')
    p.add_argument('--loop', action='store_true', help='start again at the end, until interrupted')
    p.add_argument('--start', type=float, default=0.0, metavar='S',
                   help='skip the first S seconds of the bags (default 0)')
    p.add_argument('--wait-for', action='append', default=[], metavar='TOPIC', dest='wait_for',
                   help='first wait until TOPIC has a subscriber (repeatable), e.g. the node under test')
    p.add_argument('--delay', type=float, default=1.0, metavar='S',
                   help='then wait S seconds before the first message, for discovery to settle (default 1)')
    p.add_argument('--no-clock', dest='clock', action='store_false', help='do not publish /clock')


def replay_parser() -> argparse.ArgumentParser:
    """The parser of the `replay` executable (the same arguments as `fse replay`)."""
    p = argparse.ArgumentParser(prog='replay', description=REPLAY_DESCRIPTION)
    add_replay_args(p)
    return p


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(own arguments, ``--ros-args ...`` and everything after it, for rclpy)."""
    argv = list(argv)
    i = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    return argv[:i], argv[i:]
