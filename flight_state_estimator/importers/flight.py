"""What every autopilot log is read into: ``ImportedFlight``, on the topics of ``TOPICS``.

Shared by the format modules (``px4``, ``ardupilot`` and their readers) and the package's dispatch
(``importers``): it imports neither, so the format modules never import their own package.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..bagio.log_config import ConfigValue
from ..core.records import FlightRecord

__all__ = ['TOPICS', 'ImportedFlight']

#: Source name -> topic of an imported flight (see the module docstring).
TOPICS = {
    'imu': '/imu',
    'gnss': '/gnss/fix',
    'gnss_velocity': '/gnss/velocity',
    'baro': '/baro',
    'mag': '/mag',
    'air_data': '/air_data',
    'pose': '/pose',
    'reference_odometry': '/reference/odometry',
    'reference_accel_bias': '/reference/bias/accel',
    'reference_gyro_bias': '/reference/bias/gyro',
    'autopilot_parameters': '/autopilot/parameters',
}


@dataclass
class ImportedFlight:
    """An autopilot log read into the contract.

    record: the flight (sources named as ``TOPICS``; references: the autopilot's estimate);
    autopilot: e.g. 'PX4 v1.16.0 (CUAV_7_NANO)'; parameters: the log's parameters (name -> value);
    config: the config values they give; notes: what a user must know (one line each: a GNSS without a
    fix, a source replaced by another, ...); gnss_status: 'fixed', 'no_fix' or 'absent'.
    """

    record: FlightRecord
    log_format: str
    autopilot: str = ''
    parameters: dict[str, float] = field(default_factory=dict)
    config: list[ConfigValue] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    gnss_status: str = 'absent'

    def source_named(self, name: str) -> Any:
        return self.record.source_named(name)
