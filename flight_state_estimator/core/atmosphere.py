"""The International Standard Atmosphere (ISA, ICAO Doc 7488) troposphere: static pressure <-> altitude.

In the troposphere (up to 11 km) temperature falls linearly, T = T0 - L h, and hydrostatic balance
gives p = p_ref (1 - L h / T0)^(g0 / (R L)), so a barometric altimeter reads

    h = T0 / L (1 - (p / p_ref)^(R L / g0))

with p_ref = 101325 Pa for pressure altitude, or the QNH for altitude above mean sea level. A wrong
reference pressure or a non-standard day shows up as an altitude error that is nearly constant at
low altitude: the baro source's altitude bias (the non-standard temperature also scales heights, by
about 0.4 % per K, which a constant bias does not cover).
"""

from __future__ import annotations

import numpy as np

__all__ = ['ISA_LAPSE_RATE', 'ISA_TEMPERATURE', 'TROPOPAUSE_PRESSURE', 'pressure_altitude', 'pressure_at']

ISA_TEMPERATURE = 288.15  # K, sea level
ISA_LAPSE_RATE = 0.0065  # K/m
ISA_GAS_CONSTANT = 287.05287  # J/(kg K), dry air
ISA_GRAVITY = 9.80665  # m/s^2
ISA_EXPONENT = ISA_GAS_CONSTANT * ISA_LAPSE_RATE / ISA_GRAVITY  # 0.190263
TROPOPAUSE_ALTITUDE = 11000.0  # m: the model holds below
TROPOPAUSE_PRESSURE = 22632.06  # Pa at 11 km with the standard reference


def pressure_altitude(pressure: np.ndarray, reference_pressure: float = 101325.0) -> np.ndarray:
    """Altitude (m) of static pressure ``pressure`` (Pa), ISA troposphere, above ``reference_pressure``."""
    ratio = np.asarray(pressure, dtype=float) / reference_pressure
    return ISA_TEMPERATURE / ISA_LAPSE_RATE * (1.0 - ratio**ISA_EXPONENT)


def pressure_at(altitude: np.ndarray, reference_pressure: float = 101325.0) -> np.ndarray:
    """Static pressure (Pa) at ``altitude`` (m), ISA troposphere: the inverse of ``pressure_altitude``."""
    h = np.asarray(altitude, dtype=float)
    return reference_pressure * (1.0 - ISA_LAPSE_RATE * h / ISA_TEMPERATURE) ** (1.0 / ISA_EXPONENT)
