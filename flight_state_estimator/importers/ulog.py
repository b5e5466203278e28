"""PX4 ULog files (.ulg) read with pyulog into PX4 topics, then mapped by ``importers.px4``.

Only the topics the mapping uses are parsed (pyulog's message filter), so a long log reads in a
fraction of the time of a full parse. A ULog cut short (a logger stopped by a power loss) is read up
to its last complete message and noted; one pyulog cannot parse at all is a one-line BagError.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import BagError
from .flight import ImportedFlight
from .px4 import Topics, flight_from_topics

__all__ = ['PX4_TOPICS', 'read_topics', 'read_ulog']

#: The uORB topics ``importers.px4`` reads.
PX4_TOPICS = (
    'sensor_combined',
    'sensor_gyro',
    'sensor_accel',
    'vehicle_gps_position',
    'sensor_gps',
    'vehicle_air_data',
    'vehicle_magnetometer',
    'sensor_mag',
    'airspeed_validated',
    'airspeed',
    'estimator_selector_status',
    'estimator_aid_src_ev_pos',
    'estimator_aid_src_ev_hgt',
    'estimator_aid_src_ev_yaw',
    'vehicle_attitude',
    'vehicle_local_position',
    'estimator_sensor_bias',
)


def read_topics(path: str | Path) -> tuple[Topics, dict[str, float], str, list[str]]:
    """(PX4 topics, the initial parameters, 'PX4 <version> (<hardware>)', notes) of a ULog file."""
    path = Path(path)
    try:
        from pyulog import ULog
    except ImportError as err:  # pragma: no cover - installed with the package
        raise BagError(f'{path}: reading a ULog needs pyulog (pip install pyulog)') from err
    try:
        ulog = ULog(str(path), list(PX4_TOPICS))
    except Exception as err:  # noqa: BLE001 - pyulog raises bare exceptions for files it cannot parse
        raise BagError(
            f'{path}: not a readable ULog file ({" ".join(str(err).split()) or type(err).__name__}); '
            "is it a complete .ulg from the autopilot's SD card?"
        ) from err
    if not ulog.data_list:
        size = path.stat().st_size
        raise BagError(f'{path}: the ULog holds no logged data ({size} bytes: cut short, or the logger '
                       'stopped at once); nothing to read')
    topics: dict[str, list[dict[str, np.ndarray]]] = {}
    for d in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
        topics.setdefault(d.name, []).append(dict(d.data))
    info = ulog.msg_info_dict
    version = info.get('ver_sw_branch') or info.get('ver_sw', '')[:8]
    autopilot = f'PX4 {version} ({info.get("ver_hw", "unknown hardware")})'.replace('  ', ' ')
    notes = []
    if ulog.file_corruption:
        notes.append(f'{path.name}: the ULog is corrupt or cut short; read up to its last complete message')
    parameters = {k: float(v) for k, v in ulog.initial_parameters.items() if isinstance(v, (int, float))}
    return topics, parameters, autopilot, notes


def read_ulog(path: str | Path) -> ImportedFlight:
    """An ImportedFlight from a PX4 ULog (``importers.px4`` maps the topics)."""
    topics, parameters, autopilot, notes = read_topics(path)
    flight = flight_from_topics(topics, parameters, source=str(path), log_format='ulog', autopilot=autopilot)
    flight.notes[:0] = notes
    return flight
