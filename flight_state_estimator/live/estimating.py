"""Live estimating without ROS: front-door checks, the warm start, one window's estimate, its process.

The estimate itself is the batch one of the paper (``core.estimator.estimate``) over the latest
``live.window`` seconds of IMU stamps (``buffers.LiveBuffers.snapshot``), so a live estimate and a bag
estimate of the same samples are the same computation. The node runs it in a spawned process
(``EstimatingProcess``: a GIL of its own, so the input callbacks keep their pace).

Warm start. Consecutive windows overlap, so the previous converged estimate already knows the state at
the new window's first IMU sample: its smoothed odometry there gives the initial conditions (x0 ... yaw0)
and its constant biases carry over unchanged. Both go in as ``initial_guess`` only, never as a prior:
the windows share data, and a prior would count those samples twice. Fixed parameters keep the value
of the config. Without a usable previous estimate (first window, a jump, a failed estimate) the guess
comes from the data, as in bag mode.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .. import outputs as output_files
from ..bagio import output_streams
from ..core import estimator
from ..core.frames import R_nb_from_ros_quaternion, euler_from_R, ros_rpy_from_paper_euler
from ..core.options import EstimatorOptions
from ..core.records import FlightRecord, OutputSeries
from ..core.repair import repair_record
from ..errors import ConfigError
from ..geodesy import add_geodetic
from ..params import Settings, check_runnable
from ..pipeline import check_finite_outputs
from .buffers import TOPIC_KEYS, Snapshot
from .pacing import Batches

__all__ = ['EstimatingProcess', 'LiveEstimator', 'LiveResult', 'check_settings', 'estimating_process_init',
           'run_estimate', 'warm_start']

INITIAL_CONDITIONS = ('x0', 'y0', 'z0', 'vx0', 'vy0', 'vz0', 'roll0', 'pitch0', 'yaw0')


def check_settings(settings: Settings) -> None:
    """Front-door checks of live mode (one-line errors naming the key): before subscribing to anything."""
    problems = [f"'{key}' selects part of a bag and does not apply live; the live window is "
                f"live.window ({settings.live.window:g} s): remove {key}"
                for key in ('window.start', 'window.end') if settings.values.get(key, 0.0) != 0.0]
    if problems:
        raise ConfigError('; '.join(problems))
    check_runnable(settings, need_input_bag=False)
    if settings.output_bag:  # the rules of every output (outputs.check_plan): checked before subscribing
        target = output_files.target(output_files.BAG, settings.output_bag)
        output_files.check_plan((), [target], overwrite=settings.overwrite)




def warm_start(previous: OutputSeries, t0: float, free: Sequence[str]) -> dict[str, float]:
    """Initial guesses for a window starting at ``t0`` (s) from the previous estimate ``previous``.

    Every free bias keeps its previous value; when ``t0`` lies inside the previous window, the initial
    conditions are the previous smoothed state at the IMU sample nearest ``t0`` (position ENU, velocity
    body FLU, ROS roll, pitch, yaw). Only names in ``free`` are returned.
    """
    values = {row.name: row.value for row in previous.parameters}
    guess = {name: values[name] for name in free if name in values and name not in INITIAL_CONDITIONS}
    odom = previous.odometry
    if odom.t.size == 0 or not odom.t[0] <= t0 <= odom.t[-1]:
        return guess
    i = int(np.argmin(np.abs(odom.t - t0)))
    rpy = ros_rpy_from_paper_euler(euler_from_R(R_nb_from_ros_quaternion(odom.orientation[i])))
    state = np.concatenate([odom.position[i], odom.velocity[i], rpy])
    guess.update({name: float(v) for name, v in zip(INITIAL_CONDITIONS, state) if name in free})
    return guess


@dataclass
class LiveResult:
    """One live estimate: outputs (ROS frames) and what the status reports."""

    outputs: OutputSeries
    status: str  # core.solver.STATUSES
    message: str
    iterations: int
    cost: float
    seconds: float  # wall time of the estimate
    warm_started: tuple[str, ...]  # names given an initial guess from the previous estimate
    warnings: tuple[tuple[str, tuple], ...] = ()  # (template, args) the core logged meanwhile

    @property
    def converged(self) -> bool:
        """Converged, and the residuals fit the assumed noise (the fit-quality gate)."""
        return self.status == 'converged'

    def describe(self) -> str:
        """One line for logs and the service response."""
        s = self.outputs.summary
        warm = f', warm start ({len(self.warm_started)} parameters)' if self.warm_started else ''
        return (f"window {s['t_start']:.3f}-{s['t_end']:.3f} s ({s['imu_samples']} IMU samples): "
                f"{' '.join(self.message.split())}, cost {self.cost:.6g}, {self.seconds:.2f} s{warm}")


class LiveEstimator:
    """Runs the batch estimate on snapshots, warm-started from the previous converged one."""

    def __init__(self, options: EstimatorOptions, topics: Any = None) -> None:
        if options.sources:  # live mode buffers the contract's three input topics only
            names = ', '.join(s.name for s in options.sources)
            logging.getLogger('flight_state_estimator').warning(
                'live mode reads the IMU, pose and air data only: the additional sources (%s) are not '
                'subscribed and are left out of the live estimates; estimate the recorded bag for them',
                names)
            options = replace(options, sources=())
        self.options = options
        self.topics = topics  # params.names.TopicNames, for the names in repair messages
        self.previous: LiveResult | None = None

    def options_for(self, snapshot: Snapshot) -> tuple[EstimatorOptions, tuple[str, ...]]:
        """The estimator options of one window: zero-weight windows moved to its start, warm start."""
        o = self.options
        shift = float(snapshot.record.imu.t[0]) - snapshot.origin
        pose = replace(o.pose, zero_weight_windows=_shifted(o.pose.zero_weight_windows, shift))
        air = replace(o.air_data, zero_weight_windows=_shifted(o.air_data.zero_weight_windows, shift))
        warm: dict[str, float] = {}
        if self.previous is not None:
            free = [r.name for r in self.previous.outputs.parameters if r.free and r.name not in o.fixed]
            warm = warm_start(self.previous.outputs, float(snapshot.record.imu.t[0]), free)
        guess = {**o.initial_guess, **warm}
        return replace(o, pose=pose, air_data=air, initial_guess=guess, window=None), tuple(warm)

    def accept(self, result: LiveResult) -> None:
        """Remember a finished estimate: the next window warm-starts from it if it converged."""
        self.previous = result if result.status in ('converged', 'poor_fit') else None

    def estimate(self, snapshot: Snapshot) -> LiveResult:
        """Estimate one window here (the node's worker hands ``run_estimate`` to a process instead)."""
        options, warm = self.options_for(snapshot)
        result, _ = run_estimate(snapshot.record, options, warm, names=_names(self.topics))
        self.accept(result)
        return result



def _names(topics: Any) -> dict[str, str] | None:
    return {key: getattr(topics, key) for key in TOPIC_KEYS} if topics is not None else None


def run_estimate(record: FlightRecord, options: EstimatorOptions, warm: tuple[str, ...],
                 encode: tuple[Any, Any, frozenset[str]] | None = None,
                 names: dict[str, str] | None = None) -> tuple[LiveResult, Batches]:
    """One window's batch estimate (paper Eq. 17 iterations, ``core.estimator.estimate``).

    With ``encode`` = (``params.names.TopicNames``, ``FrameNames``, topics wanted) the output messages of
    those topics come back serialized with their stamps, as the node publishes them; without, only the
    checks run. With ``options.map_origin`` the outputs also hold the geodetic trajectory.
    Raises FseError (InputError, EstimationError) as in bag mode; a non-finite output is an InputError,
    so nothing non-finite is ever published. The warnings the core logs come back in
    ``LiveResult.warnings`` (the node logs them once each). A plain function of picklable arguments,
    so it can run in another process.
    """
    catch = _WarningCatcher()
    logger = logging.getLogger('flight_state_estimator')
    logger.addHandler(catch)
    try:
        started = time.perf_counter()
        names = names or _names(encode[0] if encode else None)
        repaired = repair_record(record, options, names)  # the buffers hold sorted, unique, finite samples
        with np.errstate(all='ignore'):  # the estimator checks finiteness itself (see pipeline)
            # No coarse-to-fine retries: each estimate must keep within its period (docs/ros.md).
            est = estimator.estimate(repaired.record, repaired.options, refine=False)
            fit = replace(est.fit_summary(), repairs=[r.as_dict() for r in repaired.repairs],
                          diverged=bool(est.solution.diverged))
            outputs = est.outputs(summary=fit.with_geodetic_origin(options.map_origin))
        check_finite_outputs(outputs)
        add_geodetic(outputs, options.map_origin)
        topics, frames, wanted = encode or (None, None, frozenset())
        streams = output_streams(outputs, *(topics, frames) if encode else ())  # checks finiteness first
        batches = [(topic, [(int(ns), bytes(raw)) for ns, raw in items])
                   for topic, _, items in streams if topic in wanted]
        seconds = time.perf_counter() - started
    finally:
        logger.removeHandler(catch)
    summary = outputs.summary
    result = LiveResult(outputs, est.status, str(est.message), int(summary['iterations']),
                        float(summary['cost']), seconds, warm, tuple(catch.caught))
    return result, batches


class _WarningCatcher(logging.Handler):
    """Collects (template, args) of the warnings logged during one estimate."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.caught: list[tuple[str, tuple]] = []

    def emit(self, record: logging.LogRecord) -> None:
        args = record.args if isinstance(record.args, tuple) else ()
        plain = tuple(a if isinstance(a, (int, float)) else str(a) for a in args)  # picklable
        self.caught.append((str(record.msg), plain))


def estimating_process_init() -> None:
    """Initializer of the node's estimating process: signals are for the node, which shuts it down;
    the warnings travel back with each result instead of going to stderr; and it ends by itself when
    the node is gone (killed: it would otherwise wait for work forever)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    logger = logging.getLogger('flight_state_estimator')
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()


def _exit_with_parent(parent: int, every: float = 0.5) -> None:
    while os.getppid() == parent:
        time.sleep(every)
    os._exit(0)


class EstimatingProcess:
    """A one-process pool that runs ``run_estimate`` (spawned: no fork of a process with DDS threads),
    started at once so that the first estimate does not wait for its imports."""

    def __init__(self) -> None:
        self._pool = _spawn()

    def estimate(self, record: FlightRecord, options: EstimatorOptions, warm: tuple[str, ...],
                 encode: tuple[Any, Any, frozenset[str]]) -> tuple[LiveResult, Batches]:
        """``run_estimate`` in the process; BrokenProcessPool when the process ended (``restart`` it)."""
        return self._pool.submit(run_estimate, record, options, warm, encode).result()

    def restart(self) -> None:
        """A new process in place of one that ended."""
        self._pool.shutdown(wait=False)
        self._pool = _spawn()

    def shutdown(self) -> None:
        """End the process after the estimate it is running; queued ones are cancelled."""
        self._pool.shutdown(wait=True, cancel_futures=True)


def _spawn() -> ProcessPoolExecutor:
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context('spawn'),
                               initializer=estimating_process_init)
    pool.submit(int)
    return pool


def _shifted(windows: tuple[tuple[float, float], ...], shift: float) -> tuple[tuple[float, float], ...]:
    """Zero-weight windows (s from the first IMU sample of the flight) relative to a later window start."""
    return tuple((a - shift, b - shift) for a, b in windows if b - shift > 0.0)

