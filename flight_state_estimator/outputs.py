"""Outputs that cannot touch inputs: every path a run writes is checked, claimed and written as one.

The rules (docs/bad-input.md, "Outputs"), for `fse estimate` (one bag or a fleet), `fse report`,
`fse simulate`, `fse demo` and the node alike:

- ``check_plan``, before any work: every path resolved (``os.path.realpath``: ``-o .``, ``..`` and
  symbolic links name the real place); an output equal to, inside or containing an input (or the truth
  file beside it) or another output of the same run is refused; an existing output is replaced only
  with overwrite, and only when this tool wrote it (``is_ours``: the ``fse`` entry of a bag's
  metadata custom_data, the generator tag of a report page, the Creator of a report PDF, the marker
  file of a report's figure folder, the format of a truth file). A foreign file or folder is never
  deleted.
- ``Claim``: an exclusive ``fcntl.flock`` on ``.<name>.fse-lock`` beside every output, held for the
  whole run, so two runs cannot both write the same output. Temporaries of an output
  (``.<name>.fse-XXXX.partial``) are made only by the holder of its lock, so the ones found when the
  lock is taken were left by a killed run (SIGKILL, power loss): they are removed, and an old output
  they hold half-way through its replacement is put back.
- ``Transaction``: each output is written into its temporary (``stage``) and renamed into place with
  the others by ``commit``, which undoes the renames done when one fails: bag and report are written
  both or neither. Leaving the ``with`` block removes every temporary.
- ``handle_termination``: SIGTERM (and SIGHUP) raise ``Terminated``, a ``KeyboardInterrupt``, so the
  ``finally`` blocks run and remove the temporaries, as they do on Ctrl-C.

Standard library only (``is_ours`` imports yaml and ``bagio.mcap_bulk`` when it looks into a bag).
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import re
import shutil
import signal
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType

from . import __version__
from .errors import BagError, ConfigError

__all__ = ['BAG', 'FIGURES', 'FIGURES_MARKER', 'MARKER_KEY', 'PDF', 'REPORT', 'TABLE', 'TRUTH', 'Claim',
           'Target', 'Terminated', 'Transaction', 'check_plan', 'check_relations', 'handle_termination',
           'is_ours', 'marker_value', 'resolve', 'target', 'terminating', 'write_atomically']

log = logging.getLogger('flight_state_estimator')

#: Target kinds, with the words messages use for them.
BAG, REPORT, PDF, FIGURES, TRUTH, TABLE = 'bag', 'report', 'pdf', 'figures', 'truth', 'table'
_LABELS = {BAG: 'output bag', REPORT: 'report', PDF: 'report PDF', FIGURES: "report's figure folder",
           TRUTH: 'truth file', TABLE: 'table file'}
#: The key of our entry in a bag's metadata custom_data (rosbag2 metadata.yaml, and the .mcap's copy).
MARKER_KEY = 'fse'
#: The file that marks a report's figure folder as ours.
FIGURES_MARKER = '.fse-report'
_GENERATOR = b'<meta name="generator" content="flight_state_estimator'
_PDF_CREATOR = b'/Creator (flight_state_estimator)'
_LOCK_SUFFIX = '.fse-lock'
_ASIDE = '.replaced'  # inside a temporary: the old output while the new one is renamed into place


def marker_value(kind: str) -> str:
    """The value of our custom_data entry in a bag's metadata: what it is and which version wrote it."""
    return f'{kind} bag written by flight_state_estimator {__version__}'


def resolve(path: str | os.PathLike[str]) -> Path:
    """The absolute path with every symbolic link and ``..`` resolved (the target need not exist)."""
    return Path(os.path.realpath(os.path.abspath(os.fspath(path))))


@dataclass(frozen=True)
class Target:
    """One path a run writes: ``kind`` (BAG, REPORT, PDF, FIGURES, TRUTH), ``given`` as the user wrote it
    (for messages) and ``path``, resolved."""

    kind: str
    given: str
    path: Path

    @property
    def label(self) -> str:
        return f'{_LABELS[self.kind]} {self.given}'


def target(kind: str, path: str | os.PathLike[str]) -> Target:
    """A Target of ``kind`` at ``path``; BagError for a path without a name (``/``, ``''``)."""
    given = os.fspath(path)
    resolved = resolve(given) if given else Path('/')
    if not given or resolved == Path(resolved.anchor):
        raise BagError(f'{given!r}: not a path an output can be written to')
    return Target(kind, given, resolved)


# ----------------------------------------------------------------------------------------- checks


def _relation(a: Path, b: Path) -> str | None:
    """How path a stands to path b: 'is', 'is inside', 'contains', or None."""
    if a == b:
        return 'is'
    if b in a.parents:
        return 'is inside'
    if a in b.parents:
        return 'contains'
    return None


def check_plan(inputs: Iterable[str | os.PathLike[str]], targets: Sequence[Target], *,
               overwrite: bool) -> None:
    """Refuse, in one line and before any work, outputs that would touch an input or each other, outputs
    in a folder that does not exist, and existing outputs (without overwrite, or not ours).

    ``inputs``: every path the run reads (bags, truth files). BagError, or ConfigError for two outputs of
    the same run on one path (a contradiction in the arguments).
    """
    check_relations(inputs, targets)
    for t in targets:
        _check_target(t, overwrite)


def check_relations(inputs: Iterable[str | os.PathLike[str]], targets: Sequence[Target]) -> None:
    """The part of ``check_plan`` that needs no file system: no output equal to, inside or containing an
    input or another output."""
    resolved_inputs = [(os.fspath(p), resolve(p)) for p in inputs if os.fspath(p)]
    for t in targets:
        for given, path in resolved_inputs:
            how = _relation(t.path, path)
            if how:
                note = '' if os.path.abspath(given) == str(path) else f' ({path})'
                raise BagError(f'{t.given}: the {_LABELS[t.kind]} {how} the input {given}{note}; writing it '
                               'could destroy the input: choose an output outside it')
    for i, a in enumerate(targets):
        for b in targets[i + 1:]:
            how = _relation(a.path, b.path)
            if how:
                raise ConfigError(f'{a.given}: the {_LABELS[a.kind]} {how} the {b.label} of the same run; '
                                  'give them different paths')


def _check_target(t: Target, overwrite: bool) -> None:
    parent = t.path.parent
    if not parent.is_dir():
        state = 'is not a directory' if parent.exists() else 'does not exist; create it first'
        raise BagError(f'{t.given}: parent directory {parent} {state}')
    if not (t.path.exists() or t.path.is_symlink()):
        return
    if not overwrite:
        raise BagError(f'{t.given}: {_LABELS[t.kind]} exists already; choose another path, or allow '
                       'replacing it with --overwrite (node: -p overwrite:=true)')
    if not is_ours(t):
        raise BagError(f'{t.given}: exists and was not written by flight_state_estimator (no fse marker); '
                       '--overwrite replaces only our own outputs: remove it yourself or choose another path')


def is_ours(t: Target) -> bool:
    """True when the file or folder at ``t.path`` was written by this tool as a ``t.kind`` output."""
    path = t.path
    try:
        if path.is_symlink():
            return False
        if t.kind == BAG:
            return _bag_is_ours(path)
        if t.kind == FIGURES:
            return path.is_dir() and (path / FIGURES_MARKER).is_file()
        if t.kind == TRUTH:
            with zipfile.ZipFile(path) as archive:
                return 'meta.npy' in archive.namelist()
        if t.kind in (REPORT, PDF) and path.is_file():
            with path.open('rb') as fh:
                head = fh.read(4096)
                if head.startswith(b'%PDF'):
                    fh.seek(max(0, path.stat().st_size - 65536))
                    return _PDF_CREATOR in head or _PDF_CREATOR in fh.read()
                return _GENERATOR in head
    except (OSError, zipfile.BadZipFile):
        return False
    return False


def _bag_is_ours(path: Path) -> bool:
    """A rosbag2 folder whose metadata.yaml, or an .mcap file whose rosbag2 metadata, has our entry."""
    if path.is_dir():
        import yaml  # lazy, as below: cli imports this module at start-up (`fse --help` stays fast)

        metadata = path / 'metadata.yaml'
        if not metadata.is_file() or metadata.stat().st_size > 2**20:
            return False
        try:
            info = yaml.safe_load(metadata.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError):
            return False
        return isinstance(info, dict) and MARKER_KEY in (info.get('custom_data') or {})
    if path.suffix == '.mcap' and path.is_file():
        from .bagio.mcap_bulk import read_custom_data  # lazy: numpy and rosbags, only to look into a bag

        return MARKER_KEY in (read_custom_data(path) or {})
    if path.suffix == '.db3' and path.is_file():
        return MARKER_KEY in (_db3_custom_data(path) or {})
    return False


def _db3_custom_data(path: Path) -> dict | None:
    """The custom_data of the rosbag2 metadata a single .db3 file holds (its metadata table), or None."""
    import sqlite3  # lazy: only to look into a .db3 (see _bag_is_ours)

    import yaml

    try:
        with contextlib.closing(sqlite3.connect(f'{path.as_uri()}?mode=ro', uri=True)) as db:
            rows = db.execute('SELECT metadata FROM metadata').fetchall()
        info = yaml.safe_load(rows[-1][0])
        info = info.get('rosbag2_bagfile_information', info)
    except (sqlite3.Error, yaml.YAMLError, IndexError, AttributeError, TypeError):
        return None
    custom = info.get('custom_data') if isinstance(info, dict) else None
    return custom if isinstance(custom, dict) else None


# ------------------------------------------------------------------------------------------ locks


def _lock_path(path: Path) -> Path:
    return path.parent / f'.{path.name}{_LOCK_SUFFIX}'


def _partials(path: Path) -> list[Path]:
    """The temporaries of the output at ``path`` in its folder (``.<name>.fse-XXXX.partial``)."""
    pattern = re.compile(rf'^\.{re.escape(path.name)}\.fse-[a-z0-9_]+\.partial$')
    try:
        return [p for p in path.parent.iterdir() if pattern.match(p.name)]
    except OSError:
        return []


class Claim:
    """Exclusive locks on every target for the lifetime of a run (a context manager; see the module
    docstring). Taking them also removes what a killed run left behind; BagError when another run holds
    one, or the lock cannot be created."""

    def __init__(self, targets: Iterable[Target]) -> None:
        self.targets = sorted({t.path: t for t in targets}.values(), key=lambda t: str(t.path))
        self._held: list[tuple[Path, int]] = []

    def __enter__(self) -> Claim:
        try:
            for t in self.targets:
                self._held.append((_lock_path(t.path), _lock(t)))
            for t in self.targets:
                _remove_leftovers(t)
        except BaseException:
            self.release()
            raise
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.release()

    def release(self) -> None:
        """Give every lock back and remove the lock files (unlinked while still held: see ``_lock``)."""
        while self._held:
            path, fd = self._held.pop()
            try:
                os.unlink(path)
            except OSError:
                pass
            os.close(fd)


def _lock(t: Target) -> int:
    """The fd of ``.<name>.fse-lock``, exclusively locked; retried when a previous holder unlinked the
    file between our open and our lock (then the lock we got is on a file nobody else will open)."""
    path = _lock_path(t.path)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as err:
            raise BagError(f'{t.given}: cannot create the lock file {path}: {err.strerror or err}; is '
                           f'{path.parent} writable?') from err
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.read(fd, 32).decode('ascii', 'replace').strip()
            os.close(fd)
            by = f' by process {holder}' if holder.isdigit() else ''
            raise BagError(f'{t.given}: another run is writing this {_LABELS[t.kind]} (locked{by}); wait for '
                           'it to end or choose another path') from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, f'{os.getpid()}\n'.encode())
            return fd
        os.close(fd)


def _remove_leftovers(t: Target) -> None:
    """Temporaries of ``t`` left by a killed run (we hold its lock, so none is live): put back an old
    output caught half-way through its replacement, then remove them, with a warning."""
    for partial in _partials(t.path):
        aside = partial / _ASIDE
        if aside.exists() and not (t.path.exists() or t.path.is_symlink()):
            os.rename(aside, t.path)
            log.warning('%s: put back the previous output, left in %s by an interrupted run', t.given,
                        partial.name)
        shutil.rmtree(partial, ignore_errors=True)
        log.warning('%s: removed %s, a temporary left by an interrupted run', t.given, partial)


# ------------------------------------------------------------------------------------ transaction


class Transaction:
    """Outputs staged in temporaries beside their targets and renamed into place together.

    ``stage(target)`` returns the path to write (in a fresh ``.<name>.fse-XXXX.partial`` folder);
    ``commit()`` moves every staged output onto its target (an existing one aside first) and, should a
    rename fail, undoes the ones done, so the targets are all new or all as before. Leaving the ``with``
    block removes the temporaries (the old outputs with them). The caller holds the targets' Claim.
    """

    def __init__(self, *, overwrite: bool) -> None:
        self.overwrite = overwrite
        self._staged: list[tuple[Target, Path]] = []

    def __enter__(self) -> Transaction:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def stage(self, t: Target) -> Path:
        """Where to write ``t``'s new content (nothing there yet)."""
        try:
            folder = Path(tempfile.mkdtemp(prefix=f'.{t.path.name}.fse-', suffix='.partial',
                                           dir=t.path.parent))
        except OSError as err:
            raise BagError(f'{t.given}: cannot create a temporary in {t.path.parent}: '
                           f'{err.strerror or err}') from err
        self._staged.append((t, folder))
        return folder / t.path.name

    def commit(self) -> list[Target]:
        """Rename every staged output into place (all or none); returns the targets written."""
        done: list[tuple[Target, Path]] = []
        current = None
        try:
            for current, folder in self._staged:
                staged = folder / current.path.name
                if not (staged.exists() or staged.is_symlink()):
                    continue  # nothing was staged for it
                if current.path.exists() or current.path.is_symlink():
                    if not self.overwrite:
                        raise BagError(f'{current.given}: the {_LABELS[current.kind]} appeared while this '
                                       'run was writing it; nothing was replaced')
                    os.rename(current.path, folder / _ASIDE)
                os.rename(staged, current.path)
                done.append((current, folder))
        except BaseException as err:
            if current is not None and (current, folder) not in done:
                _put_back(current, folder)  # its old output was moved aside, the new one not yet in place
            for t, folder in reversed(done):
                _undo(t, folder)
            if isinstance(err, OSError) and current is not None:
                raise BagError(f'Writing {current.given}: {" ".join(str(err).split())}; nothing was '
                               'replaced') from err
            raise
        return [t for t, _ in done]

    def close(self) -> None:
        """Remove every temporary (and the old outputs moved into them)."""
        while self._staged:
            _, folder = self._staged.pop()
            shutil.rmtree(folder, ignore_errors=True)


def _undo(t: Target, folder: Path) -> None:
    """Put the old output back where a committed new one went (best effort: this runs on a failure)."""
    try:
        os.rename(t.path, folder / '.undone')
    except OSError as err:  # pragma: no cover - a second failure while undoing the first
        log.error('%s: could not undo its replacement (%s)', t.given, err)
        return
    _put_back(t, folder)


def _put_back(t: Target, folder: Path) -> None:
    """The old output moved aside into ``folder`` back onto its path, if it is free."""
    aside = folder / _ASIDE
    if (aside.exists() or aside.is_symlink()) and not (t.path.exists() or t.path.is_symlink()):
        try:
            os.rename(aside, t.path)
        except OSError as err:  # pragma: no cover - a second failure while undoing the first
            log.error('%s: could not put the previous output back (%s); it is in %s', t.given, err, aside)


def write_atomically(t: Target, write: Callable[[Path], None], *, overwrite: bool,
                     inputs: Iterable[str] = ()) -> None:
    """One output on its own: check it, claim it, ``write(staged path)``, commit."""
    check_plan(inputs, [t], overwrite=overwrite)
    with Claim([t]):
        _check_target(t, overwrite)  # again under the lock: another run may have finished meanwhile
        with Transaction(overwrite=overwrite) as tx:
            write(tx.stage(t))
            tx.commit()


# ---------------------------------------------------------------------------------------- signals


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived: unwinds like Ctrl-C, so every temporary is removed on the way out."""

    def __init__(self, signum: int) -> None:
        super().__init__(f'terminated by {signal.Signals(signum).name}')
        self.signum = signum

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _raise_terminated(signum: int, frame: FrameType | None) -> None:
    raise Terminated(signum)


_TERMINATING = (signal.SIGTERM, signal.SIGHUP)


def handle_termination() -> None:
    """Make SIGTERM and SIGHUP raise ``Terminated`` in the main thread (the CLI calls this first)."""
    for signum in _TERMINATING:
        signal.signal(signum, _raise_terminated)


@contextlib.contextmanager
def terminating() -> Iterator[None]:
    """``handle_termination`` for the length of a ``with`` block, the previous handlers restored after it
    (the node: rclpy's own handlers serve the rest of its life)."""
    previous = {signum: signal.getsignal(signum) for signum in _TERMINATING}
    handle_termination()
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
