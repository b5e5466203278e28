"""The fit-quality gate: do the residuals of an estimate fit the noise the estimate assumed?

A converged Gauss-Newton iteration says only that the cost stopped falling. Whether the answer and its
error bars can be trusted depends on whether the model explains the data: every residual should look like
the measurement noise the weights assumed. This module tests that after every estimate, each statistic
against its sampling distribution under that assumption, and names the likely cause when one fails.

Per fitted source component, with z = r / sigma the residuals in the sigmas the fit used (configured, or
estimated with ``solver.noise: estimated``; robust factors u as weights, consistency-corrected):

* colour: the residual autocorrelation rho_k up to its truncation lag (``core.coloured``). Real sensor noise
  is often coloured (GNSS multipath), which is no failure by itself, but it shrinks the information in the
  samples: the other tests use the effective sample sizes n / (1 + 2 sum rho_k^2) (mean square) and
  n / (1 + 2 sum rho_k) (mean). Reported as ``whiteness`` = n_eff / n with the lag-1 coefficient.
* scale: the mean square ms = sum u z^2 / (kappa sum u). n_eff ms is chi-square(n_eff) times the true
  variance ratio. The error bars scale with sqrt(ms), so the fit fails when ms is significantly outside
  [1 / 1.5^2, 1.5^2] (error bars off by more than the design's factor 1.5 for honest error bars).
* bias: the mean residual against its standard error sqrt(ms (1 + 2 sum rho_k) / n): an unmodelled offset
  larger than the data resolve moves the estimate by more than its error bars.
* delay (per source whose delay is not estimated): the residuals regressed on the delay column -H x_dot
  (what a time shift of the source would change): a significant shift is an unmodelled latency.
* attitude model (attitude sources): the attitude residuals regressed on sin and cos of the estimated roll,
  pitch and yaw: a constant-offset (euler) model fitted to a misaligned sensor, or the reverse, leaves
  residuals that follow the attitude.

Besides, for multiple shooting, the whitened continuity defects (rotation, velocity, position blocks): each
block's chi-square over its 3 L degrees of freedom, against the same [1/1.5^2, 1.5^2] band (the IMU noise
densities off by more than 1.5x, or biases that drift); and the IMU biases against what a MEMS IMU can have
(an accelerometer bias of 2 m/s^2 or a gyro bias of 0.2 rad/s means a frame or sign error, not a bias).

Every test has a p-value; the fit fails when any is below ``ALPHA`` / (number of tests) (Bonferroni: a
right fit fails about 1 % of the time). The whole fit's chi-square is reported beside them.

Each failing test names its cause and remedy in words, and where the remedy's first step is a setting,
also as data (``Test.fix``: flat configuration keys and values); ``remedies.first_fix`` picks the first
that changes a given configuration, which a user or a script can apply and refit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy import special

from .coloured import autocorrelation, truncation_lag
from .frames import euler_from_R
from .kinematics import Trajectory, states_at
from .measurements import Measurement
from .remedies import NOISE_FIX, WALK_FIX, bias_fix, bias_key, delay_key, sigma_key, subject
from .weighting import consistency

__all__ = ['ALPHA', 'HONEST_FACTOR', 'FitQuality', 'assess']

#: Family-wise false-alarm probability of the gate for a fit whose residuals are the assumed noise.
ALPHA = 0.01
#: Error bars off by more than this factor (residual scale, defect scale) fail the fit: the design's bar
#: for honest error bars (Monte Carlo spread within 1.5x of the reported sigma).
HONEST_FACTOR = 1.5
#: Largest plausible constant biases of a MEMS IMU (consumer parts: +-50 mg, +-3 deg/s); beyond them
#: the "bias" is a frame, sign or unit error of the IMU topic.
PLAUSIBLE_ACCEL_BIAS = 2.0  # m/s^2
PLAUSIBLE_GYRO_BIAS = 0.2  # rad/s
_MIN_SAMPLES = 8
#: s: the diagnostics (delay, attitude model) test what the residuals follow beyond a quadratic trend per
#: piece of this length (or of a segment of multiple shooting, if longer: its defects restart the drift;
#: shorter pieces would hide what a wrong model leaves over a turn): slow
#: drift (integrated IMU noise, wandering GNSS errors) correlates with any slowly varying quantity, and is
#: judged by the scale test instead.
TREND_PIECE = 10.0
#: Which failing test names the cause: the specific diagnostics first (a delay or a wrong attitude model
#: also inflates the residuals and the defects), the generic symptoms last.
CAUSE_ORDER = ('delay', 'attitude_model', 'imu_biases', 'imu_noise', 'bias', 'defects', 'holdout', 'scale')


@dataclass
class Test:
    """One statistic against its sampling distribution: p-value of the deviation the gate looks for."""

    name: str  # one of CAUSE_ORDER
    subject: str  # the component, source or defect block
    value: float  # the statistic in its natural unit (rms/sigma, mean/sigma, s, ...)
    p_value: float
    cause: str = ''
    remedy: str = ''
    drift: bool = False  # the residuals wander slowly: the trajectory cannot follow the IMU drift
    #: the remedy's first step as flat configuration keys and values (flag lists: the components to turn
    #: on); {} where the remedy needs a person (a frame, a mounting, the source itself)
    fix: dict[str, Any] = field(default_factory=dict)
    fallback: dict[str, Any] = field(default_factory=dict)  # the next step where ``fix`` is in effect


@dataclass
class FitQuality:
    """The gate's verdict: passed, the tests, per component statistics and the failing tests' causes."""

    passed: bool
    tests: list[Test]
    components: dict[str, dict] = field(default_factory=dict)
    defects: dict[str, dict] = field(default_factory=dict)
    chi2_per_dof: float = 1.0
    threshold: float = ALPHA
    holdout: dict = field(default_factory=dict)  # ``core.holdout.HoldoutResult.as_dict`` where it ran

    @property
    def failed(self) -> list[Test]:
        """The failing tests, the most specific cause first (``CAUSE_ORDER``), then by p-value."""
        failing = (t for t in self.tests if t.p_value < self.threshold)
        return sorted(failing, key=lambda t: (_rank(t), t.p_value))

    @property
    def drift(self) -> bool:
        """Whether the failing tests say the trajectory cannot follow the IMU drift, so that shorter
        segments may help: a drift symptom (residuals that wander, defects beyond the IMU noise, a failed
        hold-out), and no specific cause (a delay, a wrong attitude model or frame) that shorter segments
        would only hide."""
        failed = self.failed
        specific = any(t.name in ('delay', 'attitude_model', 'imu_biases') for t in failed)
        # white residuals uniformly too large: the sigma is too small, which inflates the defects too
        sigma_too_small = any(t.name == 'scale' and not t.drift and t.value > 1.0 for t in failed)
        return not specific and any(t.drift and not (t.name == 'defects' and sigma_too_small) for t in failed)

    @property
    def worst(self) -> Test | None:
        failed = self.failed
        return failed[0] if failed else None

    def reassign(self, test: Test, cause: str, drift: bool) -> None:
        """Another reading of a failing test (after a check the gate alone cannot make): its cause,
        and whether it is a drift symptom; as such it ranks with the scale tests."""
        test.cause, test.drift = cause, drift
        test.remedy = ('use shorter segments (segments.length) or segments.bias_model: random_walk' if drift
                       else test.remedy)
        test.fix = dict(WALK_FIX) if drift else test.fix
        test.name = 'scale' if drift else test.name

    @property
    def fixes(self) -> list[dict[str, Any]]:
        """The failing tests' fixes and fallbacks (``Test.fix``) in the order of ``failed``, each once."""
        out: list[dict[str, Any]] = []
        for fix in (f for t in self.failed for f in (t.fix, t.fallback)):
            if fix and fix not in out:
                out.append(dict(fix))
        return out

    def message(self) -> str:
        """One line: passed, or the worst failing test with its cause and remedy."""
        worst = self.worst
        if worst is None:
            return f'fit quality: the residuals fit the assumed noise ({len(self.tests)} tests)'
        more = len(self.failed) - 1
        also = f' ({more} more failing test{"s" if more > 1 else ""})' if more > 0 else ''
        return f'poor fit: {worst.cause}; {worst.remedy}{also}'

    def as_dict(self) -> dict:
        """JSON-able: passed, worst, causes, remedy, the per-component and defect statistics, the tests."""
        worst = self.worst
        return {
            'passed': self.passed,
            'worst': worst.subject if worst else '',
            'causes': [f'{t.subject}: {t.cause}' for t in self.failed],
            'remedy': worst.remedy if worst else '',
            'fixes': self.fixes,
            'message': self.message(),
            'threshold': self.threshold,
            'chi2_per_dof': self.chi2_per_dof,
            'components': self.components,
            'defects': self.defects,
            'holdout': self.holdout,
            'tests': [{'name': t.name, 'subject': t.subject, 'value': t.value, 'p_value': t.p_value}
                      for t in self.tests],
        }


def _rank(test: Test) -> float:
    """Where a failing test stands in ``CAUSE_ORDER``. A gross IMU 'bias' (twice the plausible size)
    explains everything else and goes first; a 'delay' beyond half a second is no latency but a symptom
    of a gross misfit and goes after the biases; residuals uniformly too large but white say the sigma
    is wrong, and go before the defects (which a too-small sigma also inflates), drifting ones after."""
    rank = CAUSE_ORDER.index(test.name) if test.name in CAUSE_ORDER else len(CAUSE_ORDER)
    if test.name == 'imu_biases' and test.value >= 2.0:
        return -1
    if test.name == 'delay' and abs(test.value) > 0.5:
        return CAUSE_ORDER.index('bias')
    if test.name == 'scale' and not test.drift:
        return CAUSE_ORDER.index('defects') - 0.5
    return rank


# --------------------------------------------------------------------------------------------------
# Sampling distributions


def _chi2_sf(x: float, dof: float) -> float:
    """P(chi-square(dof) >= x)."""
    return float(special.gammaincc(0.5 * dof, 0.5 * x)) if dof > 0 else 1.0


def _chi2_cdf(x: float, dof: float) -> float:
    return float(special.gammainc(0.5 * dof, 0.5 * x)) if dof > 0 else 1.0


def _two_sided(t: float) -> float:
    """P(|N(0, 1)| >= |t|)."""
    return float(2.0 * special.ndtr(-abs(t)))


def scale_p_values(ms: float, n_eff: float) -> tuple[float, float]:
    """p-values that the true variance ratio exceeds HONEST_FACTOR^2 (too high) or is below its inverse
    (too low), given the mean square ``ms`` of n_eff effective samples (n_eff ms ~ ratio chi2(n_eff))."""
    band = HONEST_FACTOR ** 2
    return _chi2_sf(n_eff * ms / band, n_eff), _chi2_cdf(n_eff * ms * band, n_eff)


@dataclass
class _Colour:
    rho: np.ndarray  # rho_1 .. rho_L
    n: int

    @property
    def mean_factor(self) -> float:  # variance of the mean relative to white
        k = np.arange(1, self.rho.size + 1)
        return max(1.0 + 2.0 * float(np.sum((1.0 - k / self.n) * self.rho)), 1.0 / self.n)

    @property
    def square_factor(self) -> float:  # variance of the mean square relative to white
        return 1.0 + 2.0 * float(np.sum(self.rho ** 2))


def _colour(z: np.ndarray, mask: np.ndarray) -> _Colour:
    """The autocorrelation of the residuals about their mean (an offset is the bias test's, not colour)
    up to its truncation lag, over the valid samples' own sequence."""
    mean = float(np.mean(z[mask])) if mask.any() else 0.0
    R = autocorrelation(np.where(mask, z - mean, 0.0), mask)
    n = int(mask.sum())
    lag = truncation_lag(R, n)
    rho = R[1:lag + 1] / R[0] if R[0] > 0 else np.zeros(0)
    return _Colour(rho, n)


# --------------------------------------------------------------------------------------------------
# The tests


@dataclass
class SourceResiduals:
    """One weighted measurement as fitted: residuals r (M, d) in internal axes, the sigma used per sample
    (M, d) (0 = not fitted), robust factors u (M, d) (1 without), sample times (M,) s from the window
    start, its delay column -H x_dot (M, d) (None: not computable or the delay is estimated) and the
    leverages of its rows (M, d) (None: taken as 0)."""

    measurement: Measurement
    r: np.ndarray
    sigma: np.ndarray
    factor: np.ndarray
    t: np.ndarray
    delay_column: np.ndarray | None = None
    leverage: np.ndarray | None = None  # (M, d): the share of each residual's variance the fit absorbed
    sigma_config: np.ndarray | None = None  # (M, d): the configured sigma where noise is estimated
    trend_piece: float = TREND_PIECE  # s: the diagnostics look beyond a quadratic trend per piece


def _component_tests(src: SourceResiduals, kappa: float, components: dict, tests: list[Test]) -> None:
    m = src.measurement
    for j, label in enumerate(m.labels):
        mask = src.sigma[:, j] > 0
        if mask.sum() < _MIN_SAMPLES:
            continue
        sign = m.public_signs[j] if m.public_signs else 1.0
        z = np.where(mask, sign * src.r[:, j] / np.where(mask, src.sigma[:, j], 1.0), 0.0)
        u = np.where(mask, src.factor[:, j], 0.0)
        n = int(mask.sum())
        colour = _colour(z, mask)
        h = 0.0 if src.leverage is None else float(np.mean(np.clip(src.leverage[mask, j], 0.0, 1.0 - 1e-9)))
        ms = float(np.sum(u * z * z) / max(kappa * np.sum(u), 1e-300)) / (1.0 - h)  # E = 1 - h: the fit
        # absorbs the leverage of every row (its parameters follow part of the noise)
        mean = float(np.sum(u * z) / max(np.sum(u), 1e-300))
        n_eff_ms = n / colour.square_factor
        n_eff_mean = n / colour.mean_factor
        rms = math.sqrt(ms)
        high, low = scale_p_values(ms, n_eff_ms)
        lag1 = float(colour.rho[0]) if colour.rho.size else 0.0
        components[label] = {'samples': n, 'rms_sigma': rms, 'mean_sigma': mean, 'whiteness': n_eff_mean / n,
                             'lag1': lag1, 'correlation_lag': int(colour.rho.size), 'p_scale': min(high, low)}
        key = sigma_key(m)
        configured = None if src.sigma_config is None else src.sigma_config[:, j]
        if configured is not None and not np.allclose(configured[mask], src.sigma[mask, j]):
            # solver.noise estimated: the configured sigma is what the source was expected to do, so
            # residuals far above it still fail; below it is no fault (receivers report pessimistically).
            zc = z * src.sigma[:, j] / np.where(mask, configured, 1.0)
            ms_config = float(np.sum(u * zc * zc) / max(kappa * np.sum(u), 1e-300)) / (1.0 - h)
            high = scale_p_values(ms_config, n_eff_ms)[0]
            ratio = math.sqrt(ms_config)
            components[label]['rms_configured_sigma'] = ratio
            tests.append(Test('scale', label, ratio, high,
                              f'{label} residuals are {ratio:.3g} times the configured sigma (the estimated '
                              'one follows them)',
                              'the model does not follow the data (or the source is worse than configured): '
                              'see the other tests; try shorter segments or check the source', drift=True,
                              fix=dict(WALK_FIX)))
        elif high <= low:
            slow = colour.rho.size > 0 and n_eff_mean < 0.2 * n
            if slow:
                cause = (f'{label} residuals are {rms:.3g} sigma and wander slowly (correlated over '
                         f'{colour.rho.size} samples)')
                remedy = ('the trajectory cannot follow the IMU drift or a bias drifts: use shorter segments '
                          '(segments.length) or segments.bias_model: random_walk, or check the source')
            else:
                cause = f'{label} residuals are {rms:.3g} times the sigma the fit assumed'
                remedy = f'the sigma is too small: raise {key} or set solver.noise: estimated'
            tests.append(Test('scale', label, rms, high, cause, remedy, drift=slow,
                              fix=dict(WALK_FIX if slow else NOISE_FIX)))
        else:
            tests.append(Test('scale', label, rms, low, f'{label} residuals are only {rms:.3g} sigma',
                              f'the sigma is too large (pessimistic error bars, wrong weighting): lower '
                              f'{key} or set solver.noise: estimated', fix=dict(NOISE_FIX)))
        t_mean = mean / math.sqrt(max(ms, 1e-300) / n_eff_mean)
        components[label]['p_bias'] = _two_sided(t_mean)
        tests.append(Test('bias', label, mean, _two_sided(t_mean),
                          f'{label} has a mean residual of {mean:+.3g} sigma ({t_mean:+.1f} standard errors)',
                          f'an unmodelled offset: estimate it ({bias_key(m)}) or check the lever arm and '
                          'the frame of the source', fix=bias_fix(m, j)))




def detrended(t: np.ndarray, Z: np.ndarray, mask: np.ndarray, piece: float = TREND_PIECE) -> np.ndarray:
    """The columns of Z (M, c) minus their least-squares quadratic in time over each ``piece`` s
    (valid samples ``mask`` only; others 0)."""
    out = np.zeros_like(Z)
    if not mask.any():
        return out
    t0 = t[mask].min()
    index = np.floor((t - t0) / piece).astype(int)
    for k in np.unique(index[mask]):
        rows = np.flatnonzero(mask & (index == k))
        if rows.size < 4:
            continue
        tau = (t[rows] - t[rows].mean()) / piece
        B = np.column_stack([np.ones(rows.size), tau, tau * tau])
        coef, *_ = np.linalg.lstsq(B, Z[rows], rcond=None)
        out[rows] = Z[rows] - B @ coef
    return out


def _regression(z: np.ndarray, X: np.ndarray, mask: np.ndarray, inflation: float) -> tuple[np.ndarray, float]:
    """Weighted least squares of z on the columns of X over the valid samples: (coefficients, the
    chi-square of the fitted part divided by the colour inflation)."""
    Xm, zm = X[mask], z[mask]
    if Xm.shape[0] <= Xm.shape[1]:
        return np.zeros(X.shape[1]), 0.0
    coef, *_ = np.linalg.lstsq(Xm, zm, rcond=None)
    fitted = Xm @ coef
    resid = zm - fitted
    s2 = max(float(resid @ resid) / (zm.size - Xm.shape[1]), 1e-300)
    return coef, float(fitted @ fitted) / (s2 * inflation)


def _delay_test(src: SourceResiduals, tests: list[Test]) -> None:
    """The residuals of all components of one source regressed on its delay column."""
    m = src.measurement
    if src.delay_column is None:
        return
    used = src.sigma > 0
    sig = np.where(used, src.sigma, 1.0)
    z = np.where(used, src.r / sig, 0.0)
    x = np.where(used, src.delay_column / sig, 0.0)
    cols = [j for j in range(z.shape[1]) if used[:, j].sum() >= _MIN_SAMPLES]
    if not cols:
        return
    for j in cols:
        both = detrended(src.t, np.column_stack([z[:, j], x[:, j]]), used[:, j] & np.isfinite(x[:, j]),
                         src.trend_piece)
        z[:, j], x[:, j] = both[:, 0], both[:, 1]
    zc, xc = z[:, cols].ravel(), x[:, cols].ravel()
    valid = used[:, cols].ravel() & np.isfinite(xc) & np.isfinite(zc)
    if np.sum(xc[valid] ** 2) <= 0:
        return
    inflation = max(_colour(z[:, j], used[:, j]).mean_factor for j in cols)
    coef, chi2 = _regression(zc, xc[:, None], valid, inflation)
    tau = -float(coef[0])  # r(0) = r(tau) - tau d eps/d tau: the coefficient is minus the delay
    tests.append(Test('delay', subject(m), tau, _chi2_sf(chi2, 1),
                      f'{subject(m)} residuals follow the state rates: an unmodelled time delay of about '
                      f'{tau:+.3g} s (> 0: the stamps are late)',
                      f'estimate it ({delay_key(m)}: true) or correct the stamps',
                      fix={delay_key(m): True}))


def _attitude_model_test(src: SourceResiduals, traj: Trajectory, tests: list[Test]) -> None:
    m = src.measurement
    if m.kind not in ('euler', 'misalignment', 'imu_orientation'):
        return
    st = states_at(traj, np.clip(src.t, traj.t[0], traj.t[-1]))
    e = euler_from_R(st.R)  # theta, phi, psi
    basis = np.column_stack([np.sin(e[:, 0]), np.cos(e[:, 0]), np.sin(e[:, 1]), np.cos(e[:, 1]),
                             np.sin(e[:, 2]), np.cos(e[:, 2]), np.ones(e.shape[0])])  # the last: no test
    chi2_total, dof = 0.0, 0
    for j in range(src.r.shape[1]):
        mask = src.sigma[:, j] > 0
        if mask.sum() < 4 * basis.shape[1]:
            continue
        z = np.where(mask, src.r[:, j] / np.where(mask, src.sigma[:, j], 1.0), 0.0)
        X = basis[:, :-1][:, np.ptp(basis[mask, :-1], axis=0) > 1e-3]
        if X.shape[1] < 1:
            continue
        both = detrended(src.t, np.column_stack([z, X]), mask, src.trend_piece)
        z, X = both[:, 0], both[:, 1:]
        _, chi2 = _regression(z, X, mask, _colour(z, mask).mean_factor)
        chi2_total += chi2
        dof += X.shape[1]
    if dof == 0:
        return
    other = 'euler' if m.kind != 'euler' else 'misalignment'
    if m.name == 'pose':
        remedy, fix = f'try pose.attitude_model: {other}', {'pose.attitude_model': other}
    else:  # an imu_orientation source has the misalignment model only
        remedy, fix = 'try it as /pose with pose.attitude_model: euler', {}
    tests.append(Test('attitude_model', subject(m), chi2_total / dof, _chi2_sf(chi2_total, dof),
                      f'{subject(m)} residuals follow the attitude itself',
                      f'the attitude model does not fit the sensor: {remedy}, or check its mounting',
                      fix=fix))


_DEFECT_BLOCKS = (('rotation', slice(0, 3), 'imu.gyro_noise_density'),
                  ('velocity', slice(3, 6), 'imu.accel_noise_density'),
                  ('position', slice(6, 9), 'imu.accel_noise_density'))


def _defect_tests(defects: np.ndarray, leverage: np.ndarray | None, out: dict, tests: list[Test]) -> None:
    """Whitened continuity defects (L, 9): each block's chi-square against its expectation, 3 L minus
    the leverages of its rows (what the fitted states at both ends absorb)."""
    h = np.zeros_like(defects) if leverage is None else np.clip(leverage, 0.0, 1.0 - 1e-9)
    for name, cols, key in _DEFECT_BLOCKS:
        d = defects[:, cols]
        dof = float(np.sum(1.0 - h[:, cols]))
        ms = float(np.sum(d * d)) / max(dof, 1e-9)
        high, low = scale_p_values(ms, dof)
        out[name] = {'links': int(defects.shape[0]), 'rms': math.sqrt(ms), 'p_scale': min(high, low)}
        rms = math.sqrt(ms)
        if high <= low:
            tests.append(Test('defects', f'defects.{name}', rms, high,
                              f'the {name} continuity defects are {rms:.3g} times their expected size',
                              f'the IMU biases drift, or its noise is larger than {key} says: set '
                              f'segments.bias_model: random_walk, or raise {key} (or leave it 0 to have it '
                              'estimated)',
                              drift=True, fix=dict(WALK_FIX), fallback={key: 0.0}))
        else:
            tests.append(Test('defects', f'defects.{name}', rms, low,
                              f'the {name} continuity defects are only {rms:.3g} of their expected size',
                              f'the IMU is quieter than {key} says: lower it (or leave it 0 to have it '
                              'estimated)', fix={key: 0.0}))


class FittedSources(Protocol):
    """What ``attitude_f_test`` reads of an estimate (``results.Estimate``, which imports this module)."""

    def _fitted_sources(self) -> Sequence[SourceResiduals]: ...


def attitude_f_test(now: FittedSources, then: FittedSources) -> tuple[float, float, float]:
    """(p-value that ``then`` fits the /pose attitude better than ``now``, the mean squares of both):
    the F test of the attitude residuals' mean squares in configured sigmas, each with the effective
    sample size of its own autocorrelation (``results.Estimate`` arguments)."""

    def mean_square(est: FittedSources) -> tuple[float, float]:
        total, n_eff = 0.0, 0.0
        for src in est._fitted_sources():
            if src.measurement.name != 'pose' or src.measurement.kind == 'position':
                continue
            for j in range(src.r.shape[1]):
                mask = src.sigma[:, j] > 0
                if mask.sum() < _MIN_SAMPLES:
                    continue
                z = np.where(mask, src.r[:, j] / np.where(mask, src.sigma[:, j], 1.0), 0.0)
                total += float(np.sum(z[mask] ** 2))
                n_eff += mask.sum() / _colour(z, mask).square_factor
        return total / max(n_eff, 1e-300) * n_eff, n_eff

    a, na = mean_square(now)
    b, nb = mean_square(then)
    if na <= 0 or nb <= 0 or b <= 0:
        return 1.0, a, b
    ratio = (a / na) / (b / nb)
    return float(special.fdtrc(na, nb, ratio)), a / na, b / nb


def _imu_noise_tests(fitted: dict[str, tuple[float, float, float]], tests: list[Test]) -> None:
    """IMU noise the continuity defects asked for against what the samples show (an upper bound for
    white noise): triad -> (PSD from the defects, its standard error, the samples' PSD)."""
    units = {'gyro': 'rad/s/sqrt(Hz)', 'accel': 'm/s^2/sqrt(Hz)'}
    for triad, (psd, se, samples) in fitted.items():
        if not (np.isfinite(se) and se > 0 and samples > 0):
            continue
        z = (psd - HONEST_FACTOR ** 2 * samples) / se
        ratio = math.sqrt(psd / samples)
        key = f'imu.{triad}_noise_density'
        tests.append(Test('imu_noise', triad, ratio, float(special.ndtr(-z)),
                          f'the continuity defects need {triad} noise of {math.sqrt(psd):.3g} '
                          f'{units[triad]}, {ratio:.3g} times what the samples show '
                          f'({math.sqrt(samples):.3g})',
                          'the IMU errors are not white noise and constant biases: clipping or saturation '
                          f'(imu.{triad}_range), drifting biases (shorter segments, random-walk biases), a '
                          f'scale or frame error; or give {key}', drift=True, fix=dict(WALK_FIX)))


def _imu_bias_test(public: dict[str, float], errors: dict[str, float], tests: list[Test]) -> None:
    """The estimated IMU biases against what a MEMS IMU can have: significantly beyond it (by more than
    the bias's own standard error says) is a frame, sign or unit error; a bias the flight does not
    determine (a short window) is the identifiability check's matter, not this one's."""
    worst, p_value, what = 0.0, 1.0, ''
    limits = (('accel', PLAUSIBLE_ACCEL_BIAS, 'm/s^2'), ('gyro', PLAUSIBLE_GYRO_BIAS, 'rad/s'))
    for triad, limit, unit in limits:
        for axis in 'xyz':
            name = f'{triad}_bias_{axis}'
            value, se = abs(public.get(name, 0.0)), max(errors.get(name, 0.0), 1e-300)
            p_value = min(p_value, float(special.ndtr(-(value - limit) / se)))
            if value / limit > worst:
                worst = value / limit
                what = f'{"accelerometer" if triad == "accel" else "gyro"} bias {value:.3g} {unit}'
    if worst == 0.0:
        return
    tests.append(Test('imu_biases', 'imu', worst, p_value,
                      f'the estimated {what} is beyond what a MEMS IMU has',
                      'the IMU frame, sign or units look wrong: /imu must be body FLU with +9.81 m/s^2 on z '
                      'at rest (PX4 and ArduPilot log FRD), rates in rad/s'))


def assess(sources: Sequence[SourceResiduals], traj: Trajectory, public: dict[str, float],
           defects: np.ndarray | None = None, robust: tuple[str, float] = ('none', 0.0),
           defect_leverages: np.ndarray | None = None,
           imu_noise: dict[str, tuple[float, float, float]] | None = None,
           errors: dict[str, float] | None = None, extra: Sequence[Test] = ()) -> FitQuality:
    """Run every test on one estimate (module docstring); ``robust``: (function, tuning) of
    ``solver.robust`` for the consistency of robust-weighted mean squares; ``imu_noise``: the PSDs the
    defects gave where they were estimated, triad -> (PSD, standard error, the samples' PSD); ``errors``:
    the public standard errors of the parameters (for the IMU biases' plausibility); ``extra``: tests
    made outside the residuals (``core.holdout``)."""
    kappa = consistency(*robust) if robust[0] != 'none' else 1.0
    tests: list[Test] = []
    components: dict[str, dict] = {}
    total, count = 0.0, 0.0
    for src in sources:
        _component_tests(src, kappa, components, tests)
        _delay_test(src, tests)
        _attitude_model_test(src, traj, tests)
        used = src.sigma > 0
        total += float(np.sum((src.r[used] / src.sigma[used]) ** 2))
        count += float(used.sum()) - (0.0 if src.leverage is None else float(np.sum(src.leverage[used])))
    defect_stats: dict[str, dict] = {}
    if defects is not None and defects.size:
        _defect_tests(defects, defect_leverages, defect_stats, tests)
    _imu_noise_tests(imu_noise or {}, tests)
    _imu_bias_test(public, errors or {}, tests)
    tests.extend(extra)
    threshold = ALPHA / max(len(tests), 1)
    passed = all(t.p_value >= threshold for t in tests)
    return FitQuality(passed, tests, components, defect_stats, total / max(count, 1.0), threshold)
