"""What an estimate gives back: smoothed states, parameters with error bars, residuals, wind.

``Estimate`` holds the converged problem in internal axes and converts to ROS frames on the way out
(``outputs()`` -> ``records.OutputSeries``); nothing here imports ROS.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .error_bars import state_covariance
from .fit_quality import TREND_PIECE, FitQuality, SourceResiduals, Test, assess
from .frames import ENU_FROM_NED, FLU_FROM_FRD, euler_from_R, ros_quaternion_from_R_nb, skew
from .holdout import HoldoutResult
from .kinematics import states_at
from .linalg import conditioning
from .measurements import AirDataMeasurement
from .options import plausible_magnitude, setting
from .problem import Problem
from .records import BiasEstimate, OdometrySeries, OutputSeries, ParameterRow, WindSeries
from .remedies import first_fix
from .solution import Solution, Uncertainty
from .solver import CONVERGED, CREEPING_FALL, NOT_CONVERGED, POOR_FIT, recent_fall
from .summary import FitSummary
from .weighting import Reweighting

__all__ = ['Estimate', 'display_value', 'fit_summary', 'format_parameter_table', 'truth_error']

_BLOCK_TO_ENU = np.zeros((6, 9))
_BLOCK_TO_ENU[0:3, 6:9] = ENU_FROM_NED  # position
_BLOCK_TO_ENU[3:6, 0:3] = ENU_FROM_NED  # rotation about the fixed axes


def _selected(A: np.ndarray, P: np.ndarray) -> np.ndarray:
    """A P_n A^T (N, m, m) for stacked P (N, k, k) and A (m, k) a signed selection (one +-1 per row,
    as ``_BLOCK_TO_ENU``): an indexing, several times faster than N small matrix products."""
    rows, cols = np.nonzero(A)
    assert np.array_equal(rows, np.arange(A.shape[0])), 'not a signed selection'
    sign = A[rows, cols]
    return P[:, cols[:, None], cols[None, :]] * np.outer(sign, sign)


class Estimate:
    """The result of ``core.estimator.estimate``."""

    def __init__(self, problem: Problem, solution: Solution, unc: Uncertainty):
        self.problem = problem
        self.solution = solution
        self.uncertainty = unc
        ev = solution.evaluation
        self.values = ev.values
        self.trajectory = ev.traj
        T = problem.layout.public_jacobian(self.values)[:, problem.layout.free]
        self.public_covariance = T @ unc.covariance @ T.T
        self.public_covariance_cramer_rao = T @ unc.cramer_rao @ T.T
        coloured = unc.coloured if unc.coloured is not None else np.zeros_like(unc.cramer_rao)
        self.public_covariance_coloured = T @ coloured @ T.T
        self._fit_quality: FitQuality | None = None
        self.holdout: tuple[Test, HoldoutResult] | None = None  # ``core.holdout``, where it ran

    def set_holdout(self, check: tuple[Test, HoldoutResult] | None) -> None:
        """The hold-out check's test and figures, judged with the gate's other tests from now on."""
        self.holdout = check
        self._fit_quality = None

    @property
    def status(self) -> str:
        """One of ``solver.STATUSES``: the solver's, except that a converged fit the gate rejects is
        ``poor_fit`` (``core.fit_quality``)."""
        if self.solution.status == CONVERGED and not self.fit_quality().passed:
            return POOR_FIT
        return self.solution.status

    @property
    def converged(self) -> bool:
        """Converged and the residuals fit the assumed noise: the answer is to be trusted."""
        return self.status == CONVERGED

    @property
    def message(self) -> str:
        if self.status == POOR_FIT:
            return f'{self.solution.message}, but {self.fit_quality().message()}'
        return self.solution.message

    def fit_quality(self) -> FitQuality:
        """The fit-quality gate's verdict on this estimate (computed once)."""
        if self._fit_quality is None:
            sol = self.solution
            self._fit_quality = assess(self._fitted_sources(), self.trajectory, self.parameter_values(),
                                       sol.defects, self._robust(), sol.defect_leverages, sol.imu_noise_fit,
                                       self.standard_errors(),
                                       extra=[self.holdout[0]] if self.holdout else [])
            if self.holdout:
                self._fit_quality.holdout = self.holdout[1].as_dict()
        return self._fit_quality

    def _robust(self) -> tuple[str, float]:
        rw = self.solution.reweighting
        return ('none', 0.0) if rw is None or rw.function == 'none' else (rw.function, rw.tuning)

    def _fitted_sources(self) -> list[SourceResiduals]:
        """Every weighted measurement as fitted: residuals, the sigma the fit used per sample (configured,
        or estimated), robust factors, times, delay columns."""
        sol, out = self.solution, []
        rw = sol.reweighting
        times = sol.sample_times or [m.t for m in self.problem.measurements]
        columns = sol.delay_columns or [None] * len(self.problem.measurements)
        lev: list[np.ndarray | None] = [*sol.leverages] or [None] * len(self.problem.measurements)
        starts = np.asarray(sol.segment_starts)
        piece = TREND_PIECE
        if starts.size > 1:  # at least a segment: its defects restart the drift
            piece = max(piece, float(np.median(np.diff(self.problem.t[starts]))))
        for k, (m, term) in enumerate(zip(self.problem.measurements, sol.evaluation.terms)):
            base = term.weight if rw is None else rw.sources[k].base
            scale = np.ones(base.shape[1]) if rw is None else rw.sources[k].variance_scale
            factor = np.ones_like(base) if rw is None or rw.function == 'none' else rw.sources[k].factor
            with np.errstate(divide='ignore'):
                sigma = np.where(base > 0, np.sqrt(scale / np.where(base > 0, base, 1.0)), 0.0)
                configured = np.where(base > 0, np.sqrt(1.0 / np.where(base > 0, base, 1.0)), 0.0)
            out.append(SourceResiduals(m, term.r, sigma, factor, times[k], columns[k], lev[k], configured,
                                       piece))
        return out

    @property
    def t(self) -> np.ndarray:
        """Absolute IMU sample times (s) of the estimated window."""
        return self.problem.t + self.problem.t_origin

    def parameter_values(self) -> dict[str, float]:
        """Public value of every parameter (ROS frames and units)."""
        return self.problem.layout.public_values(self.values)

    def standard_errors(self, cramer_rao: bool = False, coloured: bool = False) -> dict[str, float]:
        """Public standard error of every parameter; 0 for fixed ones. Default: the reported ones
        (solver.uncertainty); cramer_rao: the paper's bound; coloured: that bound corrected for the
        residual autocorrelation (``core.coloured``)."""
        cov = self.public_covariance
        if cramer_rao or coloured:
            cov = self.public_covariance_cramer_rao if cramer_rao else self.public_covariance_coloured
        free = set(self.problem.layout.free_names)
        return {s.name: (float(math.sqrt(max(cov[i, i], 0.0))) if s.name in free else 0.0)
                for i, s in enumerate(self.problem.layout.specs)}

    def correlation(self) -> tuple[list[str], np.ndarray]:
        """Names and correlation matrix of the free parameters."""
        layout = self.problem.layout
        rows = [i for i, s in enumerate(layout.specs) if s.name in set(layout.free_names)]
        cov = self.public_covariance[np.ix_(rows, rows)]
        d = np.sqrt(np.maximum(np.diag(cov), 1e-300))
        return [layout.specs[i].name for i in rows], cov / d[:, None] / d[None, :]

    def parameter_rows(self, truth: dict[str, float] | None = None) -> list[ParameterRow]:
        values, se, se_cr = self.parameter_values(), self.standard_errors(), self.standard_errors(True)
        se_col = self.standard_errors(coloured=True)
        free = set(self.problem.layout.free_names)
        return [ParameterRow(s.name, values[s.name], se[s.name], s.unit, s.name in free, se_cr[s.name],
                             None if truth is None else truth.get(s.name), se_col[s.name])
                for s in self.problem.layout.specs]

    def residual_statistics(self) -> dict[str, dict[str, float]]:
        """Per measured component: rms residual, its mean (sign of the ROS component: up, pitch, left,
        ...), its configured sigma and the number of weighted samples (configured weights); with
        ``solver.noise: estimated`` also ``sigma_estimated``, with ``solver.robust`` also
        ``down_weighted`` (robust factor below 0.5), ``rejected`` (factor 0) and ``robust_scale``
        (the robust scale, in configured sigmas)."""
        out = {}
        rw = self.solution.reweighting
        for k, (m, term) in enumerate(zip(self.problem.measurements, self.solution.evaluation.terms)):
            # The configured weights of the samples fitted (multiple shooting with manoeuvre windows fits
            # only those inside the windows; term.weight is the weight used, robust and noise included).
            base = term.weight if rw is None else rw.sources[k].base
            for j, label in enumerate(m.labels):
                w = base[:, j]
                if not (w > 0).any():
                    continue
                r = term.r[w > 0, j] * (m.public_signs[j] if m.public_signs else 1.0)
                sigma = float(1.0 / np.sqrt(w[w > 0].max()))
                out[label] = {'rms': float(np.sqrt(np.mean(r**2))), 'mean': float(np.mean(r)),
                              'sigma': sigma, 'samples': int(r.size)}
                if rw is not None:
                    out[label].update(_reweighting_statistics(rw, k, j, sigma))
        return out

    def robust_weights(self) -> dict[str, dict[str, np.ndarray]]:
        """Per fitted component, with ``solver.robust``: ``t`` (absolute s) and ``factor`` (the final
        robust factor in [0, 1] of each weighted sample; weight used = factor / sigma^2)."""
        rw = self.solution.reweighting
        if rw is None or rw.function == 'none':
            return {}
        out = {}
        times = rw.times or [m.t for m in self.problem.measurements]
        for m, src, t in zip(self.problem.measurements, rw.sources, times):
            for j, label in enumerate(m.labels):
                mask = src.mask[:, j]
                if mask.any() and src.robust:
                    out[label] = {'t': t[mask] + self.problem.t_origin, 'factor': src.factor[mask, j]}
        return out

    def measured_components(self) -> dict[str, dict]:
        """Per fitted component (sigma > 0): its sigma (m, rad or m/s), source and zero-weight spans.

        ``zero_weight``: [start, end] pairs, absolute s on the header-stamp clock, of the runs of samples
        that got no weight (zero-weight windows; euler attitude beyond 85 deg pitch).
        """
        out = {}
        for m in self.problem.measurements:
            for j, label in enumerate(m.labels):
                if m.sigma is None or not m.sigma[j] > 0:
                    continue
                t_abs = m.t + self.problem.t_origin
                out[label] = {'sigma': float(m.sigma[j]), 'source': m.topic,
                              'zero_weight': _runs(t_abs, m.weight[:, j] == 0)}
        return out

    def priors(self) -> dict[str, list[float]]:
        """The prior information used: name -> [value, sigma] (public units), for parameters estimated."""
        names = self.problem.layout.by_name
        return {n: [float(v), float(s)] for n, (v, s) in self.problem.options.prior.items() if n in names}

    # --- outputs in ROS frames -------------------------------------------------------------------
    def state_covariance(self) -> np.ndarray:
        """(N, 9, 9) covariance of the smoothed state error over (phi, v, p), NED, at the IMU samples
        (computed once: the odometry and the wind covariances both use it)."""
        P = getattr(self.uncertainty, 'states', None)
        if P is None:
            P = getattr(self, '_state_covariance', None)
        if P is None:
            P = state_covariance(self.problem, self.solution.evaluation, self.uncertainty)
            self._state_covariance = P
        return P

    def odometry(self) -> OdometrySeries:
        traj = self.trajectory
        P = self.state_covariance()
        pose_cov = _selected(_BLOCK_TO_ENU, P)
        Rt = np.swapaxes(traj.R, 1, 2)
        u = np.einsum('nij,nj->ni', Rt, traj.v)
        J_u = np.empty((traj.t.size, 3, 6))  # d(body velocity)/d(phi, v); position does not enter
        J_u[:, :, 0:3] = Rt @ skew(traj.v)
        J_u[:, :, 3:6] = Rt
        J_u = FLU_FROM_FRD @ J_u
        twist_cov = np.zeros((traj.t.size, 6, 6))
        twist_cov[:, 0:3, 0:3] = J_u @ P[:, :6, :6] @ np.swapaxes(J_u, 1, 2)
        twist_cov[:, 3:6, 3:6] = self._rate_covariance()
        return OdometrySeries(
            t=self.t,
            position=traj.p @ ENU_FROM_NED.T,
            orientation=ros_quaternion_from_R_nb(traj.R),
            velocity=u @ FLU_FROM_FRD.T,
            angular_velocity=traj.omega @ FLU_FROM_FRD.T,
            pose_covariance=pose_cov,
            twist_covariance=twist_cov,
        )

    def _rate_covariance(self) -> np.ndarray:
        """3x3 covariance of a bias-corrected rate sample, FLU: gyro bias error plus sample noise."""
        cov = np.zeros((3, 3))
        layout = self.problem.layout
        free = set(layout.free_names)
        idx = [i for i, s in enumerate(layout.specs) if s.block == 'gyro_bias' and s.name in free]
        if idx:
            comps = [layout.specs[i].component for i in idx]
            sub = self.public_covariance[np.ix_(idx, idx)]
            cov_frd = np.zeros((3, 3))
            cov_frd[np.ix_(comps, comps)] = sub  # sign flips cancel on the diagonal; FLU below
            cov = FLU_FROM_FRD @ cov_frd @ FLU_FROM_FRD
        noise = self.problem.options.imu.gyro_noise_density ** 2 * self.problem.imu_rate
        return cov + noise * np.eye(3)

    def wind(self) -> WindSeries | None:
        """Air-mass velocity over ground (ENU) at the air-data times: v - R u_air, with u_air the measured
        air-relative velocity corrected by the estimated air-data scale and bias (``air_velocity``).

        With wind parameters this is the estimated constant wind plus what the air data say beyond it
        (turbulence, the fit's residual); without, the air data minus the inertial velocity."""
        air = self.problem.air_data
        if air is None:
            return None
        theta = np.concatenate([self.values.blocks.get(b.key, np.zeros(b.size)) for b in air.blocks])
        t_s = np.clip(air.sample_times(theta), self.problem.t[0], self.problem.t[-1])
        st = states_at(self.trajectory, t_s)
        va = air.air_velocity(st, theta)
        Rva = np.einsum('mij,mj->mi', st.R, va)
        w = st.v - Rva
        cov = _wind_covariance(self.state_covariance(), self.problem.t, t_s, Rva, st.R,
                               _air_velocity_noise(air, theta, va))
        return WindSeries(t=air.t + self.problem.t_origin, velocity=w @ ENU_FROM_NED.T,
                          covariance=ENU_FROM_NED @ cov @ ENU_FROM_NED.T)

    def euler(self) -> np.ndarray:
        """(N, 3) the paper's (theta, phi, psi) in rad at the IMU samples."""
        return euler_from_R(self.trajectory.R)

    def biases(self) -> BiasEstimate:
        values, se = self.parameter_values(), self.standard_errors()

        def vec(names: list[str]) -> tuple[np.ndarray, np.ndarray]:
            return (np.array([values.get(n, 0.0) for n in names]), np.array([se.get(n, 0.0) for n in names]))

        accel_names = [f'accel_bias_{a}' for a in 'xyz']
        gyro_names = [f'gyro_bias_{a}' for a in 'xyz']
        if self.problem.options.pose.attitude_model == 'misalignment':
            att_names = [f'pose_misalignment_{a}' for a in 'xyz']
        else:
            att_names = ['pose_roll_bias', 'pose_pitch_bias', 'pose_yaw_bias']
        accel, accel_se = vec(accel_names)
        gyro, gyro_se = vec(gyro_names)
        att, att_se = vec(att_names)
        return BiasEstimate(float(self.t[-1]), accel, accel_se, gyro, gyro_se, att, att_se,
                            accel_cov=self._public_block(accel_names),
                            gyro_cov=self._public_block(gyro_names),
                            attitude_cov=self._public_block(att_names))

    def _public_block(self, names: list[str]) -> np.ndarray:
        """(k, k) reported covariance of these public parameters (rows and columns 0 where a name is
        fixed or absent), cross terms included."""
        layout = self.problem.layout
        free = set(layout.free_names)
        index = {s.name: i for i, s in enumerate(layout.specs) if s.name in free}
        rows = [index.get(n) for n in names]
        out = np.zeros((len(names), len(names)))
        for a, i in enumerate(rows):
            for b, j in enumerate(rows):
                if i is not None and j is not None:
                    out[a, b] = self.public_covariance[i, j]
        return 0.5 * (out + out.T)

    def _fix(self, quality: FitQuality, ident: dict) -> dict[str, Any]:
        """The first remedy as settings that change this estimate's own (``remedies.first_fix``): for
        an iteration that ran out creeping, twice the iterations, unless what still moves is a weakly
        identified parameter (a flat cost it wanders on: its remedy is a prior); else the gate's."""
        sol, options = self.solution, self.problem.options
        if sol.status == NOT_CONVERGED:
            weak = {w['name'] for w in ident['weak_parameters']}
            moving = sol.history[-1].largest_step.split('@')[0] if sol.history else ''
            creeping = len(sol.history) >= 2 and recent_fall(sol.history)[0] < CREEPING_FALL
            return ({'solver.max_iterations': 2 * options.solver.max_iterations}
                    if creeping and moving not in weak else {})
        return first_fix(quality.fixes, self._setting)

    def _setting(self, key: str) -> Any:
        """The configured value of ``key`` behind this estimate: its options, except that an IMU noise
        density estimated from the data was configured 0 (the options hold the estimate)."""
        triad = key.removeprefix('imu.').removesuffix('_noise_density')
        source = self.solution.imu_noise.get(f'{triad}_noise_from', 'config')
        if key.endswith('_noise_density') and source != 'config':
            return 0.0
        return setting(self.problem.options, key)

    def fit_summary(self) -> FitSummary:
        """The typed summary of this estimate: what the core knows of it (adapters add their own fields)."""
        sol = self.solution
        names, corr = self.correlation()
        quality = self.fit_quality()
        ident = self.identifiability()
        origin = self.problem.map_origin
        return FitSummary(
            status=self.status,
            converged=self.converged,
            solver_converged=sol.converged,
            message=self.message,
            fit_quality={**quality.as_dict(), 'fix': self._fix(quality, ident)},
            iterations=len(sol.history),
            cost=sol.evaluation.cost,
            cost_history=[h.cost for h in sol.history],
            free_parameters=len(self.problem.layout.free_names),
            imu_samples=int(self.problem.t.size),
            duration=float(self.problem.t[-1]),
            t_start=float(self.t[0]),
            t_end=float(self.t[-1]),
            uncertainty=self.problem.options.solver.uncertainty,
            robust=self.problem.options.solver.robust,
            noise=self.problem.options.solver.noise,
            coloured_lags=self._coloured_lags(),
            attitude_model=self.problem.options.pose.attitude_model,
            measured=self.measured_components(),
            priors=self.priors(),
            residuals=self.residual_statistics(),
            correlation={'names': names, 'matrix': np.round(corr, 6).tolist()},
            high_correlations=self.high_correlations(),
            condition_number=ident['condition_number'],
            weak_parameters=ident['weak_parameters'],
            dependent_parameters=ident['dependent_parameters'],
            segments=getattr(self.uncertainty, 'segment_rows', []),
            imu_noise=dict(sol.imu_noise),
            map_origin=list(origin) if origin is not None else None,
        )

    def summary(self) -> dict:
        """``fit_summary`` as the JSON dict of the boundaries (``FitSummary.as_dict``)."""
        return self.fit_summary().as_dict()

    def _coloured_lags(self) -> dict[str, int]:
        """Per fitted component: the lag (samples) at which its residual autocorrelation was truncated
        for the coloured standard errors (0 = white)."""
        ms = self.problem.measurements
        return {ms[k].labels[j]: int(lag) for k, j, lag in self.uncertainty.coloured_lags}
    def identifiability(self) -> dict:
        """How well the flight determines the parameters: ``condition_number`` of the scaled information
        matrix; ``weak_parameters`` (name, std_error, limit, reason): calibration terms whose standard
        error exceeds ``options.plausible_magnitude`` (the flight does not excite them);
        ``dependent_parameters``:
        groups along directions weaker than 1/100 of the refusal limit (solver.condition_limit)."""
        J = self.solution.evaluation.J
        names = self.problem.layout.free_names
        limit = self.problem.options.solver.condition_limit
        # Multiple shooting keeps no dense Jacobian: its marginal information on these coordinates.
        info = J.T @ J if J is not None else np.linalg.pinv(self.uncertainty.cramer_rao)
        cond, dependent = conditioning(info, names, limit / 100.0)
        se = self.standard_errors()
        weak = []
        for name in names:
            size = plausible_magnitude(name)
            if size is not None and se[name] > size:
                unit = self.problem.layout.by_name[name].unit
                unit = '' if unit in ('', '-') else f' {unit}'
                reason = (f'standard error {se[name]:.3g}{unit} exceeds {size:g}{unit}, the flight '
                          f'does not excite it; give a prior (prior.{name}: [value, sigma], the paper\'s '
                          'gamma_0 and Q = 1/sigma^2) or fix it (parameters.fixed)')
                weak.append({'name': name, 'std_error': se[name], 'limit': size, 'reason': reason})
        return {'condition_number': cond, 'weak_parameters': weak, 'dependent_parameters': dependent}

    def high_correlations(self, limit: float = 0.95) -> list[tuple[str, str, float]]:
        """Pairs of free parameters whose estimates correlate beyond ``limit`` (weakly separable)."""
        names, corr = self.correlation()
        i, j = np.triu_indices(len(names), 1)
        strong = np.abs(corr[i, j]) > limit
        return [(names[a], names[b], float(corr[a, b])) for a, b in zip(i[strong], j[strong])]

    def outputs(self, truth: dict[str, float] | None = None,
                summary: FitSummary | None = None) -> OutputSeries:
        """Everything the adapters publish, in ROS frames; ``summary``: the ``fit_summary`` with the
        adapter's own fields set (default: the core's alone), published as its ``as_dict``."""
        fit = summary if summary is not None else self.fit_summary()
        return OutputSeries(odometry=self.odometry(), wind=self.wind(), biases=self.biases(),
                            parameters=self.parameter_rows(truth), summary=fit.as_dict())


def _air_velocity_noise(air: AirDataMeasurement, theta: np.ndarray, va: np.ndarray) -> np.ndarray:
    """(M, 3, 3) covariance (body FRD) of the calibrated air-relative velocity from the air-data noise:
    J diag(sigma^2) J^T, J = d(body velocity) / d(measured components) / (1 + scale). A component with
    sigma 0 (not fitted) adds nothing: its noise is not known."""
    d = air.value.shape[1]
    b, k = theta[:d], theta[d:2 * d]
    g = (air.value - b) / (1.0 + k)
    step = 1e-6 * np.maximum(1.0, np.abs(g))
    J = np.empty((va.shape[0], 3, d))
    for j in range(d):  # central differences: body_velocity is a smooth closed form of g
        hi, lo = g.copy(), g.copy()
        hi[:, j] += step[:, j]
        lo[:, j] -= step[:, j]
        J[:, :, j] = (air.body_velocity(hi, va) - air.body_velocity(lo, va)) / (2.0 * step[:, j, None])
    J = J / (1.0 + k)[None, None, :]
    sigma = np.asarray(air.sigma if air.sigma is not None else np.zeros(d), dtype=float)[:d]
    return (J * sigma ** 2) @ np.swapaxes(J, 1, 2)


def _wind_covariance(P: np.ndarray, t_imu: np.ndarray, t_air: np.ndarray, Rva: np.ndarray, R: np.ndarray,
                     noise_body: np.ndarray) -> np.ndarray:
    """(M, 3, 3) NED covariance of w = v - R u_air at the air-data times.

    State part: dw = dv + [R u_air]x dphi (rotation errors about the fixed axes, as in P), with P at the
    nearest IMU sample; plus the air-data noise R Cov(u_air) R^T. The calibration parameters' own
    uncertainty (air-data bias, scale) is left out: it is far below the per-sample noise."""
    nearest = np.clip(np.searchsorted(t_imu, t_air), 1, len(t_imu) - 1)
    nearest = np.where(np.abs(t_imu[nearest - 1] - t_air) <= np.abs(t_imu[nearest] - t_air), nearest - 1,
                       nearest) if len(t_imu) > 1 else np.zeros(len(t_air), dtype=int)
    Pw = P[nearest][:, :6, :6]
    J = np.concatenate([skew(Rva), np.broadcast_to(np.eye(3), Rva.shape[:1] + (3, 3))], axis=2)
    cov = J @ Pw @ np.swapaxes(J, 1, 2) + R @ noise_body @ np.swapaxes(R, 1, 2)
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def _reweighting_statistics(rw: Reweighting, k: int, j: int, sigma: float) -> dict[str, float | int]:
    """What the weights that followed the residuals did to component j of source k."""
    src = rw.sources[k]
    out: dict[str, float | int] = {}
    if rw.noise == 'estimated':
        out['sigma_estimated'] = float(sigma * np.sqrt(src.variance_scale[j]))
    if rw.function != 'none' and src.robust:
        out['down_weighted'] = int(src.down_weighted()[j])
        out['rejected'] = int(src.rejected()[j])
        scale = src.scale[j] if src.scale is not None else np.nan
        out['robust_scale'] = float(scale) if np.isfinite(scale) else 0.0
    return out


def _runs(t: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """[first, last] times of each run of consecutive True samples in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [[float(t[a]), float(t[b - 1])] for a, b in zip(edges[0::2], edges[1::2])]


def fit_summary(rows: list[ParameterRow], summary: Mapping, truth: Mapping[str, float] | None = None) -> dict:
    """The result as plain JSON-able data: parameters (SI units, ROS frames) and the fit.

    parameters: name, value, std_error, std_error_cramer_rao, std_error_coloured, unit, free, true_value
    (None unless known); residuals: per fitted component rms, mean, sigma, samples (and sigma_estimated,
    down_weighted, rejected, robust_scale where they apply); high_correlations: pairs beyond 0.95;
    condition_number of the scaled information matrix, weak_parameters (name, std_error, limit,
    reason), dependent_parameters (nearly dependent groups), correlation (names, matrix).
    """
    def true_value(row: ParameterRow) -> float | None:
        return row.true_value if row.true_value is not None else (truth or {}).get(row.name)

    return {
        'status': str(summary.get('status', 'converged' if summary.get('converged') else 'not_converged')),
        'converged': bool(summary.get('converged', False)),
        'message': str(summary.get('message', '')),
        'fit_quality': summary.get('fit_quality'),
        'iterations': summary.get('iterations'),
        'cost': summary.get('cost'),
        'parameters': [{'name': r.name, 'value': r.value, 'std_error': r.std_error,
                        'std_error_cramer_rao': r.std_error_cramer_rao,
                        'std_error_coloured': r.std_error_coloured, 'unit': r.unit, 'free': r.free,
                        'true_value': true_value(r)} for r in rows],
        'residuals': dict(summary.get('residuals', {})),
        'high_correlations': [{'a': a, 'b': b, 'correlation': c}
                              for a, b, c in summary.get('high_correlations', [])],
        'condition_number': summary.get('condition_number'),
        'weak_parameters': list(summary.get('weak_parameters', [])),
        'dependent_parameters': list(summary.get('dependent_parameters', [])),
        'correlation': summary.get('correlation'),
        'diverged': bool(summary.get('diverged', False)),
        'repairs': list(summary.get('repairs', [])),
    }


def display_value(value: float, unit: str) -> tuple[str, str]:
    """(text, unit) of a value in display units: angles in deg, rates in deg/s, 4 significant digits."""
    if unit == 'rad':
        return f'{math.degrees(value):.4g}', 'deg'
    if unit == 'rad/s':
        return f'{math.degrees(value):.4g}', 'deg/s'
    return f'{value:.4g}', unit


def truth_error(row: ParameterRow, true_value: float) -> float:
    """Estimate - truth in the row's unit; initial angles wrapped to [-pi, pi)."""
    err = row.value - true_value
    if row.name in ('roll0', 'pitch0', 'yaw0'):
        err = (err + math.pi) % (2 * math.pi) - math.pi
    return err


def format_parameter_table(rows: list[ParameterRow], truth: dict[str, float] | None = None) -> str:
    """A plain-text table: name, value, standard error (and Cramer-Rao bound, coloured-residual bound
    where computed), unit, truth if known.

    Angles are shown in degrees; the stored values stay in SI units.
    """
    show_truth = truth is not None or any(r.true_value is not None for r in rows)
    show_coloured = any(r.std_error_coloured > 0 for r in rows)
    head = ['parameter', 'value', 'std error', 'cramer-rao', *(['coloured'] if show_coloured else []), 'unit']
    head += ['true', 'error/se'] if show_truth else []
    lines = [head]
    for r in rows:
        val, unit = display_value(r.value, r.unit)
        se = display_value(r.std_error, r.unit)[0] if r.free else 'fixed'
        cr = display_value(r.std_error_cramer_rao, r.unit)[0] if r.free else ''
        row = [r.name, val, se, cr]
        if show_coloured:
            row.append(display_value(r.std_error_coloured, r.unit)[0] if r.free else '')
        row.append(unit)
        if show_truth:
            tv = r.true_value if r.true_value is not None else (truth or {}).get(r.name)
            if tv is None:
                row += ['', '']
            else:
                ratio = f'{truth_error(r, tv) / r.std_error:+.2f}' if r.free and r.std_error > 0 else ''
                row += [display_value(tv, r.unit)[0], ratio]
        lines.append(row)
    widths = [max(len(line[i]) for line in lines) for i in range(len(head))]
    text = ['  '.join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(line, widths)))
            for line in lines]
    text.insert(1, '  '.join('-' * w for w in widths))
    return '\n'.join(text)
