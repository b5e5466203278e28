"""The typed summary of one estimate (``FitSummary``): filled once by the core, added to by the adapters
through fields of their own, turned into the JSON dict of every boundary by ``as_dict``.

The dict (``--json``, the ``fse/summary`` DiagnosticStatus, the output bag's metadata,
flights.parquet) keeps its keys, values and order: the core's keys in field order, then the adapters'
keys that were set. An adapter field left None is absent from the dict.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

__all__ = ['FitSummary']

#: Metadata of a field that an adapter sets (absent from the dict while None); ``key``: its dict key.
_ADDED = 'added_by'


def _added(by: str, key: str = '') -> Any:
    """An adapter's field: None until ``by`` sets it."""
    return field(default=None, metadata={_ADDED: by, 'key': key})


@dataclass
class FitSummary:
    """What one estimate says of itself (``results.Estimate.fit_summary``). Times in s on the header-stamp
    clock, costs 1/2 sum of squared whitened residuals, parameters in public (ROS) frames and units."""

    status: str  # one of ``solver.STATUSES``
    converged: bool  # converged and the fit-quality gate passed
    solver_converged: bool  # the iteration converged (whatever the gate says)
    message: str
    fit_quality: dict[str, Any]  # ``fit_quality.FitQuality.as_dict``
    iterations: int
    cost: float
    cost_history: list[float]
    free_parameters: int
    imu_samples: int
    duration: float  # s of IMU samples estimated
    t_start: float
    t_end: float
    uncertainty: str  # solver.uncertainty
    robust: str  # solver.robust
    noise: str  # solver.noise
    coloured_lags: dict[str, int]  # per fitted component: the autocorrelation truncation lag (samples)
    attitude_model: str
    measured: dict[str, dict[str, Any]]  # per fitted component: sigma, source, zero_weight spans
    priors: dict[str, list[float]]  # name -> [value, sigma]
    residuals: dict[str, dict[str, Any]]  # per fitted component: rms, mean, sigma, samples, ...
    correlation: dict[str, Any]  # names, matrix (6 decimals)
    high_correlations: list[tuple[str, str, float]]
    condition_number: float
    weak_parameters: list[dict[str, Any]]
    dependent_parameters: list[str]
    segments: list[dict[str, Any]]  # multiple shooting: per segment its start t and parameter values
    imu_noise: dict[str, Any]  # the IMU noise used and where it came from
    map_origin: list[float] | None = None  # WGS-84 of the map frame, when the problem has one
    # The adapters' own fields, each set where its value is made.
    repairs: list[dict[str, Any]] | None = _added('pipeline, live')  # ``core.repair`` before the fit
    diverged: bool | None = _added('pipeline, live')  # also in ``status``; kept for older readers
    provenance: dict[str, Any] | None = _added('pipeline.provenance')
    references: dict[str, Any] | None = _added('pipeline.compare_references')
    #: The map's geodetic origin an adapter knew and the problem did not (``geodesy``): key 'map_origin'.
    geodetic_origin: list[float] | None = _added('pipeline', 'map_origin')

    def as_dict(self) -> dict[str, Any]:
        """The JSON-able dict of the boundaries (today's keys and order); None optional fields left out."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and (f.name == 'map_origin' or _ADDED in f.metadata):
                continue
            out[f.metadata.get('key') or f.name] = value
        return out

    def with_geodetic_origin(self, origin: tuple[float, float, float] | None) -> FitSummary:
        """This summary with the map's geodetic origin where the problem had none (else unchanged)."""
        if origin is None or self.map_origin is not None:
            return self
        return replace(self, geodetic_origin=[float(x) for x in origin])
