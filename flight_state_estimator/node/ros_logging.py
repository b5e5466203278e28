"""The node's logging: the package's Python log records forwarded to the rclpy logger, warnings once live."""

from __future__ import annotations

import logging

from rclpy.node import Node

__all__ = ['OnceFilter', 'RosLogHandler', 'attach_logging', 'quiet_package_logging']


class RosLogHandler(logging.Handler):
    """Forwards the package's Python log records (e.g. per-iteration progress) to the node's logger."""

    def __init__(self, node: Node) -> None:
        super().__init__()
        self._logger = node.get_logger()

    def emit(self, record: logging.LogRecord) -> None:
        message = self.format(record)
        if record.levelno >= logging.ERROR:
            self._logger.error(message)
        elif record.levelno >= logging.WARNING:
            self._logger.warning(message)
        elif record.levelno >= logging.INFO:
            self._logger.info(message)
        else:
            self._logger.debug(message)


def attach_logging(node: Node) -> None:
    """The package's log records (INFO and up) go to ``node``'s logger only."""
    logger = logging.getLogger('flight_state_estimator')
    logger.handlers[:] = [RosLogHandler(node)]
    logger.setLevel(logging.INFO)
    logger.propagate = False


class OnceFilter(logging.Filter):
    """Lets each warning template through once: live mode estimates every few seconds and would repeat
    the same data warnings (e.g. highly correlated parameters) every time."""

    def __init__(self) -> None:
        super().__init__()
        self._seen: set[str] = set()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.ERROR:
            return True
        if record.msg in self._seen:
            return False
        self._seen.add(str(record.msg))
        return True


def quiet_package_logging() -> None:
    """Live mode: the per-iteration progress of every estimate is debug output; warnings once."""
    logger = logging.getLogger('flight_state_estimator')
    logger.setLevel(logging.WARNING)
    for handler in logger.handlers:
        handler.addFilter(OnceFilter())
