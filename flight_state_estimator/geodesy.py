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
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from .core.options import EstimatorOptions
from .core.records import FlightRecord, SourceSeries
from .errors import ConfigError

__all__ = ['enu_from_geodetic', 'localize', 'map_origin_of']

log = logging.getLogger('flight_state_estimator')


def enu_from_geodetic(
    latitude: np.ndarray, longitude: np.ndarray, height: np.ndarray, origin: tuple[float, float, float]
) -> np.ndarray:
    """(M, 3) m ENU of WGS-84 points (deg, deg, m above the ellipsoid) about origin (lat, lon, h)."""
    import pymap3d  # here, not at import: only geodetic sources need it

    e, n, u = pymap3d.geodetic2enu(
        np.asarray(latitude, dtype=float),
        np.asarray(longitude, dtype=float),
        np.asarray(height, dtype=float),
        *origin,
    )
    return np.column_stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)]).astype(float)


def map_origin_of(record: FlightRecord, options: EstimatorOptions) -> tuple[float, float, float] | None:
    """The map origin: options.map_origin, else the first fix of the first navsatfix source, else None."""
    if options.map_origin is not None:
        return tuple(float(x) for x in options.map_origin)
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
            site=tuple(enu_from_geodetic(*np.array(s.site_geodetic)[:, None], origin)[0]),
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


def _localized(series: SourceSeries, origin: tuple[float, float, float]) -> SourceSeries:
    d = series.data
    position = enu_from_geodetic(d['latitude'], d['longitude'], d['altitude'], origin)
    return dataclasses.replace(series, data={**d, 'position': position})
