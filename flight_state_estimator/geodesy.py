"""Geodetic sources into the local map frame: WGS-84 latitude, longitude, height -> ENU metres.

An adapter step between reading a record and the core (which stays numpy/scipy only): GNSS fixes
(``navsatfix`` sources) get ``data['position']`` (M, 3) m ENU about the map origin, and geodetic radar
sites (``site_geodetic``) become ``site`` in map ENU. The map origin is ``sources.map_origin`` when
given, else the first fix of the first navsatfix source (it is then stated in the estimate's summary,
so the map frame of the results is known).

The conversion is pymap3d's ``geodetic2enu`` (WGS-84 ellipsoid, heights above the ellipsoid, as
sensor_msgs/NavSatFix reports them): exact, not a flat-earth approximation, from a well-kept library
rather than hand-written ellipsoid code. Note that the map ENU frame is the tangent plane at the
origin: its z is not the height above the ellipsoid far from it (about 7.8 m lower at 10 km).

The way back, for the outputs: ``geodetic_track`` turns the smoothed map-ENU trajectory into WGS-84
(pymap3d's ``enu2geodetic``) with each position covariance rotated from the map's tangent plane into
the East-North-Up plane through the point itself, as sensor_msgs/NavSatFix defines it.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence

import numpy as np

from .core.options import EstimatorOptions, Vec3
from .core.records import FlightRecord, GeodeticSeries, OdometrySeries, OutputSeries, SourceSeries
from .errors import ConfigError

__all__ = ['add_geodetic', 'enu_from_geodetic', 'enu_rotation', 'geodetic_from_enu', 'geodetic_track',
           'localize', 'map_origin_of']

log = logging.getLogger('flight_state_estimator')


def enu_from_geodetic(
    latitude: np.ndarray, longitude: np.ndarray, height: np.ndarray, origin: tuple[float, float, float]
) -> np.ndarray:
    """(M, 3) m ENU of WGS-84 points (deg, deg, m above the ellipsoid) about origin (lat, lon, h)."""
    import pymap3d  # here, not at import: only geodetic sources need it (0.3 s to import)

    e, n, u = pymap3d.geodetic2enu(
        np.asarray(latitude, dtype=float),
        np.asarray(longitude, dtype=float),
        np.asarray(height, dtype=float),
        *origin,
    )
    return np.column_stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)]).astype(float)


def _triple(x: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    """Three numbers as a tuple of floats (a dataclass field or an origin, not an array)."""
    return float(x[0]), float(x[1]), float(x[2])


def map_origin_of(record: FlightRecord, options: EstimatorOptions) -> tuple[float, float, float] | None:
    """The map origin: options.map_origin, else the first fix of the first navsatfix source, else None."""
    if options.map_origin is not None:
        return _triple(options.map_origin)
    for source in options.sources:
        if source.kind != 'navsatfix':
            continue
        series = record.source_named(source.name)
        if series is not None and series.t.size:
            d = series.data
            return float(d['latitude'][0]), float(d['longitude'][0]), float(d['altitude'][0])
    return None


def localize(record: FlightRecord, options: EstimatorOptions) -> tuple[FlightRecord, EstimatorOptions]:
    """The record with every navsatfix source in map ENU, and the options with every radar site in map
    ENU; unchanged when there are no geodetic sources. Raises ConfigError when a geodetic radar site has
    no map origin (no sources.map_origin and no GNSS fix)."""
    geodetic_sites = [s for s in options.sources if s.site_geodetic is not None]
    fixes = [s for s in record.sources if s.kind == 'navsatfix']
    if not geodetic_sites and not fixes:
        return record, options
    origin = map_origin_of(record, options)
    if origin is None:
        names = ', '.join(f'sources.{s.name}.site_geodetic' for s in geodetic_sites)
        raise ConfigError(
            f'{names} needs the map origin: set sources.map_origin [lat, lon, height] or give '
            'the radar site in map ENU (sources.<name>.site)'
        )
    if options.map_origin is None:
        log.info('map origin: the first GNSS fix, %.8f deg, %.8f deg, %.3f m (WGS-84)', *origin)
    sources = tuple(_localized(s, origin) if s.kind == 'navsatfix' else s for s in record.sources)
    site_options = tuple(
        dataclasses.replace(
            s,
            site=_site_enu(s.site_geodetic, origin),
            site_geodetic=None,
        )
        if s.site_geodetic is not None
        else s
        for s in options.sources
    )
    return (
        dataclasses.replace(record, sources=sources, map_origin=origin),
        dataclasses.replace(options, sources=site_options),
    )


def _site_enu(site: Vec3, origin: Vec3) -> Vec3:
    """A radar site's (lat deg, lon deg, h m) as map ENU m about ``origin``."""
    lat, lon, h = np.array(site, dtype=float)[:, None]
    return _triple(enu_from_geodetic(lat, lon, h, origin)[0])


def _localized(series: SourceSeries, origin: tuple[float, float, float]) -> SourceSeries:
    d = series.data
    position = enu_from_geodetic(d['latitude'], d['longitude'], d['altitude'], origin)
    return dataclasses.replace(series, data={**d, 'position': position})


# ------------------------------------------------------------------------------------------ outputs


def geodetic_from_enu(position: np.ndarray, origin: tuple[float, float, float]
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(latitude deg, longitude deg, height m above the ellipsoid) of (N, 3) m map-ENU points."""
    import pymap3d  # as in enu_from_geodetic

    p = np.asarray(position, dtype=float).reshape(-1, 3)
    lat, lon, h = pymap3d.enu2geodetic(p[:, 0], p[:, 1], p[:, 2], *origin)
    return (np.atleast_1d(np.asarray(lat, dtype=float)), np.atleast_1d(np.asarray(lon, dtype=float)),
            np.atleast_1d(np.asarray(h, dtype=float)))


def enu_rotation(latitude: np.ndarray, longitude: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation from ECEF axes into the local East, North, Up axes at each point (deg)."""
    lat, lon = np.radians(np.atleast_1d(latitude)), np.radians(np.atleast_1d(longitude))
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    zero = np.zeros_like(lat)
    return np.stack([np.stack([-sl, cl, zero], -1),
                     np.stack([-sp * cl, -sp * sl, cp], -1),
                     np.stack([cp * cl, cp * sl, sp], -1)], axis=-2)


def geodetic_track(odometry: OdometrySeries, origin: tuple[float, float, float]) -> GeodeticSeries:
    """The odometry's positions and position covariances in WGS-84 about the map origin.

    Covariance: C_point = R_point R_origin^T C_map R_origin R_point^T (R: ECEF -> local ENU), so that it
    is East, North, Up at the point, as NavSatFix.position_covariance is.
    """
    lat, lon, h = geodetic_from_enu(odometry.position, origin)
    turn = enu_rotation(lat, lon) @ enu_rotation(np.array([origin[0]]), np.array([origin[1]]))[0].T
    cov = turn @ np.asarray(odometry.pose_covariance)[:, :3, :3] @ np.swapaxes(turn, 1, 2)
    return GeodeticSeries(t=np.asarray(odometry.t, dtype=float), latitude=lat, longitude=lon, altitude=h,
                          position_covariance=0.5 * (cov + np.swapaxes(cov, 1, 2)))


def add_geodetic(outputs: OutputSeries, origin: tuple[float, float, float] | None) -> OutputSeries:
    """Set ``outputs.geodetic`` when the map has a geodetic origin (the summary's ``map_origin``:
    ``FitSummary.with_geodetic_origin``)."""
    if origin is None:
        return outputs
    origin = _triple(origin)
    outputs.geodetic = geodetic_track(outputs.odometry, origin)  # type: ignore[arg-type]
    return outputs
