"""Who a flight is: the digest of its input, the digest of the settings, what the log says of itself.

Runs on the worker that estimates the flight (the client never reads a flight). An input is a local
or shared path, or an fsspec URL (``s3://``, ``gs://``, ``https://``, ``file://``...; the protocol's
fsspec package must be installed on the workers): a URL is copied into the flight's staging folder
while it is hashed, because the bag and log readers take local files only.

Digest of an input: for a file, the sha256 of its bytes (what ``sha256sum`` prints); for a folder
(a rosbag2 bag), the sha256 over its files in sorted order of their relative POSIX paths, each fed as
``path NUL size NUL bytes``. Settings digest: the sha256 of the validated configuration as sorted
JSON, without the keys that name files or steer the node (``IO_KEYS``, ``live.*``), so that moving
the logs or the outputs does not change it.

Standard library at import time (fsspec, optional, and pyulog are imported when an input needs them).
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from ..bagio.metadata import bag_metadata
from ..errors import BagError

__all__ = ['IO_KEYS', 'LogFacts', 'fetch_input', 'input_digest', 'is_url', 'log_facts', 'settings_digest',
           'utc_from_stamp']

#: Configuration keys that name files or steer the node, left out of the settings digest.
IO_KEYS = frozenset({'input_bag', 'output_bag', 'output_storage', 'overwrite', 'report', 'keep_alive',
                     'linger'})
#: custom_data keys of a rosbag2 bag's metadata.yaml that name the vehicle, in order of preference.
VEHICLE_KEYS = ('vehicle', 'vehicle_id', 'vehicle_name', 'robot_name', 'aircraft', 'tail_number')
_CHUNK = 1 << 20
# Header stamps between 2001 and 2096 are taken as UTC (epoch) seconds; smaller ones count from boot.
_EPOCH_RANGE = (1.0e9, 4.0e9)


@dataclass(frozen=True)
class LogFacts:
    """What an input says about itself: vehicle name, UTC start (None where it does not say)."""

    vehicle: str | None = None
    start_time: datetime.datetime | None = None


def is_url(name: str) -> bool:
    """An fsspec URL (``protocol://...``) rather than a path."""
    return '://' in name


def settings_digest(values: Mapping[str, Any]) -> str:
    """sha256 (hex) of the validated configuration, without the file and node keys (``IO_KEYS``)."""
    kept = {k: v for k, v in values.items() if k not in IO_KEYS and not k.startswith('live.')}
    text = json.dumps(kept, sort_keys=True, default=str, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()


def input_digest(path: str | Path) -> tuple[str, int]:
    """(sha256 hex, total bytes) of a local file or folder; BagError when it cannot be read."""
    path = Path(path)
    digest, total = hashlib.sha256(), 0
    try:
        if path.is_dir():
            for member in sorted(_files(path), key=lambda p: p.relative_to(path).as_posix()):
                size = member.stat().st_size
                digest.update(f'{member.relative_to(path).as_posix()}\0{size}\0'.encode())
                with open(member, 'rb') as f:
                    total += _feed(f, digest)
        else:
            with open(path, 'rb') as f:
                total = _feed(f, digest)
    except OSError as err:
        raise BagError(f'{path}: cannot read the input: {err.strerror or err}') from err
    return digest.hexdigest(), total


def fetch_input(name: str, staging: Path) -> tuple[Path, str, int]:
    """(local path, sha256, bytes) of an input: a path as it is, a URL copied into ``staging``/input.

    The copy is hashed as it streams, so a URL is read once. BagError names the input when it cannot
    be reached (missing, no fsspec driver for its protocol, network).
    """
    if not is_url(name):
        digest, size = input_digest(name)
        return Path(name), digest, size
    try:
        import fsspec  # optional (the fleet extra): only URL inputs need it
        fs, root = fsspec.core.url_to_fs(name)
        if not fs.exists(root):
            raise BagError(f'{name}: no such bag or log at that URL')
        members = [(root, '')] if not fs.isdir(root) else [
            (m, m[len(root.rstrip('/')) + 1:]) for m in sorted(fs.find(root))]
    except (ImportError, ValueError, OSError) as err:
        raise BagError(f'{name}: cannot open the URL ({type(err).__name__}: {_one_line(err)}); install the '
                       'fsspec driver of its protocol on every worker (e.g. s3fs, gcsfs)') from err
    if not members:
        raise BagError(f'{name}: the URL names an empty folder')
    local = staging / 'input' / _url_name(name)
    hasher, total = hashlib.sha256(), 0
    try:
        for remote, relative in members:
            target = local / relative if relative else local
            target.parent.mkdir(parents=True, exist_ok=True)
            with fs.open(remote, 'rb') as source, open(target, 'wb') as out:
                if relative:
                    hasher.update(f'{relative}\0{fs.size(remote)}\0'.encode())
                total += _feed(source, hasher, out)
    except OSError as err:
        raise BagError(f'{name}: cannot copy the input from its URL: {_one_line(err)}') from err
    return local, hasher.hexdigest(), total


def log_facts(path: Path) -> LogFacts:
    """The vehicle and UTC start a log or bag states about itself (metadata only, cheap).

    A bag (rosbag2 folder, or an .mcap file and its ``rosbag2`` Metadata record): ``custom_data``
    (``VEHICLE_KEYS``), or an MCAP Metadata record holding one of those keys, and ``starting_time``;
    a PX4 ULog (with pyulog installed): ``ver_hw`` and ``sys_uuid`` of the flight controller, the UTC
    time of the first GNSS fix. Anything unreadable is left None: the estimate will say what is wrong.
    """
    try:
        if path.suffix.lower() == '.ulg':
            return _ulog_facts(path)
        return _bag_facts(path)
    except Exception:  # metadata is a nicety: a damaged header must not cost the flight its row
        return LogFacts()


def utc_from_stamp(seconds: float | None) -> datetime.datetime | None:
    """A header stamp (s) as a UTC time when it is an epoch time (2001-2096), else None (boot time)."""
    if seconds is None or not _EPOCH_RANGE[0] < seconds < _EPOCH_RANGE[1]:
        return None
    return datetime.datetime.fromtimestamp(seconds, tz=datetime.timezone.utc)


def _bag_facts(path: Path) -> LogFacts:
    meta = bag_metadata(path)
    labelled = [meta.info.get('custom_data') or {}, *meta.records.values()]
    vehicle = next((str(d[k]) for d in labelled if isinstance(d, dict) for k in VEHICLE_KEYS if d.get(k)),
                   None)
    ns = (meta.info.get('starting_time') or {}).get('nanoseconds_since_epoch')
    start = utc_from_stamp(ns / 1e9) if isinstance(ns, int) else None
    return LogFacts(vehicle, start)


def _ulog_facts(path: Path) -> LogFacts:
    try:
        from pyulog import ULog  # numpy-heavy, for ULog inputs only; a worker without it still digests
    except ImportError:
        return LogFacts()
    header = ULog(str(path), [], parse_header_only=True)
    info = header.msg_info_dict
    parts = [str(info[k]) for k in ('ver_hw', 'sys_uuid') if info.get(k)]
    vehicle = ':'.join(parts) or None
    start = None
    gnss = ULog(str(path), ['vehicle_gps_position', 'sensor_gps'])
    for data in gnss.data_list:
        utc, stamp = data.data.get('time_utc_usec'), data.data.get('timestamp')
        if utc is None or stamp is None or not (utc > 0).any():
            continue
        i = int((utc > 0).argmax())  # the first fix with a UTC time, carried back to the log's start
        seconds = (int(utc[i]) - (int(stamp[i]) - int(gnss.start_timestamp))) / 1e6
        start = utc_from_stamp(seconds)
        break
    return LogFacts(vehicle, start)


def _files(folder: Path) -> list[Path]:
    return [Path(root) / name for root, _, names in os.walk(folder) for name in names]


def _feed(source: BinaryIO, digest: Any, copy: BinaryIO | None = None) -> int:
    total = 0
    while chunk := source.read(_CHUNK):
        digest.update(chunk)
        total += len(chunk)
        if copy is not None:
            copy.write(chunk)
    return total


def _url_name(url: str) -> str:
    """The last part of a URL path, the name the readers see (``s3://b/logs/a.mcap`` -> ``a.mcap``)."""
    return url.rstrip('/').rsplit('/', 1)[-1].split('?', 1)[0] or 'input'


def _one_line(message: object) -> str:
    return ' '.join(str(message).split())
