"""What a solve gives back: where the iteration ended (``Solution``) and the pieces of its error bars
(``Uncertainty``), for one trajectory and for multiple shooting alike."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .evaluation import Evaluation
from .parameters import ParameterValues
from .solver import Ended, IterationReport
from .weighting import Reweighting

__all__ = ['Solution', 'Uncertainty']


@dataclass
class Solution(Ended):
    """Where the iteration ended and why: ``status`` one of ``solver.STATUSES`` (the fit-quality gate
    may later turn ``converged`` into ``poor_fit``), a one-line message, the history."""

    evaluation: Evaluation
    status: str
    message: str
    history: list[IterationReport] = field(default_factory=list)
    reweighting: Reweighting | None = None  # the weights that followed the residuals, if any
    #: Per measurement, for the fit-quality gate (rows of ``evaluation.terms``): the sample times (s from
    #: the window start) and the delay column -H x_dot (None where the source's delay is estimated).
    sample_times: list[np.ndarray] = field(default_factory=list)
    delay_columns: list[np.ndarray | None] = field(default_factory=list)
    defects: np.ndarray | None = None  # (links, 9) whitened continuity defects of multiple shooting
    #: Leverages h = w a^T N^-1 a of the rows (what the fitted parameters absorb of each residual's
    #: variance: E[residual^2] = (1 - h) sigma^2): per measurement (M, d), and (links, 9) of the defects.
    leverages: list[np.ndarray] = field(default_factory=list)
    defect_leverages: np.ndarray | None = None
    segment_values: list[ParameterValues] = field(default_factory=list)
    segment_starts: tuple[int, ...] = (0,)  # IMU sample index at which each segment starts
    imu_noise: dict = field(default_factory=dict)  # the IMU noise used and where it came from (summary)
    #: triad -> (PSD from the defects, its standard error, the samples' own PSD), where estimated
    imu_noise_fit: dict = field(default_factory=dict)


@dataclass
class Uncertainty:
    """Parameter covariances over the free coordinates and the pieces for state covariances."""

    cramer_rao: np.ndarray  # M^-1
    covariance: np.ndarray  # reported (solver.uncertainty): process_noise M^-1 + M^-1 F^T S_w F M^-1, ...
    noise_cross: np.ndarray | None  # (N, 9, n_free): Cov(state noise, F), for state covariances
    noise_states: np.ndarray | None  # (N, 9, 9): covariance of the integrated IMU noise
    coloured: np.ndarray | None = None  # M^-1 [Q + sum a_i R(i-j) a_j^T] M^-1 (core.coloured)
    coloured_lags: list = field(default_factory=list)  # (source, component, truncation lag)


