"""`fse info IN --config-skeleton` (autoconfig) for every simulated scenario and every real log: a
parameters file that loads as it stands, can be run, and contradicts nothing the data say."""

from __future__ import annotations

from pathlib import Path

import pytest

from flight_state_estimator import autoconfig
from flight_state_estimator import params as config
from flight_state_estimator.sim import flight as simulate
from flight_state_estimator.sim.sensors import SENSORS

ROOT = Path(__file__).resolve().parents[2]
REAL_LOGS = [
    p
    for folder in (ROOT / '..' / 'shared' / 'realdata', ROOT / 'test' / 'data')
    for p in (sorted(folder.iterdir()) if folder.is_dir() else [])  # the shared logs may be absent
    if p.suffix in ('.ulg', '.bin', '.log')
]


def loads(text: str, tmp_path: Path, name: str = 'skeleton.yaml') -> config.Settings:
    path = tmp_path / name
    path.write_text(text)
    return config.load_settings(path)


@pytest.mark.parametrize('scenario', simulate.SCENARIOS)
def test_the_skeleton_of_every_simulated_scenario_loads_runs_and_fits_its_sensors(scenario, tmp_path):
    bag = tmp_path / scenario
    flight = simulate.simulate(scenario, 0, duration=30.0 if scenario == 'long_flight' else None)
    simulate.write_simulation(bag, flight)
    generated = autoconfig.for_input(bag)
    settings = loads(generated.text(), tmp_path)
    config.check_runnable(settings, need_input_bag=False)  # something to fit
    assert not generated.unmeasured, generated.unmeasured
    est, v = settings.estimator, settings.values
    assert est.imu.accel_noise_density == 0  # left to the fit, which estimates it from the data
    assert est.imu.gyro_noise_density == 0
    assert '0 = estimated by the fit; the data show' in generated.text()  # the data's figure, to compare
    assert 'estimate' in generated.text() and 'imu:' in generated.text()
    sensors = SENSORS[scenario]  # what the simulator records: the skeleton may not contradict it
    pose_measured = [s > 0 for s in sensors.position_sigma]
    if flight.record.pose is None:  # its sources instead (multi_source)
        assert not any(est.pose.position_sigma) and not any(est.pose.attitude_sigma)
    elif any(pose_measured):
        assert [s > 0 for s in est.pose.position_sigma] == pose_measured
    if flight.record.pose is None:
        pass
    elif any(sensors.attitude_sigma):
        assert [s > 0 for s in est.pose.attitude_sigma][:2] == [s > 0 for s in sensors.attitude_sigma][:2]
    else:
        assert not any(est.pose.attitude_sigma)  # no attitude sensor: none measured (only a placeholder)
    assert v['topics.imu'] == '/imu'


@pytest.mark.parametrize('log', REAL_LOGS, ids=lambda p: p.name)
def test_the_skeleton_of_every_real_log_loads_and_says_how_it_was_found(log, tmp_path):
    generated = autoconfig.for_input(log)
    settings = loads(generated.text(), tmp_path)
    config.check_runnable(settings, need_input_bag=False)
    est = settings.estimator
    assert est.imu.accel_noise_density == 0 and est.imu.gyro_noise_density == 0  # the fit estimates them
    assert 'm/s^2/sqrt(Hz) (' in generated.text()  # the data's figure and how it was found
    assert not any(est.pose.attitude_sigma[:2])  # the autopilot's own attitude is never a measurement
    assert est.prior['accel_bias_x'][1] > 0  # a calibrated IMU: priors on its biases
    if log.name == 'gps_interference.ulg':  # no GNSS fix at all: the external vision instead
        assert settings.topics.pose == '/pose' and 'gnss' not in [s.name for s in est.sources]
        assert any('312 of 312 samples without a 3D fix' in n for n in generated.notes)
    else:
        gnss = next(s for s in est.sources if s.kind == 'navsatfix')
        assert gnss.sigma_from_covariance  # the receiver's reported accuracy per fix
