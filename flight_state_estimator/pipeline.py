"""One estimate end to end, shared by the CLI and the ROS node.

Data flow (one way): settings -> ``bagio.read_flight`` (bag -> ``FlightRecord`` arrays, ROS frames)
-> ``core.estimator.estimate`` (the paper's quasi-linearization) -> ``OutputSeries`` ->
``bagio.write_output`` (atomic output bag). Not converging is a status of the result, not an error:
the output is written and the caller reports it (exit code ``EXIT_NOT_CONVERGED``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .config import Settings, check_runnable
from .errors import BagError, FseError

__all__ = ['EXIT_NOT_CONVERGED', 'RunResult', 'load_truth', 'parameter_table', 'run']

#: Exit code of `fse estimate` / the node when the estimate did not converge (output still written).
EXIT_NOT_CONVERGED = 6

log = logging.getLogger('flight_state_estimator')


@dataclass
class RunResult:
    """What one run produced: outputs (``core.records.OutputSeries``) and the solver status."""

    outputs: Any
    converged: bool
    message: str
    output_bag: str  # '' when none was written


def run(settings: Settings, progress: Callable[..., Any] | None = None) -> RunResult:
    """Estimate from ``settings.input_bag``; write ``settings.output_bag`` if set.

    Front-door checks come first (input exists, output not there unless overwrite), so a bad call
    fails in milliseconds, not after the estimate.
    """
    check_runnable(settings)
    _check_paths(settings)
    from . import bagio
    from .core import estimator

    pose, air = settings.estimator.pose, settings.estimator.air_data
    record = bagio.read_flight(
        settings.input_bag, settings.topics,
        need_pose=any(pose.position_sigma) or any(pose.attitude_sigma),
        need_air_data=any(air.sigma),
    )
    kwargs = {} if progress is None else {'progress': progress}
    est = estimator.estimate(record, settings.estimator, **kwargs)
    outputs = est.outputs()
    if settings.output_bag:
        bagio.write_output(
            settings.output_bag, outputs, topics=settings.topics, frames=settings.frames,
            storage=settings.output_storage, overwrite=settings.overwrite,
        )
        log.info('wrote %s (%s)', settings.output_bag, settings.output_storage)
    return RunResult(outputs, bool(est.converged), str(est.message), settings.output_bag)


def _check_paths(settings: Settings) -> None:
    source = Path(settings.input_bag)
    if not source.exists():
        raise BagError(f'{source}: no such bag (give a rosbag2 folder, .mcap, .db3 or ROS 1 .bag)')
    if not settings.output_bag:
        return
    target = Path(settings.output_bag)
    if _same_path(source, target):
        raise BagError(f'{target}: the output bag would replace the input bag; choose another output')
    if target.exists() and not settings.overwrite:
        raise BagError(f'{target}: output bag exists; allow replacing it with --overwrite '
                       '(node: -p overwrite:=true)')


def _same_path(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def load_truth(input_bag: str | Path) -> dict[str, float] | None:
    """True parameter values of a simulated flight (truth file next to the bag), else None."""
    from . import simulate

    try:
        truth = simulate.load_truth(input_bag)
    except FseError as err:
        log.warning('ignoring the truth file of %s: %s', input_bag, err)
        return None
    return dict(truth.parameters) if truth is not None else None


def parameter_table(result: RunResult, truth: dict[str, float] | None = None) -> str:
    """The parameter table (name, value, standard error, unit; true value beside when known)."""
    from .core.results import format_parameter_table

    return format_parameter_table(result.outputs.parameters, truth=truth)
