"""What a bag says about itself, without reading its messages: the rosbag2 bag information.

A rosbag2 folder keeps it in ``metadata.yaml`` (``rosbag2_bagfile_information``); a single ``.mcap``
file written by rosbag2 (or by this package) keeps the same in its ``rosbag2`` Metadata record
(``serialized_metadata``), found through the Metadata Index records of the file's summary section.
Other Metadata records of an MCAP file (name -> string map) are returned too: a logger may put the
vehicle there. Anything unreadable gives an empty answer, never an error: this is for labels (the
fleet table's vehicle and start time), and the reader says what is wrong with a bag that is.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import yaml

__all__ = ['BagMetadata', 'bag_metadata']

_MAGIC = b'\x89MCAP0\r\n'
_FOOTER, _METADATA, _METADATA_INDEX = 0x02, 0x0C, 0x0D
_FOOTER_BYTES = 1 + 8 + 20 + len(_MAGIC)
_LIMIT = 1 << 24  # bytes of summary section or Metadata record read at most


@dataclass(frozen=True)
class BagMetadata:
    """info: the rosbag2 bag information (``custom_data``, ``starting_time``, ...); records: an MCAP
    file's Metadata records by name (string -> string)."""

    info: dict[str, Any] = field(default_factory=dict)
    records: dict[str, dict[str, str]] = field(default_factory=dict)


def bag_metadata(path: str | Path) -> BagMetadata:
    """The bag information of a rosbag2 folder or an MCAP file (empty when there is none)."""
    path = Path(path)
    try:
        if path.is_dir() and (path / 'metadata.yaml').is_file():
            data = yaml.safe_load((path / 'metadata.yaml').read_text()) or {}
            return BagMetadata(info=data.get('rosbag2_bagfile_information') or {})
        if path.is_file() and path.suffix.lower() == '.mcap':
            with open(path, 'rb') as f:
                records = _mcap_metadata(f)
            text = records.get('rosbag2', {}).get('serialized_metadata', '')
            info = yaml.safe_load(text) if text else {}
            info = info.get('rosbag2_bagfile_information', info) if isinstance(info, dict) else {}
            return BagMetadata(info=info or {}, records=records)
    except (OSError, ValueError, struct.error, yaml.YAMLError, UnicodeDecodeError, AttributeError):
        pass
    return BagMetadata()


def _mcap_metadata(f: BinaryIO) -> dict[str, dict[str, str]]:
    """Every Metadata record of an MCAP file, by name, through its summary's Metadata Index."""
    size = f.seek(0, 2)
    if size < len(_MAGIC) * 2 + _FOOTER_BYTES:
        return {}
    f.seek(size - _FOOTER_BYTES)
    footer = f.read(_FOOTER_BYTES)
    if footer[-len(_MAGIC):] != _MAGIC or footer[0] != _FOOTER:
        return {}
    summary_start = struct.unpack_from('<Q', footer, 9)[0]
    summary_end = size - _FOOTER_BYTES
    if not 0 < summary_start < summary_end or summary_end - summary_start > _LIMIT:
        return {}  # no summary section: finding metadata would mean reading the whole file
    f.seek(summary_start)
    summary = f.read(summary_end - summary_start)
    found = {}
    for opcode, body in _records(summary):
        if opcode == _METADATA_INDEX:
            offset, length = struct.unpack_from('<QQ', body, 0)
            if length <= _LIMIT:
                f.seek(offset)
                for record_opcode, record in _records(f.read(length)):
                    if record_opcode == _METADATA:
                        name, fields = _metadata_record(record)
                        found[name] = fields
    return found


def _records(data: bytes) -> list[tuple[int, bytes]]:
    out, i = [], 0
    while i + 9 <= len(data):
        opcode, length = data[i], struct.unpack_from('<Q', data, i + 1)[0]
        out.append((opcode, data[i + 9:i + 9 + length]))
        i += 9 + length
    return out


def _metadata_record(body: bytes) -> tuple[str, dict[str, str]]:
    """(name, map) of a Metadata record's body: string name, then map<string, string>."""
    name, i = _string(body, 0)
    end = i + 4 + struct.unpack_from('<I', body, i)[0]
    i += 4
    fields = {}
    while i < end:
        key, i = _string(body, i)
        value, i = _string(body, i)
        fields[key] = value
    return name, fields


def _string(data: bytes, i: int) -> tuple[str, int]:
    n = struct.unpack_from('<I', data, i)[0]
    return data[i + 4:i + 4 + n].decode('utf-8'), i + 4 + n
