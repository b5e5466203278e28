"""Shared fixtures: the paper's cases simulated and estimated once per session, with the shipped
configs (so the configs that users start from are the ones tested)."""

from __future__ import annotations

import functools

import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.params import load_settings
from flight_state_estimator.sim.flight import simulate


@functools.lru_cache(maxsize=None)
def case(scenario: str, seed: int = 0, uncertainty: str | None = None):
    """(flight, estimate) for a shipped scenario estimated with its shipped config."""
    overrides = {} if uncertainty is None else {'solver.uncertainty': uncertainty}
    settings = load_settings(scenario, overrides=overrides)
    flight = simulate(scenario, seed)
    return flight, estimate(flight.record, settings.estimator)


@pytest.fixture
def run_case():
    """The cached (flight, estimate) maker, for tests over many seeds."""
    return case


@pytest.fixture
def xv5():
    return case('xv5_transition')


@pytest.fixture
def wake():
    return case('wake_vortex')


@pytest.fixture
def gnss():
    return case('gnss_ahrs')
