"""The iteration itself: convergence from poor guesses, priors, identifiability diagnostics, bad input,
and the core's independence from ROS."""

import ast
import logging
from pathlib import Path

import numpy as np
import pytest

from flight_state_estimator.core import estimate
from flight_state_estimator.core.frames import exp_so3
from flight_state_estimator.core.options import EstimatorOptions, ImuOptions, PoseOptions, SolverOptions
from flight_state_estimator.core.records import FlightRecord, ImuSeries
from flight_state_estimator.core.results import fit_summary
from flight_state_estimator.core.solver import PROGRESS_RECORD
from flight_state_estimator.errors import EstimationError, InputError
from flight_state_estimator.sim.flight import simulate

CORE = Path(__file__).resolve().parents[2] / 'flight_state_estimator' / 'core'


def xv5_options(**kw):
    pose = PoseOptions(position_sigma=(0.6, 0.6, 0.6), attitude_sigma=(0.0035, 0.0035, 0.0),
                       estimate_attitude_bias=(True, True, False))
    return EstimatorOptions(imu=ImuOptions(accel_noise_density=0.002, gyro_noise_density=0.0001), pose=pose,
                            **kw)


@pytest.fixture(scope='module')
def flight():
    return simulate('xv5_transition', 3)


def test_core_imports_no_ros_and_no_adapter():
    allowed = {'numpy', 'scipy', '__future__', 'dataclasses', 'logging', 'math', 'collections', 'typing',
               'functools', 'contextlib', 'contextvars'}
    for path in CORE.glob('*.py'):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                if node.level == 2:
                    assert node.module == 'errors', (path.name, node.module)
                    continue
                mods = [] if node.level else [node.module]
            else:
                continue
            for mod in mods:
                assert mod.split('.')[0] in allowed, (path.name, mod)


@pytest.mark.parametrize('guess', [{'yaw0': np.radians(120.0)}, {'yaw0': np.radians(-60.0)},
                                   {'roll0': 0.3, 'pitch0': 0.3, 'vx0': 0.0, 'vy0': 0.0, 'vz0': 0.0}])
def test_poor_first_guess_still_converges_to_the_same_estimate(flight, guess):
    good = estimate(flight.record, xv5_options())
    poor = estimate(flight.record, xv5_options(initial_guess=guess))
    assert good.converged and poor.converged
    se = good.standard_errors()
    for name, value in good.parameter_values().items():
        diff = poor.parameter_values()[name] - value
        if name in ('roll0', 'pitch0', 'yaw0'):
            diff = (diff + np.pi) % (2 * np.pi) - np.pi
        assert abs(diff) < 0.01 * se[name] + 1e-9, name


def test_heading_search_recovers_from_a_wrong_ground_track_guess(flight):
    # A flight starting in a hover gives no ground track: the data-derived heading guess is then 0 or
    # anything. The search over headings must land within its 30 deg grid of the truth.
    from flight_state_estimator.core.frames import exp_so3
    from flight_state_estimator.core.problem import build_problem, initial_values
    from flight_state_estimator.core.single import search_heading

    problem = build_problem(flight.record, xv5_options())
    values = initial_values(problem)
    v_n = values.R0 @ values.u0
    values.R0 = exp_so3(np.array([0.0, 0.0, np.radians(150.0)])) @ values.R0
    values.u0 = values.R0.T @ v_n
    found = search_heading(problem, values)
    yaw = problem.layout.public_values(found)['yaw0']
    assert abs((yaw - flight.truth.parameters['yaw0'] + np.pi) % (2 * np.pi) - np.pi) < np.radians(16.0)


def test_progress_is_logged_per_iteration(flight, caplog):
    reports = []
    with caplog.at_level(logging.INFO, logger='flight_state_estimator'):
        est = estimate(flight.record, xv5_options(), progress=reports.append)
    assert reports and reports[-1].iteration == len(est.solution.history)
    assert all(r.cost > 0 and r.largest_step for r in reports)
    assert 'iteration 1: cost' in caplog.text and 'largest step' in caplog.text
    tagged = [r for r in caplog.records if getattr(r, PROGRESS_RECORD, None) == 'iteration']
    assert len(tagged) == len(reports)  # a progress bar may absorb exactly these lines


def test_summary_says_what_was_fitted_with_which_sigma_and_where_not(flight):
    windows = ((10.0, 12.0),)
    opts = xv5_options(prior={'gyro_bias_z': (0.0, 0.01)})
    opts = EstimatorOptions(imu=opts.imu, prior=opts.prior, pose=PoseOptions(
        position_sigma=(0.6, 0.6, 0.6), attitude_sigma=(0.0035, 0.0035, 0.0),
        estimate_attitude_bias=(True, True, False), zero_weight_windows=windows))
    est = estimate(flight.record, opts)
    summary = est.summary()
    measured = summary['measured']
    assert set(measured) == {'pose.x', 'pose.y', 'pose.z', 'pose.roll', 'pose.pitch'}  # yaw: sigma 0
    assert measured['pose.x']['sigma'] == 0.6 and measured['pose.roll']['sigma'] == 0.0035
    assert measured['pose.z']['source'] == 'pose'
    ((start, end),) = measured['pose.x']['zero_weight']  # absolute stamps, samples inside the window
    t0 = flight.record.imu.t[0]
    pose_t = flight.record.pose.t - t0
    inside = pose_t[(pose_t >= 10.0) & (pose_t <= 12.0)]
    assert (start - t0, end - t0) == pytest.approx((inside[0], inside[-1]))
    assert summary['residuals']['pose.x']['samples'] == pose_t.size - inside.size
    assert summary['priors'] == {'gyro_bias_z': [0.0, 0.01]} and summary['attitude_model'] == 'euler'


def test_fit_summary_is_plain_json_with_every_parameter(flight):
    import json

    est = estimate(flight.record, xv5_options())
    rows = est.parameter_rows()
    data = json.loads(json.dumps(fit_summary(rows, est.summary(), flight.truth.parameters), allow_nan=False))
    assert [p['name'] for p in data['parameters']] == [r.name for r in rows]
    first = data['parameters'][0]
    assert set(first) == {'name', 'value', 'std_error', 'std_error_cramer_rao', 'std_error_coloured', 'unit',
                          'free', 'true_value'}
    assert first['true_value'] == flight.truth.parameters[first['name']]
    assert data['converged'] is True and data['iterations'] == len(est.solution.history)
    assert set(data['residuals']) == {'pose.x', 'pose.y', 'pose.z', 'pose.roll', 'pose.pitch'}
    assert {tuple(sorted((c['a'], c['b']))) for c in data['high_correlations']} == {
        tuple(sorted(p[:2])) for p in est.high_correlations()}


def test_prior_pulls_a_parameter_to_its_prior_within_the_prior_sigma(flight):
    tight = estimate(flight.record, xv5_options(prior={'gyro_bias_z': (0.01, 1e-6)}))
    assert abs(tight.parameter_values()['gyro_bias_z'] - 0.01) < 1e-5
    assert tight.standard_errors()['gyro_bias_z'] < 2e-6


def test_fixed_parameters_stay_at_their_guess_and_are_reported_fixed(flight):
    est = estimate(flight.record, xv5_options(fixed=('accel_bias_z',), initial_guess={'accel_bias_z': 0.1}))
    rows = {r.name: r for r in est.parameter_rows()}
    assert rows['accel_bias_z'].value == pytest.approx(0.1) and not rows['accel_bias_z'].free
    assert rows['accel_bias_z'].std_error == 0.0


def test_unidentifiable_parameters_are_named_with_a_remedy(flight):
    # Position bias and initial position of the same axis cannot be told apart.
    opts = xv5_options()
    opts = EstimatorOptions(imu=opts.imu, pose=PoseOptions(
        position_sigma=(0.6, 0.6, 0.6), estimate_position_bias=(True, False, False),
        attitude_sigma=(0.0035, 0.0035, 0.0), estimate_attitude_bias=(True, True, False)))
    with pytest.raises(EstimationError, match=r'x0 \+ pose_position_bias_x.*parameters.fixed.*prior'):
        estimate(flight.record, opts)


def test_initial_position_without_position_measurements_is_named(flight):
    opts = EstimatorOptions(pose=PoseOptions(attitude_sigma=(0.0035, 0.0035, 0.0035)))
    with pytest.raises(EstimationError, match=r'no measurement depends on x0, y0, z0'):
        estimate(flight.record, opts)


def test_nan_and_unsorted_imu_samples_are_named(flight):
    imu = flight.record.imu
    bad = imu.angular_velocity.copy()
    bad[17, 1] = np.nan
    rec = FlightRecord(imu=ImuSeries(imu.t, bad, imu.linear_acceleration), pose=flight.record.pose)
    with pytest.raises(InputError, match=r'imu: non-finite angular_velocity in sample 17'):
        estimate(rec, xv5_options())
    t = imu.t.copy()
    t[40] = t[38]
    imu_bad = ImuSeries(t, imu.angular_velocity, imu.linear_acceleration)
    rec = FlightRecord(imu=imu_bad, pose=flight.record.pose)
    with pytest.raises(InputError, match=r'imu: backwards stamp at sample 40'):
        estimate(rec, xv5_options())


def test_missing_source_and_empty_window_are_named(flight):
    rec = FlightRecord(imu=flight.record.imu)
    with pytest.raises(InputError, match=r'no pose topic \(topics.pose\)'):
        estimate(rec, xv5_options())
    with pytest.raises(InputError, match=r'window \[100.0, 200.0\] s holds 0 IMU samples'):
        estimate(flight.record, xv5_options(window=(100.0, 200.0)))


def test_window_estimates_a_part_of_the_flight(flight):
    est = estimate(flight.record, xv5_options(window=(5.0, 25.0)))
    assert est.converged
    assert est.t[0] - flight.record.imu.t[0] == pytest.approx(5.0, abs=0.011)
    assert est.t[-1] - est.t[0] == pytest.approx(20.0, abs=0.011)


def test_no_nan_in_any_output(flight):
    out = estimate(flight.record, xv5_options()).outputs()
    for arr in (out.odometry.position, out.odometry.orientation, out.odometry.velocity,
                out.odometry.pose_covariance, out.odometry.twist_covariance, out.wind.velocity):
        assert np.isfinite(arr).all()
    cov = out.odometry.pose_covariance
    assert (np.linalg.eigvalsh(cov) >= -1e-12).all()


def level_flight(seed=0, n=6000, rate=100.0, roll_rate=0.002):
    """Straight and level at 20 m/s for 60 s with gentle pitch and yaw motion and next to no roll rate
    (amplitude ``roll_rate`` rad/s): GNSS-like positions (1 m), AHRS attitude (0.3 deg) at 10 Hz, a
    noisy IMU."""
    from flight_state_estimator.core import kinematics as K
    from flight_state_estimator.core.frames import ENU_FROM_NED, FLU_FROM_FRD, ros_quaternion_from_R_nb
    from flight_state_estimator.core.records import PoseSeries

    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    gyro = np.column_stack([roll_rate * np.sin(2 * np.pi * t / 11.0), 0.03 * np.sin(2 * np.pi * t / 17.0),
                            0.05 * np.sin(2 * np.pi * t / 23.0)])
    accel = np.column_stack([0.3 * np.sin(2 * np.pi * t / 13.0), np.zeros(n), np.full(n, -9.80665)])
    truth = K.propagate(t, gyro, accel, p0=np.zeros(3), u0=np.array([20.0, 0.0, 0.0]), R0=np.eye(3),
                        accel_bias=np.zeros(3), gyro_bias=np.zeros(3), gravity=9.80665, sensitivities=False)
    gyro_m = gyro + np.array([0.002, -0.001, 0.0015]) + 1e-4 * np.sqrt(rate) * rng.standard_normal((n, 3))
    accel_m = accel + np.array([0.05, -0.03, 0.04]) + 2e-3 * np.sqrt(rate) * rng.standard_normal((n, 3))
    k = np.arange(0, n, 10)
    position = truth.p[k] @ ENU_FROM_NED.T + rng.normal(0.0, 1.0, (k.size, 3))
    quat = ros_quaternion_from_R_nb(truth.R[k] @ exp_so3(rng.normal(0.0, 0.005, (k.size, 3))))
    imu = ImuSeries(1e9 + t, gyro_m @ FLU_FROM_FRD.T, accel_m @ FLU_FROM_FRD.T)
    return FlightRecord(imu=imu, pose=PoseSeries(1e9 + t[k], position, quat))


def level_options(**kw):
    return EstimatorOptions(
        imu=ImuOptions(accel_noise_density=2e-3, gyro_noise_density=1e-4,
                       estimate_gyro_scale=(True, False, True)),
        pose=PoseOptions(position_sigma=(1.0, 1.0, 1.0), attitude_sigma=(0.005, 0.005, 0.005),
                         attitude_model='misalignment', estimate_attitude_bias=(False, False, False)), **kw)


def test_unexcited_scale_factor_is_named_and_a_prior_settles_it(caplog):
    record = level_flight()
    with caplog.at_level(logging.WARNING, logger='flight_state_estimator'):
        est = estimate(record, level_options())
    ident = est.identifiability()
    weak = {w['name'] for w in ident['weak_parameters']}
    assert weak == {'gyro_scale_x'}  # no roll rate: the roll gyro's scale is not excited; yaw's is
    messages = [r.getMessage() for r in caplog.records]
    assert any('gyro_scale_x is weakly identified' in m and 'prior.gyro_scale_x' in m for m in messages)
    summary = fit_summary(est.parameter_rows(), est.summary())
    assert summary['condition_number'] == pytest.approx(ident['condition_number'])
    assert summary['weak_parameters'][0]['name'] == 'gyro_scale_x'
    assert len(summary['correlation']['names']) == len(est.problem.layout.free_names)
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger='flight_state_estimator'):
        settled = estimate(record, level_options(prior={'gyro_scale_x': (0.0, 0.005)}))
    assert settled.identifiability()['weak_parameters'] == []
    assert not any('weakly identified' in r.getMessage() for r in caplog.records)
    se = settled.standard_errors()
    assert se['gyro_scale_x'] <= 0.005 and abs(settled.parameter_values()['gyro_scale_x']) < 3 * 0.005
    assert se['gyro_scale_z'] < 0.02
    assert abs(settled.parameter_values()['gyro_scale_z']) < 3 * se['gyro_scale_z']


def test_scale_factor_of_an_axis_that_never_turns_is_named_with_the_remedy(caplog):
    # Zero roll rate: the roll gyro reads bias + noise, and its scale factor grows without bound to cancel
    # the noise. The estimate says so (not converged) and names the term with the prior remedy; if it
    # drifts far enough to make the problem singular it is refused, also naming it.
    with caplog.at_level(logging.WARNING, logger='flight_state_estimator'):
        try:
            est = estimate(level_flight(roll_rate=0.0), level_options())
        except EstimationError as err:
            assert 'gyro_scale_x' in str(err) and 'prior' in str(err)
            return
    assert not est.converged
    assert [w['name'] for w in est.identifiability()['weak_parameters']] == ['gyro_scale_x']
    # more iterations would only let it wander further: the remedy is a prior, no setting says which
    assert est.solution.history[-1].largest_step == 'gyro_scale_x'
    assert est.fit_summary().fit_quality['fix'] == {}
    messages = [r.getMessage() for r in caplog.records]
    assert any('gyro_scale_x is weakly identified' in m and 'prior.gyro_scale_x' in m for m in messages)


def test_an_iteration_that_ran_out_creeping_names_more_iterations_as_its_fix():
    est = estimate(level_flight(), level_options(prior={'gyro_scale_x': (0.0, 0.005)},
                                                 solver=SolverOptions(max_iterations=2)))
    assert est.status == 'not_converged' and 'raise solver.max_iterations' in est.message
    assert est.fit_summary().fit_quality['fix'] == {'solver.max_iterations': 4}
    assert estimate(level_flight(), level_options(prior={'gyro_scale_x': (0.0, 0.005)},
                                                  solver=SolverOptions(max_iterations=4))).converged

