"""Additional measurement sources through bags: every message type written and read back, invalid
samples dropped and counted, wrong / missing topics named; geodesy into the map frame; `fse info` and
`fse estimate` on the simulated multi-source flight."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from flight_state_estimator import bagio
from flight_state_estimator import params as config
from flight_state_estimator.core.options import EstimatorOptions, SourceOptions
from flight_state_estimator.core.records import FlightRecord, ImuSeries, SourceSeries
from flight_state_estimator.errors import ConfigError, InputError
from flight_state_estimator.geodesy import enu_from_geodetic, localize
from flight_state_estimator.sim import flight as sim
from flight_state_estimator.sim.truth import load_truth

N = 40
T0 = 1_700_000_000.0


def imu(n: int = 200, orientation: bool = False) -> ImuSeries:
    t = T0 + np.arange(n) * 0.01
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)) if orientation else None
    return ImuSeries(t, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.8], (n, 1)), q)


def sources() -> tuple[SourceSeries, ...]:
    t = T0 + 0.003 + np.arange(N) * 0.04
    ramp = np.linspace(0.0, 1.0, N)
    cov = np.tile(np.diag([4.0, 4.0, 9.0]), (N, 1, 1))
    return (
        SourceSeries(
            'trk',
            'pose_covariance',
            '/tracker',
            t,
            {
                'position': np.column_stack([ramp, 2 * ramp, 3 + ramp]),
                'orientation': np.tile([0.0, 0.0, 0.0, 1.0], (N, 1)),
                'position_covariance': cov,
            },
        ),
        SourceSeries('opt', 'point', '/optical', t, {'position': np.column_stack([ramp, -ramp, ramp])}),
        SourceSeries(
            'gnss',
            'navsatfix',
            '/gnss/fix',
            t,
            {
                'latitude': 47.0 + 1e-5 * ramp,
                'longitude': 8.0 + 1e-5 * ramp,
                'altitude': 400.0 + ramp,
                'status': np.where(np.arange(N) < 3, -1.0, 0.0),
                'position_covariance': cov,
                'covariance_known': np.ones(N),
            },
        ),
        SourceSeries(
            'radar',
            'radar',
            '/radar',
            t,
            {'range': 1000.0 + ramp, 'azimuth': 0.5 + 0 * ramp, 'elevation': 0.05 + 0 * ramp},
            frame_id='radar_site',
        ),
        SourceSeries('baro', 'baro', '/baro', t, {'fluid_pressure': 95000.0 + ramp}),
        SourceSeries(
            'radalt',
            'altitude',
            '/radalt',
            t,
            {'range': 30.0 + ramp, 'max_range': np.where(np.arange(N) < 2, 10.0, 100.0)},
        ),
        SourceSeries('vel', 'gnss_velocity', '/gnss/velocity', t,
                     {'velocity': np.column_stack([ramp, -2 * ramp, 0.1 + ramp]),
                      'velocity_covariance': np.tile(np.diag([0.01, 0.01, 0.04]), (N, 1, 1))},
                     frame_id='map'),
        SourceSeries('mag', 'magnetometer', '/mag', t,
                     {'magnetic_field': np.column_stack([2e-5 + 1e-6 * ramp, -1e-6 * ramp, -4.4e-5 + 0 * ramp
                                                         ]),
                      'magnetic_field_covariance': np.tile(np.eye(3) * 1e-14, (N, 1, 1))},
                     frame_id='base_link'),
    )


def options_for(series: tuple[SourceSeries, ...]) -> list[SourceOptions]:
    dims = {'baro': 1, 'altitude': 1}
    return [
        SourceOptions(s.name, s.kind, s.topic, (1.0,) * dims.get(s.kind, 3), (False,) * dims.get(s.kind, 3))
        for s in series
    ]


@pytest.fixture
def bag(tmp_path):
    path = tmp_path / 'sources'
    bagio.write_input_bag(path, FlightRecord(imu=imu(orientation=True), sources=sources()))
    return path


def test_every_source_type_round_trips(bag, caplog):
    written = {s.name: s for s in sources()}
    with caplog.at_level(logging.WARNING):
        record = bagio.read_flight(
            bag, need_pose=False, need_air_data=False, sources=options_for(tuple(written.values()))
        )
    read = {s.name: s for s in record.sources}
    assert list(read) == list(written)
    for name in ('trk', 'opt', 'radar', 'baro', 'vel', 'mag'):
        np.testing.assert_allclose(read[name].t, written[name].t, atol=1e-9)
        for key, value in read[name].data.items():
            np.testing.assert_allclose(value, written[name].data[key], err_msg=f'{name}.{key}')
    assert read['radar'].frame_id == 'radar_site' and read['opt'].frame_id == 'map'
    # three fixes without a fix (status -1) and two ranges beyond max_range are dropped, and counted
    assert read['gnss'].t.size == N - 3 and read['radalt'].t.size == N - 2
    np.testing.assert_allclose(read['gnss'].data['latitude'], written['gnss'].data['latitude'][3:])
    np.testing.assert_allclose(read['radalt'].data['range'], written['radalt'].data['range'][2:], rtol=1e-6)
    assert 'source gnss (/gnss/fix): 3 of 40 samples without a fix (status < 0) dropped' in caplog.text
    assert 'source radalt (/radalt): 2 of 40 samples out of range' in caplog.text


def test_the_imu_orientation_is_a_source(bag):
    record = bagio.read_flight(
        bag,
        need_pose=False,
        need_air_data=False,
        sources=[SourceOptions('ahrs', 'imu_orientation', '/imu', (1.0,) * 3, (False,) * 3)],
    )
    np.testing.assert_allclose(record.sources[0].data['orientation'], record.imu.orientation)


def test_an_imu_without_orientation_is_named(tmp_path):
    path = tmp_path / 'no_ahrs'
    bagio.write_input_bag(path, FlightRecord(imu=imu(orientation=False)))
    with pytest.raises(InputError, match='source ahrs: the Imu messages on /imu carry no orientation'):
        bagio.read_flight(
            path,
            need_pose=False,
            need_air_data=False,
            sources=[SourceOptions('ahrs', 'imu_orientation', '/imu', (1.0,) * 3, (False,) * 3)],
        )


def test_missing_and_mistyped_source_topics_are_named(bag):
    with pytest.raises(
        InputError,
        match=r'topic /radar_b of source rb \(geometry_msgs/msg/Vector3Stamped or '
        r'geometry_msgs/msg/PointStamped\) not in the bag; topics present: .*set '
        r'sources.rb.topic',
    ):
        bagio.read_flight(
            bag,
            need_pose=False,
            need_air_data=False,
            sources=[SourceOptions('rb', 'radar', '/radar_b', (1.0,) * 3, (False,) * 3)],
        )
    with pytest.raises(
        InputError,
        match=r'topic /baro of source b has type sensor_msgs/msg/FluidPressure, but '
        r'sources.b.type navsatfix reads sensor_msgs/msg/NavSatFix',
    ):
        bagio.read_flight(
            bag,
            need_pose=False,
            need_air_data=False,
            sources=[SourceOptions('b', 'navsatfix', '/baro', (1.0,) * 3, (False,) * 3)],
        )


def test_every_fix_without_a_fix_is_an_error(tmp_path):
    gnss = sources()[2]
    gnss.data['status'] = np.full(N, -1.0)
    path = tmp_path / 'nofix'
    bagio.write_input_bag(path, FlightRecord(imu=imu(), sources=(gnss,)))
    with pytest.raises(InputError, match='source gnss .*every sample is without a fix'):
        bagio.read_flight(path, need_pose=False, need_air_data=False, sources=options_for((gnss,)))


def test_non_finite_source_values_are_named(tmp_path):
    radar = sources()[3]
    radar.data['range'][5] = np.nan
    path = tmp_path / 'nan'
    bagio.write_input_bag(path, FlightRecord(imu=imu(), sources=(radar,)), validate=False)
    with pytest.raises(InputError, match=r'topic /radar: vector.x is nan at stamp .* \(index 5\)'):
        bagio.read_flight(path, need_pose=False, need_air_data=False, sources=options_for((radar,)))


def test_localize_about_a_stated_origin_and_the_first_fix():
    gnss = sources()[2]
    radar = SourceOptions('r', 'radar', '/r', (1.0,) * 3, (False,) * 3, site_geodetic=(47.0, 8.0, 400.0))
    record = FlightRecord(imu=imu(), sources=(gnss,))
    options = EstimatorOptions(
        sources=(SourceOptions('gnss', 'navsatfix', '/gnss/fix', (1.0,) * 3, (False,) * 3), radar),
        map_origin=(47.0, 8.0, 390.0),
    )
    local, opts = localize(record, options)
    position = local.sources[0].data['position']
    np.testing.assert_allclose(position[0], [0.0, 0.0, 10.0], atol=1e-6)  # 10 m above the stated origin
    # 1e-5 deg of longitude and latitude at 47 N: a cos(lat) / W and a (1 - e^2) / W^3 per rad (WGS-84)
    np.testing.assert_allclose(position[-1, :2], [0.7605, 1.1117], atol=1e-3)
    np.testing.assert_allclose(opts.sources[1].site, [0.0, 0.0, 10.0], atol=1e-6)
    assert opts.sources[1].site_geodetic is None and local.map_origin == (47.0, 8.0, 390.0)
    first, _ = localize(record, EstimatorOptions(sources=options.sources[:1]))
    np.testing.assert_allclose(first.sources[0].data['position'][0], 0.0, atol=1e-9)
    assert first.map_origin == (47.0, 8.0, 400.0)
    np.testing.assert_allclose(enu_from_geodetic([47.0], [8.0], [400.0], (47.0, 8.0, 400.0)), 0.0, atol=1e-9)


def test_a_geodetic_site_without_an_origin_is_a_config_error():
    radar = SourceOptions('r', 'radar', '/r', (1.0,) * 3, (False,) * 3, site_geodetic=(47.0, 8.0, 400.0))
    with pytest.raises(ConfigError, match='sources.r.site_geodetic needs the map origin'):
        localize(FlightRecord(imu=imu()), EstimatorOptions(sources=(radar,)))


@pytest.fixture(scope='module')
def multi_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('multi') / 'multi'
    sim.write_simulation(path, sim.simulate('multi_source', 0, duration=40.0))
    return path


def test_info_lists_the_sources_and_its_skeleton_is_a_valid_config(multi_bag, run_fse, tmp_path):
    proc = run_fse(['info', multi_bag])
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert 'measurement sources (config sources.*):' in out
    for line in (
        '/radar_a: radar (geometry_msgs/msg/Vector3Stamped, 800 messages, 20.00 Hz, frame radar_a)',
        '/gnss: navsatfix (sensor_msgs/msg/NavSatFix, 200 messages, 5.00 Hz',
        '/baro: baro (sensor_msgs/msg/FluidPressure',
        '/radalt: altitude (sensor_msgs/msg/Range',
        '/imu: imu_orientation (sensor_msgs/msg/Imu',
    ):
        assert line in out, line
    assert 'suggested config: multi_source' in out
    assert 'generated config (fse info IN --config-skeleton' in out
    skeleton = run_fse(['info', multi_bag, '--config-skeleton'])
    path = tmp_path / 'skeleton.yaml'
    path.write_text(skeleton.stdout)
    options = config.load_settings(path).estimator
    assert sorted(s.name for s in options.sources) == ['ahrs', 'baro', 'gnss', 'radalt', 'radar_a', 'radar_b']
    assert {s.name: s.kind for s in options.sources}['radalt'] == 'altitude'


def test_estimate_reports_every_source_bias(multi_bag, run_fse, tmp_path):
    out = tmp_path / 'out'
    proc = run_fse(['estimate', multi_bag, '-o', out, '-c', 'multi_source'])
    assert proc.returncode == 0, proc.stderr
    rows = {r.name: r for r in bagio.read_output(out).parameters}
    truth = load_truth(multi_bag).parameters
    for name, unit in (
        ('radar_a_range_bias', 'm'),
        ('radar_b_azimuth_bias', 'rad'),
        ('baro_altitude_bias', 'm'),
        ('radalt_height_bias', 'm'),
        ('ahrs_misalignment_z', 'rad'),
    ):
        row = rows[name]
        assert row.unit == unit and row.free and row.std_error > 0
        assert abs(row.value - truth[name]) < 4 * row.std_error, row
    summary = bagio.read_output(out).summary
    assert summary['map_origin'] == [47.2, 8.5, 450.0]
    assert {'radar_a.range', 'baro.altitude', 'gnss.x', 'ahrs.rot_z'} <= set(summary['residuals'])
    assert any(line.startswith('radar_a_range_bias') for line in proc.stdout.splitlines())
