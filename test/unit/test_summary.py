"""The typed summary (core.summary.FitSummary): its dict keeps today's keys and order, an adapter's
field appears only once set, after the core's, and the geodetic origin only where the problem had none."""

from __future__ import annotations

import dataclasses

from flight_state_estimator.core.summary import FitSummary

CORE_KEYS = ['status', 'converged', 'solver_converged', 'message', 'fit_quality', 'iterations', 'cost',
             'cost_history', 'free_parameters', 'imu_samples', 'duration', 't_start', 't_end', 'uncertainty',
             'robust', 'noise', 'coloured_lags', 'attitude_model', 'measured', 'priors', 'residuals',
             'correlation', 'high_correlations', 'condition_number', 'weak_parameters',
             'dependent_parameters', 'segments', 'imu_noise']


def summary(**changes) -> FitSummary:
    values = {f.name: f'value of {f.name}' for f in dataclasses.fields(FitSummary) if f.name in CORE_KEYS}
    return dataclasses.replace(FitSummary(**values), **changes)


def test_the_core_keys_come_in_order_and_unset_optional_fields_are_absent():
    out = summary().as_dict()
    assert list(out) == CORE_KEYS
    assert out['residuals'] == 'value of residuals'
    assert list(summary(map_origin=[47.0, 8.0, 400.0]).as_dict()) == CORE_KEYS + ['map_origin']


def test_adapter_fields_follow_the_core_keys_in_the_order_the_run_adds_them():
    fit = summary(map_origin=[1.0, 2.0, 3.0], repairs=[], diverged=False, provenance={'version': 'x'},
                  references={'r': {}})
    out = fit.as_dict()
    assert list(out)[len(CORE_KEYS):] == ['map_origin', 'repairs', 'diverged', 'provenance', 'references']
    assert out['diverged'] is False and out['repairs'] == []  # falsy values are set values


def test_the_geodetic_origin_is_added_last_only_where_the_problem_had_none():
    added = summary(repairs=[], diverged=True).with_geodetic_origin((47.2, 8.5, 450))
    assert list(added.as_dict())[len(CORE_KEYS):] == ['repairs', 'diverged', 'map_origin']
    assert added.as_dict()['map_origin'] == [47.2, 8.5, 450.0]
    own = summary(map_origin=[1.0, 2.0, 3.0])
    assert own.with_geodetic_origin((47.2, 8.5, 450.0)).as_dict()['map_origin'] == [1.0, 2.0, 3.0]
    assert summary().with_geodetic_origin(None).as_dict() == summary().as_dict()
