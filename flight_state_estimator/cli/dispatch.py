"""`fse` start-up and dispatch: the arguments parsed, logging set up, the command run, errors as one line.

Every ``FseError`` becomes one line ``fse: error: <message>`` on stderr and its ``exit_code``; log lines
and progress go to stderr (``progress``: a bar on a terminal, plain lines otherwise, nothing but
warnings and errors with ``--quiet``). It starts fast: the package's modules are imported by the
command that needs them (the function-level imports of ``cli``), never at `fse --help`.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from ..errors import FseError, one_line
from ..replay_args import split_ros_args
from .parser import build_parser

TYPE_CHECKING = False  # not typing.TYPE_CHECKING: importing typing costs `fse --help` 3 ms
if TYPE_CHECKING:
    from ..progress import Progress

__all__ = ['main']


def main(argv: Sequence[str] | None = None) -> int:
    """Run `fse` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    from ..outputs import Terminated, handle_termination  # tempfile, zipfile...: not at `fse --help`

    handle_termination()  # SIGTERM / SIGHUP unwind like Ctrl-C: no temporary is left behind
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(own)
    if ros_args and args.command != 'replay':
        parser.error('--ros-args only applies to fse replay')
    args.ros_args = ros_args
    args.progress = _setup_logging(args.verbose - args.quiet)
    try:
        code = int(args.func(args))
        sys.stdout.flush()  # here, so that a closed pipe is noticed below, not at exit
        return code
    except FseError as err:
        args.progress.finish()
        print(one_line(err, 'fse: error: '), file=sys.stderr)
        return err.exit_code
    except BrokenPipeError:
        return _closed_stdout()
    except Terminated as err:
        args.progress.finish()
        print(f'fse: {err}: stopped, nothing written', file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        args.progress.finish()
        print('fse: interrupted', file=sys.stderr)
        return 130


def _closed_stdout() -> int:
    """The reader of our stdout went away (`fse info BAG | head -n 1`): end quietly, as Unix tools do
    (exit 141 = 128 + SIGPIPE), without Python's complaint about the unflushed stream at exit."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return 141


def _setup_logging(level: int) -> Progress:
    """INFO (default), DEBUG (-v) or WARNING (-q) of the package's loggers on stderr; returns the progress
    display of the command: a bar on a terminal, plain lines otherwise, off with -q."""
    import logging

    from ..progress import LogHandler, Progress

    class _Formatter(logging.Formatter):
        def format(self, record: logging.LogRecord) -> str:
            if record.levelno < logging.WARNING:
                return f'fse: {record.getMessage()}'
            return one_line(record.getMessage(), f'fse: {record.levelname.lower()}: ')

    progress = Progress.for_stream(sys.stderr, quiet=level < 0)
    handler = LogHandler(progress)
    handler.setFormatter(_Formatter())
    logger = logging.getLogger('flight_state_estimator')
    logger.handlers[:] = [handler]
    logger.setLevel(logging.DEBUG if level > 0 else logging.WARNING if level < 0 else logging.INFO)
    logger.propagate = False
    return progress
