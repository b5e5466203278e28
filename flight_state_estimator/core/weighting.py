"""Weights that follow the residuals: robust down-weighting (IRLS) and maximum-likelihood noise levels.

Both replace the fixed W = 1/sigma^2 of paper Eq. 17 by weights computed from the residuals of the
previous iteration (iteratively reweighted least squares); the solver holds them fixed for one
Gauss-Newton step, then recomputes them, until parameters and weights both stop changing. Everything
here works on the per-source residual terms ``r`` (M, d) and configured weights ``base`` (M, d), so
any solver (single trajectory, multiple shooting) can use it.

Per source component j and sample i the weight used is

    w_ij = base_ij * u_ij / lambda_j

* ``base``: the configured 1/sigma^2, zero where the component is not measured or inside a zero-weight
  window. Those zeros stay zero.
* ``lambda_j`` (``solver.noise: estimated``): the maximum-likelihood output-error estimate of the
  noise variance relative to the configured one, the relaxation of SIDPAC / FVSysID: with the
  parameters fixed, the likelihood is maximised by sigma_j^2 = the (robust-weighted) mean square
  residual, lambda_j = sum_i u_ij base_ij r_ij^2 / (kappa sum_i u_ij) over the weighted samples.
  kappa = E[u(z) z^2] / E[u(z)] for z ~ N(0, 1) makes that consistent under robust weights (1 without).
* ``u_ij`` (``solver.robust``): the IRLS factor psi(z)/z of Huber's or Tukey's biweight function of the
  standardised residual z = e_ij / s_j, e = r sqrt(base) the residual in configured sigmas:

      huber:  u = min(1, c / |z|)                       (c = 1.345: 95 % efficiency for Gaussian noise)
      tukey:  u = (1 - (z / c)^2)^2 for |z| < c, else 0   (c = 4.685: 95 % efficiency)

  The scale s_j is the MAD of e_j (``robust_scale: mad``, 1.4826 median |e - median e|), robust to up
  to half the samples being outliers and independent of the configured sigma being right; or the
  sigma in use, sqrt(lambda_j) (``robust_scale: sigma``), for sources whose sigma is trusted.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .options import SolverOptions

__all__ = [
    'MAD_TO_SIGMA',
    'ROBUST_FUNCTIONS',
    'ROBUST_TUNING',
    'Reweighting',
    'SourceWeights',
    'consistency',
    'mad_scale',
    'noise_variance_scale',
    'robust_factor',
    'split_sources',
]

MAD_TO_SIGMA = 1.4826022185056018  # 1 / Phi^-1(3/4): MAD of N(0, 1) -> 1
ROBUST_FUNCTIONS = ('none', 'huber', 'tukey')
ROBUST_TUNING = {'huber': 1.345, 'tukey': 4.685}  # 95 % asymptotic efficiency at the normal
SCALES = ('mad', 'sigma')
NOISE_MODES = ('config', 'estimated')
DOWN_WEIGHTED = 0.5  # a sample counts as down-weighted below this robust factor


def robust_factor(z: np.ndarray, function: str, c: float) -> np.ndarray:
    """IRLS weight factor psi(z)/z in [0, 1] of the standardised residuals ``z`` (any shape)."""
    a = np.abs(z)
    if function == 'huber':
        return np.minimum(1.0, c / np.maximum(a, 1e-300))
    if function == 'tukey':
        return np.where(a < c, (1.0 - (a / c) ** 2) ** 2, 0.0)
    return np.ones_like(a, dtype=float)


def moving_mean(e: np.ndarray, mask: np.ndarray, half: int) -> np.ndarray:
    """(M, d) mean of ``e`` over the samples i - half .. i + half (each column, ``mask`` samples only);
    0 where none is weighted."""
    x = np.where(mask, e, 0.0)
    n = mask.astype(float)
    c_x = np.concatenate([np.zeros((1, e.shape[1])), np.cumsum(x, axis=0)])
    c_n = np.concatenate([np.zeros((1, e.shape[1])), np.cumsum(n, axis=0)])
    i = np.arange(e.shape[0])
    lo, hi = np.maximum(i - half, 0), np.minimum(i + half + 1, e.shape[0])
    total, count = c_x[hi] - c_x[lo], c_n[hi] - c_n[lo]
    return np.divide(total, count, out=np.zeros_like(total), where=count > 0)


def mad_scale(e: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(d,) robust scale 1.4826 median |e - median e| per column of ``e`` (M, d) over ``mask``; NaN for an
    empty column."""
    out = np.full(e.shape[1], np.nan)
    for j in range(e.shape[1]):  # d columns (1 to 3), not samples
        x = e[mask[:, j], j]
        if x.size:
            out[j] = MAD_TO_SIGMA * np.median(np.abs(x - np.median(x)))
    return out


@functools.cache
def consistency(function: str, c: float) -> float:
    """kappa = E[u(z) z^2] / E[u(z)] for z ~ N(0, 1): the factor by which the u-weighted mean square of
    Gaussian noise falls short of its variance (1 for no robust weighting)."""
    if function == 'none':
        return 1.0
    z = np.linspace(-12.0, 12.0, 240001)
    density = np.exp(-0.5 * z * z)
    u = robust_factor(z, function, c)
    return float(np.sum(u * z * z * density) / np.sum(u * density))


def noise_variance_scale(e: np.ndarray, mask: np.ndarray, factor: np.ndarray, kappa: float) -> np.ndarray:
    """(d,) ML noise variance relative to the configured one: sum u e^2 / (kappa sum u) over ``mask``,
    e = r sqrt(base) (residuals in configured sigmas), u the robust ``factor``; 1 where nothing is
    weighted (the configured sigma stays)."""
    u = np.where(mask, factor, 0.0)
    total = u.sum(axis=0)
    ms = np.divide((u * e * e).sum(axis=0), kappa * total, out=np.ones(e.shape[1]), where=total > 0)
    return np.where(ms > 0, ms, 1.0)


@dataclass
class SourceWeights:
    """The weights of one source that follow its residuals.

    base (M, d): configured 1/sigma^2 or 0; variance_scale (d,): lambda, estimated sigma^2 / configured
    sigma^2 (1 = the configured sigma); factor (M, d): robust factor u in [0, 1]; robust: this source
    takes part in the robust weighting; scale (d,): the robust scale s in configured sigmas (NaN before
    the first update or without robust weighting).
    """

    base: np.ndarray
    variance_scale: np.ndarray
    factor: np.ndarray
    robust: bool = True
    scale: np.ndarray | None = None

    @classmethod
    def start(cls, base: np.ndarray, robust: bool = True) -> SourceWeights:
        d = base.shape[1]
        return cls(base, np.ones(d), np.ones(base.shape), robust, np.full(d, np.nan))

    @property
    def mask(self) -> np.ndarray:
        return self.base > 0

    @property
    def weight(self) -> np.ndarray:
        """(M, d) weights used: base * u / lambda."""
        return self.base * self.factor / self.variance_scale

    def down_weighted(self) -> np.ndarray:
        """(d,) how many weighted samples have a robust factor below ``DOWN_WEIGHTED``."""
        return ((self.factor < DOWN_WEIGHTED) & self.mask).sum(axis=0)

    def rejected(self) -> np.ndarray:
        """(d,) how many weighted samples have a robust factor of 0 (Tukey beyond c)."""
        return ((self.factor == 0.0) & self.mask).sum(axis=0)


class Reweighting:
    """Robust factors and noise levels of every source, updated from the residuals between iterations.

    function: 'none' | 'huber' | 'tukey'; tuning: c (0 = the function's default); scale: 'mad' | 'sigma';
    noise: 'config' | 'estimated'; bases: the configured weights per source; robust: per source, whether
    it takes part in the robust weighting. ``update`` returns the largest change: of any robust factor,
    and of any relative noise variance.
    """

    def __init__(self, bases: Sequence[np.ndarray], function: str = 'none', tuning: float = 0.0,
                 scale: str = 'mad', noise: str = 'config', robust: Sequence[bool] | None = None,
                 halves: Sequence[int] | None = None):
        if function not in ROBUST_FUNCTIONS or scale not in SCALES or noise not in NOISE_MODES:
            raise ValueError(f'unknown reweighting {function!r} / {scale!r} / {noise!r}')
        self.function = function
        self.tuning = float(tuning) if tuning > 0 else ROBUST_TUNING.get(function, 0.0)
        self.scale = scale
        self.noise = noise
        flags = [True] * len(bases) if robust is None else list(robust)
        self.sources = [SourceWeights.start(np.asarray(b, dtype=float), f) for b, f in zip(bases, flags)]
        self.halves = [0] * len(bases) if halves is None else list(halves)
        self.times: list[np.ndarray] | None = None  # (M,) s from the estimated window's start, per source
        self.updates = 0

    @classmethod
    def from_options(cls, bases: Sequence[np.ndarray], solver: SolverOptions,
                     robust: Sequence[bool] | None = None,
                     times: Sequence[np.ndarray] | None = None) -> Reweighting:
        """From ``options.SolverOptions`` (robust, robust_tuning, robust_scale, robust_window, noise);
        times (M,) s per source for the window in samples."""
        halves = None
        if times is not None and solver.robust_window > 0:
            halves = [int(round(0.5 * solver.robust_window * (t.size - 1) / max(t[-1] - t[0], 1e-9)))
                      if t.size > 1 else 0 for t in times]
        out = cls(bases, solver.robust, solver.robust_tuning, solver.robust_scale, solver.noise, robust,
                  halves)
        out.times = None if times is None else [np.asarray(t, dtype=float) for t in times]
        return out

    @property
    def active(self) -> bool:
        """Whether any weight follows the residuals (otherwise the configured weights are used)."""
        return self.noise == 'estimated' or (self.function != 'none' and any(s.robust for s in self.sources))

    def weights(self) -> list[np.ndarray]:
        """(M, d) weights per source for the next iteration."""
        return [s.weight for s in self.sources]

    def update(self, residuals: Sequence[np.ndarray]) -> float:
        """Recompute the weights from the residuals r (M, d) per source (the previous iteration's, at
        fixed parameters); returns the largest change (robust factor, or relative noise variance)."""
        change = 0.0
        for src, r, half in zip(self.sources, residuals, self.halves):
            e = r * np.sqrt(src.base)  # residuals in configured sigmas
            mask = src.mask
            old_factor, old_scale = src.factor, src.variance_scale
            factor = np.ones(r.shape)
            robust = src.robust and self.function != 'none'
            if robust:
                s = mad_scale(e, mask) if self.scale == 'mad' else np.sqrt(src.variance_scale)
                s = np.where(np.isfinite(s) & (s > 0), s, np.inf)  # no spread: nothing to down-weight
                z = np.abs(e) / s
                if half > 0:  # a sustained deviation: its local mean against the spread of local means
                    local = moving_mean(e, mask, half)
                    s_local = mad_scale(local, mask)
                    s_local = np.where(np.isfinite(s_local) & (s_local > 0), s_local, np.inf)
                    z = np.maximum(z, np.abs(local) / s_local)
                factor = np.where(mask, robust_factor(z, self.function, self.tuning), 1.0)
                src.scale = s
            if self.noise == 'estimated':
                kappa = consistency(self.function, self.tuning) if robust else 1.0
                src.variance_scale = noise_variance_scale(e, mask, factor, kappa)
            src.factor = factor
            change = max(change, float(np.max(np.abs(factor - old_factor), initial=0.0)),
                         float(np.max(np.abs(src.variance_scale / old_scale - 1.0), initial=0.0)))
        self.updates += 1
        return change


def split_sources(arrays: Sequence[np.ndarray], counts: Sequence[Sequence[int]]) -> list[list[np.ndarray]]:
    """Per-source arrays (M_j, ...) over several parts (segments) back into parts: ``counts[j][s]`` rows
    of source j belong to part s; returns [part][source]."""
    per_source = [np.split(a, np.cumsum(c)[:-1]) for a, c in zip(arrays, counts)]
    return [list(part) for part in zip(*per_source)] if per_source else []
