"""Progress of long work on the command line: a bar on a terminal, plain log lines otherwise.

The work (bag reading, the estimator's iterations, the report's figures) calls
``task.update(done, total, note)`` on a task from ``Progress.task(label, unit)``. The mode is chosen
once per command (``Progress.for_stream``):

* ``bar``: the stream is a terminal. One line redrawn in place (carriage return, at most ten times a
  second). ``LogHandler`` writes log lines above the bar and leaves out the records the bar already
  shows: those carrying the attribute ``PROGRESS_RECORD`` (the estimator's per-iteration lines).
* ``lines``: a file or a pipe (CI logs). INFO log lines: one every ``interval`` seconds while a task
  lasts (none for short work) and one when it ends. A task made with ``plain=False`` stays silent
  here, because its source logs its own lines (the estimator logs every iteration).
* ``off``: no bar and no intermediate lines (``--quiet``, the node): only a task's closing line, at
  INFO, which ``--quiet`` hides with every other INFO line.

Standard library only: `fse --help` must stay fast.
"""

from __future__ import annotations

import logging
import shutil
import sys
import time
from typing import TextIO

__all__ = ['MODES', 'PROGRESS_RECORD', 'LogHandler', 'Progress', 'Task']

#: LogRecord attribute of progress lines; the same name as ``core.estimator.PROGRESS_RECORD``.
PROGRESS_RECORD = 'fse_progress'
MODES = ('bar', 'lines', 'off')
_REDRAW = 0.1  # s between two redraws of the bar
_BAR_WIDTH = 20  # characters of the bar itself
_ERASE = '\r\x1b[K'  # back to column 0, erase to the end of the line

_log = logging.getLogger('flight_state_estimator')


class Task:
    """One piece of work being shown; the base class shows nothing but the closing line (INFO)."""

    def __init__(self, label: str, unit: str, plain: bool = True) -> None:
        self.label, self.unit, self.plain = label, unit, plain
        self.done, self.total = 0, 0
        self.started = time.monotonic()

    def update(self, done: int, total: int, note: str = '') -> None:
        """``done`` of ``total`` units are finished; ``note`` says more (e.g. the current cost)."""
        self.done, self.total = done, total

    def close(self, note: str | None = None) -> None:
        """The work is finished: log ``note`` (default for plain tasks: the count and the time)."""
        if note is None and self.plain:
            note = f'{self.done} {self.unit} in {time.monotonic() - self.started:.2f} s'
        if note:
            _log.info('%s: %s', self.label, note)


class _LineTask(Task):
    """Plain INFO lines, one every ``interval`` seconds while the work lasts (short work: none)."""

    def __init__(self, label: str, unit: str, plain: bool, interval: float) -> None:
        super().__init__(label, unit, plain)
        self.interval = interval
        self._last = self.started

    def update(self, done: int, total: int, note: str = '') -> None:
        super().update(done, total, note)
        now = time.monotonic()
        if self.plain and now - self._last >= self.interval and done < total:
            self._last = now
            _log.info('%s: %s', self.label, _count_text(done, total, self.unit, note),
                      extra={PROGRESS_RECORD: 'task'})


class _BarTask(Task):
    """A bar redrawn in place on the progress stream."""

    def __init__(self, owner: Progress, label: str, unit: str, plain: bool) -> None:
        super().__init__(label, unit, plain)
        self._owner, self._note, self._drawn_at = owner, '', 0.0

    def update(self, done: int, total: int, note: str = '') -> None:
        super().update(done, total, note)
        self._note = note
        now = time.monotonic()
        if now - self._drawn_at >= _REDRAW or done >= total:
            self._drawn_at = now
            self._owner.show(self)

    def line(self, width: int) -> str:
        """The bar as one line of at most ``width`` characters."""
        fraction = min(1.0, self.done / self.total) if self.total > 0 else 0.0
        filled = int(round(fraction * _BAR_WIDTH))
        bar = '#' * filled + '.' * (_BAR_WIDTH - filled)
        text = f'fse: {self.label} [{bar}] {_count_text(self.done, self.total, self.unit, self._note)}'
        return text[:max(width, 1)]

    def close(self, note: str | None = None) -> None:
        self._owner.hide(self)
        super().close(note)


class Progress:
    """The progress display of one command: makes tasks and keeps the bar below the log lines."""

    def __init__(self, mode: str = 'off', stream: TextIO | None = None, *, interval: float = 5.0) -> None:
        if mode not in MODES:
            raise ValueError(f'progress mode must be one of {", ".join(MODES)}, got {mode!r}')
        self.mode, self.interval = mode, interval
        self.stream = stream if stream is not None else sys.stderr
        self._bar: _BarTask | None = None
        self._visible = False

    @classmethod
    def for_stream(cls, stream: TextIO, *, quiet: bool) -> Progress:
        """``off`` when quiet, else ``bar`` on a terminal and ``lines`` otherwise."""
        isatty = getattr(stream, 'isatty', None)
        tty = bool(isatty()) if callable(isatty) else False
        return cls('off' if quiet else 'bar' if tty else 'lines', stream)

    def task(self, label: str, unit: str = '', *, plain: bool = True) -> Task:
        """A new task; ``plain=False``: no lines in ``lines`` mode (its source logs its own)."""
        if self.mode == 'bar':
            self.hide(self._bar)
            self._bar = _BarTask(self, label, unit, plain)
            return self._bar
        if self.mode == 'lines':
            return _LineTask(label, unit, plain, self.interval)
        return Task(label, unit, plain)

    # --- drawing (bar mode) ----------------------------------------------------------------------
    def show(self, bar: _BarTask) -> None:
        """Draw ``bar`` if it is the current one."""
        if bar is self._bar:
            width = shutil.get_terminal_size((80, 24)).columns - 1
            self.stream.write(_ERASE + bar.line(width))
            self.stream.flush()
            self._visible = True

    def hide(self, bar: _BarTask | None) -> None:
        """Erase ``bar`` for good (its task is finished)."""
        if bar is not None and bar is self._bar:
            self._erase()
            self._bar = None

    def finish(self) -> None:
        """Erase whatever bar is left (before an error message or on Ctrl-C)."""
        self.hide(self._bar)

    def write_line(self, text: str) -> None:
        """Write one line above the bar (a bar already drawn is redrawn below it)."""
        redraw = self._visible
        self._erase()
        self.stream.write(text + '\n')
        if redraw and self._bar is not None:
            self.show(self._bar)
        else:
            self.stream.flush()

    def _erase(self) -> None:
        if self._visible:
            self.stream.write(_ERASE)
            self.stream.flush()
            self._visible = False


class LogHandler(logging.Handler):
    """Writes log records on the progress stream, above an active bar.

    In ``bar`` mode the records tagged ``PROGRESS_RECORD`` are left out: the bar shows them.
    """

    def __init__(self, progress: Progress) -> None:
        super().__init__()
        self.progress = progress

    def emit(self, record: logging.LogRecord) -> None:
        if self.progress.mode == 'bar' and getattr(record, PROGRESS_RECORD, None):
            return
        try:
            self.progress.write_line(self.format(record))
        except Exception:  # pragma: no cover - as logging.StreamHandler: never raise from logging
            self.handleError(record)


def _count_text(done: int, total: int, unit: str, note: str) -> str:
    text = f'{done}/{total} {unit}'.rstrip()
    return f'{text}, {note}' if note else text
