"""ArduPilot DataFlash logs (.bin binary, .log text) read with pymavlink's DFReader into messages, then
mapped by ``importers.ardupilot``.

Only the message types the mapping uses are collected. A binary log cut short (a power loss while
logging) is read up to its last complete message, as DFReader does; a file DFReader cannot read is a
one-line BagError.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import BagError
from .ardupilot import Messages, flight_from_messages
from .flight import ImportedFlight

__all__ = ['DATAFLASH_MESSAGES', 'read_dataflash', 'read_messages']

#: The message types ``importers.ardupilot`` reads.
DATAFLASH_MESSAGES = (
    'IMU',
    'GPS',
    'GPA',
    'UBX3',
    'BARO',
    'MAG',
    'ARSP',
    'ATT',
    'XKF1',
    'NKF1',
    'EKF1',
    'ORGN',
    'SIM',
    'SIM2',
    'PARM',
    'MSG',
    'VER',
)


def read_messages(path: str | Path) -> tuple[Messages, dict[str, float], str]:
    """(messages: name -> field -> array, instance 0 of multi-instance messages under their name and
    instance i as 'NAME[i]'; parameters; 'ArduCopter V4.6.2 (...)' or '').

    DFReader prints a line per unreadable byte ('bad header ...'); that goes to a buffer here, and a file
    with no message format of its own is not a DataFlash log."""
    path = Path(path)
    try:
        from pymavlink import DFReader
    except ImportError as err:  # pragma: no cover - installed with the package
        raise BagError(f'{path}: reading a DataFlash log needs pymavlink (pip install pymavlink)') from err
    chatter = io.StringIO()
    with contextlib.redirect_stdout(chatter):
        reader = _open(DFReader, path)
        if len(getattr(reader, 'formats', {})) <= 1:  # only DFReader's own FMT definition
            raise BagError(f'{path}: not an ArduPilot DataFlash log (no message formats in it)')
        rows, parameters, autopilot = _collect(reader, path)
    return {name: _columns(items) for name, items in rows.items()}, parameters, autopilot


def _open(DFReader: Any, path: Path) -> Any:
    try:
        if path.suffix.lower() == '.log' and DFReader.DFReader_is_text_log(str(path)):
            return DFReader.DFReader_text(str(path), zero_time_base=True)
        return DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as err:  # noqa: BLE001 - DFReader raises bare exceptions for files it cannot parse
        raise BagError(f'{path}: not a readable ArduPilot DataFlash log ({_one_line(err)})') from err


def _collect(reader: Any, path: Path) -> tuple[dict[str, list[dict]], dict[str, float], str]:
    rows: dict[str, list[dict]] = {}
    parameters: dict[str, float] = {}
    autopilot = ''
    try:
        while True:
            msg = reader.recv_match(type=list(DATAFLASH_MESSAGES))
            if msg is None:
                break
            name = msg.get_type()
            if name == 'PARM':
                parameters[str(msg.Name)] = float(msg.Value)
                continue
            if name in ('MSG', 'VER'):
                text = str(getattr(msg, 'FWS', '') or getattr(msg, 'Message', ''))
                if not autopilot and text.startswith(('Ardu', 'APM:')):
                    autopilot = text
                continue
            d = msg.to_dict()
            instance = d.get('I', d.get('C', 0)) if name not in ('ORGN',) else 0
            rows.setdefault(name if not instance else f'{name}[{int(instance)}]', []).append(d)
    except Exception as err:  # noqa: BLE001 - corrupt content deep in the file
        raise BagError(f'{path}: the DataFlash log is corrupt after {sum(map(len, rows.values()))} messages '
                       f'({_one_line(err)})') from err
    return rows, parameters, autopilot


def _columns(items: list[dict]) -> dict[str, np.ndarray]:
    keys = [k for k, v in items[0].items() if k != 'mavpackettype' and isinstance(v, (int, float))]
    return {k: np.array([float(d.get(k, np.nan)) for d in items], dtype=np.float64) for k in keys}


def _one_line(err: BaseException) -> str:
    return ' '.join(str(err).split()) or type(err).__name__


def read_dataflash(path: str | Path) -> ImportedFlight:
    """An ImportedFlight from an ArduPilot DataFlash log."""
    messages, parameters, autopilot = read_messages(path)
    return flight_from_messages(messages, parameters, source=str(path), autopilot=autopilot)
