"""Bag I/O adapter: the only part of flight_state_estimator that imports ``rosbags``.

Recorded flights in (rosbag2 sqlite3 / mcap, ROS 1 .bag) -> ``core.records`` arrays -> output bags out,
on the topics, frames and types of the interface contract (docs/frames-and-outputs.md). Errors are one-line
``BagError`` / ``InputError`` naming file, topic, stamp and field.
"""

from __future__ import annotations

from .checks import check_series
from .info import (
    BagInfo,
    PoseSummary,
    SourceCandidate,
    TopicSummary,
    choose_imu_topic,
    describe_bag,
    format_bag_info,
    format_sources,
)
from .raw import BagTopics, RawMessage, bag_topics, has_tf_tree, raw_messages
from .reader import read_flight, read_output
from .writer import bag_layout, latched_topics, output_streams, write_input_bag, write_output

__all__ = [
    'BagInfo',
    'BagTopics',
    'PoseSummary',
    'RawMessage',
    'SourceCandidate',
    'TopicSummary',
    'bag_layout',
    'bag_topics',
    'check_series',
    'choose_imu_topic',
    'describe_bag',
    'format_bag_info',
    'format_sources',
    'has_tf_tree',
    'latched_topics',
    'output_streams',
    'raw_messages',
    'read_flight',
    'read_output',
    'write_input_bag',
    'write_output',
]
