"""Open any bag for reading: rosbags' ``AnyReader`` behind one-line errors, and the repairs that make a
damaged bag readable without touching it.

Any bag ``rosbags.highlevel.AnyReader`` opens: a rosbag2 directory (sqlite3 or mcap), a bare ``.mcap`` /
``.db3`` file, or a ROS 1 ``.bag``. Message definitions come from the bag; bags without any use the
ROS 2 Jazzy typestore. What rosbags raises (``ROSBAGS_ERRORS``) becomes a ``BagError`` naming the file.
"""

from __future__ import annotations

import logging
import os
import shutil
import struct
import tempfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Reader1Error
from rosbags.rosbag2 import ReaderError as Reader2Error
from rosbags.serde import SerdeError
from rosbags.typesys import TypesysError

from flight_state_estimator.core.repair import Repair
from flight_state_estimator.errors import BagError

from . import mcap_bulk
from . import messages as m

__all__ = ['ROSBAGS_ERRORS', 'one_line', 'open_bag', 'stored_messages']

_log = logging.getLogger(__name__)


def _storage_errors() -> tuple[type[BaseException], ...]:
    """The error bases of the storage libraries below rosbags (apsw: sqlite3; lz4, zstd: mcap chunks)."""
    found: list[type[BaseException]] = []
    for module, name in (('apsw', 'Error'), ('zstandard', 'ZstdError'), ('lz4.frame', 'LZ4FrameError')):
        try:
            found.append(getattr(__import__(module, fromlist=[name]), name))
        except (ImportError, AttributeError):
            pass
    return tuple(found)


#: What rosbags (and the storage below it) raises for unreadable, foreign or corrupt files.
ROSBAGS_ERRORS: tuple[type[BaseException], ...] = (
    AnyReaderError,
    Reader1Error,
    Reader2Error,
    SerdeError,
    TypesysError,
    OSError,
    EOFError,
    struct.error,
    # what corrupt content raises inside rosbags and its storage libraries:
    OverflowError,
    ValueError,
    IndexError,
    zlib.error,
    *_storage_errors(),
)


def one_line(err: BaseException) -> str:
    return ' '.join(str(err).split()) or type(err).__name__


@contextmanager
def open_bag(path: str | Path, repairs: list[Repair] | None = None) -> Iterator[AnyReader]:
    """Open any bag for reading; rosbags errors become ``BagError('Reading <path>: ...')``.

    Two repairs, each logged and appended to ``repairs``; the input is never modified: a rosbag2
    directory without metadata.yaml (still being recorded, or its recorder was killed) is read from its
    .mcap / .db3 files directly; an .mcap without its footer (truncated, or still being written) is
    read from a copy cut after its last complete record, with a footer added.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(
            f'Reading {path}: no such file or directory; give a rosbag2 directory, an .mcap / .db3 '
            'file or a ROS 1 .bag'
        )
    with tempfile.TemporaryDirectory(prefix='fse-salvage-') as scratch:
        targets = _readable_paths(path, Path(scratch), repairs if repairs is not None else [])
        with _opened(path, targets) as reader:
            yield reader


@contextmanager
def _opened(path: Path, targets: list[Path]) -> Iterator[AnyReader]:
    try:
        reader = AnyReader(targets, default_typestore=m.TYPESTORE)
        reader.open()
    except ROSBAGS_ERRORS + (TypeError,) as err:
        if isinstance(err, TypeError) and not _raised_in_rosbags(err):
            raise  # ours: a bug, not the bag
        mismatch = _type_hash_mismatch(path) if 'hash mismatch' in str(err) else None
        if mismatch:
            raise BagError(f'Reading {path}: {mismatch}') from err
        hint = _corrupt_hint(err) or ' (not a readable rosbag2 directory, .mcap / .db3 file or ROS 1 .bag)'
        raise BagError(f'Reading {path}: {_short(err, path)}{hint}') from err
    try:
        yield reader
    except ROSBAGS_ERRORS + (TypeError,) as err:
        if isinstance(err, TypeError) and not _raised_in_rosbags(err):
            raise  # ours: a bug, not the bag
        raise BagError(f'Reading {path}: {_short(err, path)}{_corrupt_hint(err)} (the bag is corrupt or '
                       'truncated: re-copy it from the recorder)') from err
    finally:
        try:
            reader.close()
        except ROSBAGS_ERRORS:  # pragma: no cover - closing a file we read
            pass


_MCAP_MAGIC = b'\x89MCAP0\r\n'
_MCAP_DATA_END, _MCAP_LAST_OPCODE = 0x0F, 0x10
#: DataEnd (crc 0) + Footer (no summary, crc 0) + magic: what a cut .mcap needs to be read by a scan.
_MCAP_TAIL = (bytes([_MCAP_DATA_END]) + (4).to_bytes(8, 'little') + bytes(4)
              + bytes([0x02]) + (20).to_bytes(8, 'little') + bytes(20) + _MCAP_MAGIC)


def _corrupt_hint(err: BaseException) -> str:
    if 'malformed' in str(err) or type(err).__module__.startswith('apsw'):
        return '; an interrupted sqlite3 recording can often be recovered with `sqlite3 FILE .recover`'
    return ''


def _raised_in_rosbags(err: BaseException) -> bool:
    """The exception comes from rosbags' own code (which raises TypeError on some damaged content, e.g.
    ord() of the empty read past a chunk's end)."""
    trace = err.__traceback__
    while trace is not None and trace.tb_next is not None:
        trace = trace.tb_next
    return trace is not None and f'{os.sep}rosbags{os.sep}' in trace.tb_frame.f_code.co_filename


def _type_hash_mismatch(path: Path) -> str | None:
    """The topic whose type in metadata.yaml does not match the type hash listed with it, in words."""
    try:
        text = (path / 'metadata.yaml').read_text(encoding='utf-8')
        info = yaml.safe_load(text)['rosbag2_bagfile_information']
        listed = [(t['topic_metadata']['name'], t['topic_metadata']['type'],
                   t['topic_metadata'].get('type_description_hash', ''))
                  for t in info['topics_with_message_count']]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        return None
    for topic, msgtype, digest in listed:
        try:
            if not digest or m.TYPESTORE.hash_rihs01(msgtype) == digest:
                continue
        except ROSBAGS_ERRORS + (KeyError,):
            continue
        owner = next((name for name in m.TYPESTORE.fielddefs if _hash_or_none(name) == digest), None)
        what = f'the hash of {owner}' if owner else 'the hash of another type'
        return (f'topic {topic}: metadata.yaml lists its type as {msgtype}, but its type_description_hash is '
                f'{what}: the metadata was edited or damaged; fix the type of {topic} in metadata.yaml')
    return None


def _hash_or_none(msgtype: str) -> str | None:
    try:
        return m.TYPESTORE.hash_rihs01(msgtype)
    except ROSBAGS_ERRORS + (KeyError,):
        return None


def _short(err: BaseException, path: Path) -> str:
    """The library's message in one line, the bag's own folder left out of the file names it gives."""
    text = one_line(err)
    if path.is_dir():
        text = text.replace(f'{path.absolute()}/', '').replace(f'{path}/', '')
    return text[:160]


def _readable_paths(path: Path, scratch: Path, repairs: list[Repair]) -> list[Path]:
    """What to hand to rosbags for ``path`` (see ``open_bag``): itself, or its storage files / copies."""
    files = [path] if path.is_file() else []
    directory_without_metadata = path.is_dir() and not (path / 'metadata.yaml').exists()
    if path.is_dir():
        files = sorted(f for f in [*path.glob('*.mcap'), *path.glob('*.db3')] if f.is_file())
    if not files:
        return [path]  # rosbags says what is missing
    cut = [f for f in files if f.suffix == '.mcap' and _mcap_without_footer(f)]
    for f in files:
        problem = mcap_bulk.structure_problem(f) if f.suffix == '.mcap' and f not in cut else None
        if problem:  # before rosbags, which would read (and allocate) whatever a damaged length says
            raise BagError(f'Reading {path}: {f.name}: {problem}; the file is damaged: re-copy it from the '
                           'recorder')
    if not directory_without_metadata and not cut:
        return [path]
    if directory_without_metadata:
        text = (f'{path}: no metadata.yaml (still being recorded, or its recorder was stopped hard): reading '
                f'{", ".join(f.name for f in files)} directly')
        _log.warning('%s', text)
        repairs.append(Repair('bag', 'no_metadata', len(files), None, text))
    out = []
    for f in files:
        out.append(_salvage_mcap(f, scratch, repairs) if f in cut else f)
    return out


def _mcap_without_footer(path: Path) -> bool:
    with path.open('rb') as fh:
        head = fh.read(8)
        if head != _MCAP_MAGIC or path.stat().st_size < 16:
            return False  # not an mcap at all: rosbags says so
        fh.seek(-8, 2)
        return fh.read(8) != _MCAP_MAGIC


def _salvage_mcap(path: Path, scratch: Path, repairs: list[Repair]) -> Path:
    """A copy of a cut .mcap up to its last complete top-level record, with a footer: readable by a scan."""
    size = path.stat().st_size
    end, chunks = 8, 0
    with path.open('rb') as fh:
        fh.seek(8)
        while True:
            head = fh.read(9)
            if len(head) < 9:
                break
            opcode, length = head[0], int.from_bytes(head[1:], 'little')
            stop = end + 9 + length
            if opcode == 0 or opcode >= _MCAP_LAST_OPCODE or stop > size or opcode == _MCAP_DATA_END:
                break
            chunks += opcode == 0x06
            end = stop
            fh.seek(stop)
        if not chunks:
            raise BagError(f'Reading {path}: the .mcap file ends after {size} bytes without its footer and '
                           'holds no complete chunk of messages (cut before anything was written): nothing '
                           'to recover')
        target = scratch / path.name
        with target.open('wb') as out:
            fh.seek(0)
            shutil.copyfileobj(_limited(fh, end), out)
            out.write(_MCAP_TAIL)
    text = (f'{path}: the .mcap file has no footer (truncated, or still being recorded): read its {chunks} '
            f'complete chunks ({end} of {size} bytes) from a repaired copy; messages after them are lost')
    _log.warning('%s', text)
    repairs.append(Repair('bag', 'mcap_salvaged', chunks, None, text))
    return target


def _limited(fh: Any, count: int) -> Any:
    """A file-like object reading the first ``count`` bytes of ``fh`` (from its current position)."""
    class Limited:
        left = count

        def read(self, n: int = -1) -> bytes:
            n = self.left if n < 0 else min(n, self.left)
            data = fh.read(n)
            self.left -= len(data)
            return data

    return Limited()


def stored_messages(reader: AnyReader, **selection: Any) -> Iterator[tuple[Any, int, bytes | memoryview]]:
    """``reader.messages(**selection)`` without the ones whose stored data is not bytes (a sqlite3 row of
    TEXT, say): those are skipped, so that the topic reads short of what the bag lists and
    ``compare_counts`` counts them (a repair, or an error beyond input.max_bad_fraction)."""
    for connection, ns, raw in reader.messages(**selection):
        if isinstance(raw, (bytes, bytearray, memoryview)):
            yield connection, ns, raw
        else:
            _log.debug('%s: a message at record time %d is stored as %s, not bytes: skipped',
                       connection.topic, ns, type(raw).__name__)
