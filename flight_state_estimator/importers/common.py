"""What every log format shares once it is in the contract: the config values of the record itself."""

from __future__ import annotations

import numpy as np

from ..bagio.log_config import ConfigValue
from ..core.atmosphere import pressure_altitude
from ..core.imu_noise import estimate_imu_noise
from ..core.records import FlightRecord, SourceSeries
from .flight import TOPICS

__all__ = ['common_config', 'gnss_fix_series', 'rate']


def rate(t: np.ndarray) -> float:
    """Mean sample rate of stamps t (s), Hz; 0 for fewer than two."""
    return (t.size - 1) / (t[-1] - t[0]) if t.size > 1 and t[-1] > t[0] else 0.0


def gnss_fix_series(t: np.ndarray, latitude: np.ndarray, longitude: np.ndarray, altitude: np.ndarray,
                    horizontal_sigma: np.ndarray, vertical_sigma: np.ndarray) -> SourceSeries:
    """The 'gnss' navsatfix source of an autopilot log's fixes: WGS-84 deg / m (ellipsoidal or MSL as the
    log has it), with the receiver's horizontal and vertical accuracy (m, 1 sigma) as its ENU
    covariance (diagonal: east and north share the horizontal one)."""
    n = int(np.size(t))
    cov = np.zeros((n, 3, 3))
    cov[:, 0, 0] = cov[:, 1, 1] = np.asarray(horizontal_sigma, dtype=np.float64) ** 2
    cov[:, 2, 2] = np.asarray(vertical_sigma, dtype=np.float64) ** 2
    data = {'latitude': latitude, 'longitude': longitude, 'altitude': altitude, 'position_covariance': cov,
            'covariance_known': np.ones(n), 'status': np.zeros(n)}
    return SourceSeries('gnss', 'navsatfix', TOPICS['gnss'], t, data, frame_id='gnss')


def common_config(record: FlightRecord) -> list[ConfigValue]:
    """The map origin (the first GNSS fix), the baro's origin altitude and the IMU noise (estimated from
    the data, ``core.imu_noise``)."""
    out = []
    if record.map_origin is not None:
        out.append(
            ConfigValue(
                'sources.map_origin', [round(float(x), 9) for x in record.map_origin], 'the first GNSS fix'
            )
        )
    baro = record.source_named('baro')
    if baro is not None and baro.t.size:
        altitude = float(pressure_altitude(baro.data['fluid_pressure'][:1])[0])
        out.append(
            ConfigValue(
                'sources.baro.origin_altitude',
                round(altitude, 3),
                'ISA pressure altitude of the first baro sample (its offset is estimated)',
            )
        )
    try:
        noise = estimate_imu_noise(record.imu)
    except ValueError:
        return out
    out.append(ConfigValue('imu.accel_noise_density', float(f'{noise.accel_density:.3g}'), noise.note))
    out.append(ConfigValue('imu.gyro_noise_density', float(f'{noise.gyro_density:.3g}'), noise.note))
    return out
