"""The progress display: a bar on a terminal, plain log lines otherwise, nothing when quiet."""

from __future__ import annotations

import io
import logging
import os

import pytest

from flight_state_estimator import progress as p
from flight_state_estimator.core import solver


class Terminal(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


@pytest.fixture
def logger():
    """The package logger writing through a LogHandler; restored afterwards."""
    log = logging.getLogger('flight_state_estimator')
    saved = (log.handlers[:], log.level, log.propagate)
    yield log
    log.handlers[:], log.level, log.propagate = saved[0], saved[1], saved[2]


def attach(logger: logging.Logger, progress: p.Progress) -> None:
    handler = p.LogHandler(progress)
    handler.setFormatter(logging.Formatter('fse: %(message)s'))
    logger.handlers[:] = [handler]
    logger.setLevel(logging.INFO)
    logger.propagate = False


def test_mode_follows_the_stream_and_quiet():
    assert p.Progress.for_stream(Terminal(), quiet=False).mode == 'bar'
    assert p.Progress.for_stream(io.StringIO(), quiet=False).mode == 'lines'
    assert p.Progress.for_stream(Terminal(), quiet=True).mode == 'off'
    with pytest.raises(ValueError, match='progress mode must be one of bar, lines, off'):
        p.Progress('fancy')


def test_the_record_tag_is_the_one_the_core_sets():
    assert p.PROGRESS_RECORD == solver.PROGRESS_RECORD


def test_bar_is_redrawn_in_place_below_the_log_lines(logger):
    stream = Terminal()
    progress = p.Progress('bar', stream)
    attach(logger, progress)
    task = progress.task('reading in', 'messages')
    task.update(0, 100)
    task.update(100, 100)
    logger.info('a log line')
    logger.info('iteration 1: cost 3', extra={p.PROGRESS_RECORD: 'iteration'})  # the bar shows it
    task.close()
    out = stream.getvalue()
    bars = [chunk for chunk in out.split('\r\x1b[K') if chunk.startswith('fse: reading in [')]
    assert bars[0] == 'fse: reading in [....................] 0/100 messages'
    assert bars[-1] == 'fse: reading in [####################] 100/100 messages'
    assert '\r\x1b[Kfse: a log line\n' in out and 'iteration 1' not in out
    closing = out.rsplit('\r\x1b[K', 1)[-1]  # the bar erased, then the closing line
    assert closing.startswith('fse: reading in: 100 messages in ') and closing.endswith(' s\n')


def test_bar_is_erased_before_an_error_and_fits_the_terminal(logger, monkeypatch):
    monkeypatch.setattr(p.shutil, 'get_terminal_size', lambda fallback: os.terminal_size((40, 24)))
    stream = Terminal()
    progress = p.Progress('bar', stream)
    task = progress.task('iterating', 'iterations', plain=False)
    task.update(3, 30, 'cost 12.5, step 0.1 sigma')
    drawn = stream.getvalue().split('\r\x1b[K')[-1]
    assert len(drawn) == 39 and drawn.startswith('fse: iterating [##')
    progress.finish()
    assert stream.getvalue().endswith('\r\x1b[K')


def test_plain_lines_while_the_work_lasts_then_a_closing_line(logger):
    stream = io.StringIO()
    progress = p.Progress('lines', stream, interval=0.0)
    attach(logger, progress)
    task = progress.task('reading in', 'messages')
    for done in (0, 50, 100):
        task.update(done, 100)
    task.close()
    lines = stream.getvalue().splitlines()
    assert lines[:2] == ['fse: reading in: 0/100 messages', 'fse: reading in: 50/100 messages']
    assert len(lines) == 3 and lines[2].startswith('fse: reading in: 100 messages in ')
    assert '\r' not in stream.getvalue()


def test_short_work_gives_only_the_closing_line_and_silent_tasks_none(logger):
    stream = io.StringIO()
    progress = p.Progress('lines', stream)  # interval 5 s: a quick task logs no intermediate line
    attach(logger, progress)
    task = progress.task('reading in', 'messages')
    task.update(0, 10)
    task.update(10, 10)
    task.close()
    quiet = progress.task('iterating', 'iterations', plain=False)  # the core logs each iteration
    quiet.update(1, 30, 'cost 3')
    quiet.close()
    (line,) = stream.getvalue().splitlines()
    assert line.startswith('fse: reading in: 10 messages in ')


def test_off_shows_nothing(logger):
    stream = Terminal()
    progress = p.Progress('off', stream)
    attach(logger, progress)
    logger.setLevel(logging.WARNING)  # what --quiet sets
    task = progress.task('reading in', 'messages')
    task.update(5, 10)
    task.close()
    assert stream.getvalue() == ''
