"""Autopilot logs into the contract (importers): every conversion of each format both ways, and the
mapping of small synthetic PX4 topics and ArduPilot messages whose true answer is known (a level
vehicle facing north, east or anywhere, with a GNSS that has or lacks a fix)."""

from __future__ import annotations

import numpy as np
import pytest

from flight_state_estimator.core.frames import R_nb_from_ros_quaternion, exp_so3, ros_quaternion_from_R_nb
from flight_state_estimator.core.transform_tree import TransformTree
from flight_state_estimator.errors import InputError
from flight_state_estimator.importers import ardupilot, px4, record_for

RNG = np.random.default_rng(14)
G = 9.80665


def random_quaternions(n: int = 7) -> np.ndarray:
    return ros_quaternion_from_R_nb(exp_so3(RNG.normal(scale=1.0, size=(n, 3))))


def same_rotation(q1: np.ndarray, q2: np.ndarray) -> bool:
    return np.allclose(R_nb_from_ros_quaternion(q1), R_nb_from_ros_quaternion(q2), atol=1e-12)


# ------------------------------------------------------------------------------------- PX4 conversions


def test_px4_body_and_world_axes_both_ways():
    v = RNG.normal(size=(5, 3))
    np.testing.assert_allclose(px4.flu_from_frd([[1.0, 2.0, 3.0]]), [[1.0, -2.0, -3.0]])
    np.testing.assert_allclose(
        px4.enu_from_ned([[1.0, 2.0, 3.0]]), [[2.0, 1.0, -3.0]]
    )  # north 1, east 2, down 3
    np.testing.assert_allclose(px4.frd_from_flu(px4.flu_from_frd(v)), v)
    np.testing.assert_allclose(px4.ned_from_enu(px4.enu_from_ned(v)), v)


def test_px4_quaternions_both_ways():
    # identity FRD -> NED: nose north, level = ROS yaw 90 deg (nose along ENU y)
    q = px4.ros_quaternion(np.array([[1.0, 0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(q, [[0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)]], atol=1e-12)
    # PX4 yaw +90 deg about down (nose east) = ROS yaw 0 (nose along ENU x)
    q_east = px4.ros_quaternion(np.array([[np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]]))
    np.testing.assert_allclose(np.abs(q_east), [[0.0, 0.0, 0.0, 1.0]], atol=1e-12)
    ros = random_quaternions()
    assert same_rotation(px4.ros_quaternion(px4.px4_quaternion(ros)), ros)
    w_first = px4.px4_quaternion(ros)
    assert (w_first[:, 0] >= 0).all()
    np.testing.assert_allclose(
        np.abs(px4.px4_quaternion(px4.ros_quaternion(w_first))), np.abs(w_first), atol=1e-12
    )


def test_px4_units_both_ways():
    b = np.array([[0.21, -0.01, 0.42]])  # gauss
    np.testing.assert_allclose(px4.tesla_from_gauss(b), [[2.1e-5, -1e-6, 4.2e-5]])
    np.testing.assert_allclose(px4.gauss_from_tesla(px4.tesla_from_gauss(b)), b)
    us = np.array([1710773350354000, 274703728], dtype=np.uint64)
    np.testing.assert_array_equal(px4.microseconds(px4.seconds(us)), us)
    lat, lon, h = px4._geodetic(
        {'lat': np.array([473977418]), 'lon': np.array([85455939]), 'alt_ellipsoid': np.array([488005])}
    )
    np.testing.assert_allclose([lat[0], lon[0], h[0]], [47.3977418, 8.5455939, 488.005])


# ------------------------------------------------------------------------------------- PX4 mapping


def px4_topics(n: int = 400, *, fix_type: int = 3, yaw_deg: float = 0.0) -> dict:
    """A level vehicle at rest, nose at PX4 yaw ``yaw_deg`` (clockwise from north), 200 Hz IMU, 10 Hz GNSS."""
    t = 1_000_000 + np.arange(n) * 5000  # us
    tg = t[::20]
    m = tg.size
    yaw = np.deg2rad(yaw_deg)
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    field_ned = np.array([0.21, 0.0, 0.42])  # gauss, magnetic north, down
    c, s = np.cos(yaw), np.sin(yaw)
    field_frd = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) @ field_ned  # R^T m_n
    sc = {
        'timestamp': t,
        'accelerometer_timestamp_relative': np.zeros(n),
        'accelerometer_clipping': np.zeros(n),
        **{f'gyro_rad[{i}]': np.full(n, 0.01 * (i + 1)) for i in range(3)},
        **{f'accelerometer_m_s2[{i}]': np.full(n, (0.0, 0.0, -G)[i]) for i in range(3)},
    }
    gps = {
        'timestamp': tg,
        'timestamp_sample': tg - 1000,
        'latitude_deg': np.full(m, 47.0),
        'longitude_deg': np.full(m, 8.0),
        'altitude_ellipsoid_m': np.full(m, 500.0),
        'altitude_msl_m': np.full(m, 450.0),
        'eph': np.full(m, 0.8),
        'epv': np.full(m, 1.5),
        'fix_type': np.where(np.arange(m) < 3, 0, fix_type),
        's_variance_m_s': np.full(m, 0.2),
        'vel_n_m_s': np.full(m, 1.0),
        'vel_e_m_s': np.full(m, 2.0),
        'vel_d_m_s': np.full(m, -0.5),
        'vel_ned_valid': np.ones(m),
        'jamming_indicator': np.full(m, 40),
    }
    mag = {
        'timestamp': tg,
        'timestamp_sample': tg,
        **{f'magnetometer_ga[{i}]': np.full(m, field_frd[i]) for i in range(3)},
    }
    air = {'timestamp': tg, 'timestamp_sample': tg, 'baro_pressure_pa': np.full(m, 95000.0)}
    att = {'timestamp': tg, 'timestamp_sample': tg, **{f'q[{i}]': np.full(m, q[i]) for i in range(4)}}
    bias = {
        'timestamp': tg,
        **{f'accel_bias[{i}]': np.full(m, 0.01 * (i + 1)) for i in range(3)},
        **{f'gyro_bias[{i}]': np.full(m, 0.001 * (i + 1)) for i in range(3)},
    }
    return {
        'sensor_combined': [sc],
        'vehicle_gps_position': [gps],
        'vehicle_magnetometer': [mag],
        'vehicle_air_data': [air],
        'vehicle_attitude': [att],
        'estimator_sensor_bias': [bias],
    }


PARAMETERS = {
    'EKF2_GPS_DELAY': 110.0,
    'EKF2_GPS_POS_X': 0.3,
    'EKF2_GPS_POS_Y': -0.1,
    'EKF2_GPS_POS_Z': -0.2,
    'EKF2_IMU_POS_X': 0.1,
    'EKF2_IMU_POS_Y': 0.0,
    'EKF2_IMU_POS_Z': 0.0,
    'EKF2_MAG_DECL': 3.0,
}


def test_px4_topics_map_into_ros_frames():
    flight = px4.flight_from_topics(px4_topics(), PARAMETERS, source='synthetic', log_format='ulog')
    r = flight.record
    np.testing.assert_allclose(r.imu.linear_acceleration, np.tile([0.0, 0.0, G], (400, 1)))  # +g up, FLU
    np.testing.assert_allclose(r.imu.angular_velocity[0], [0.01, -0.02, -0.03])
    assert r.imu.t[0] == pytest.approx(1.0) and r.imu.frame_id == 'base_link'
    gnss = r.source_named('gnss')
    assert gnss.t.size == 17 and flight.gnss_status == 'fixed'  # 3 of 20 without a fix dropped
    assert gnss.t[0] == pytest.approx(1.299)  # timestamp_sample, the sample time
    np.testing.assert_allclose(np.diagonal(gnss.data['position_covariance'][0]), [0.64, 0.64, 2.25])
    assert gnss.data['altitude'][0] == 500.0  # ellipsoidal, as NavSatFix has it
    vel = r.source_named('gnss_velocity')
    np.testing.assert_allclose(vel.data['velocity'][0], [2.0, 1.0, 0.5])  # ENU of NED (1, 2, -0.5)
    np.testing.assert_allclose(np.diagonal(vel.data['velocity_covariance'][0]), [0.04] * 3)
    np.testing.assert_allclose(r.source_named('mag').data['magnetic_field'][0], [2.1e-5, 0.0, -4.2e-5])
    assert r.source_named('baro').data['fluid_pressure'][0] == 95000.0
    assert (
        'GNSS: 3 of 20 samples without a 3D fix (fix_type < 3) dropped, jamming_indicator 40..40'
        in flight.notes
    )
    ref = r.reference_named('odometry')
    np.testing.assert_allclose(
        np.abs(ref.data['orientation'][0]), [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12
    )
    bias = r.reference_named('sensor_bias')
    np.testing.assert_allclose(bias.data['accel_bias'][0], [0.01, -0.02, -0.03])
    assert r.map_origin == (47.0, 8.0, 500.0)


def test_px4_parameters_become_config_values():
    flight = px4.flight_from_topics(px4_topics(), PARAMETERS, source='synthetic', log_format='ulog')
    config = {c.key: c for c in flight.config}
    assert config['sources.gnss.delay'].value == pytest.approx(0.11)
    assert config['sources.gnss_velocity.delay'].origin == 'EKF2_GPS_DELAY 110 ms'
    # antenna 0.2 m ahead of the IMU, 0.1 m left, 0.2 m above: FRD (0.2, -0.1, -0.2) -> FLU (0.2, 0.1, 0.2)
    np.testing.assert_allclose(config['sources.gnss.lever_arm'].value, [0.2, 0.1, 0.2])
    assert config['sources.mag.declination'].value == pytest.approx(np.deg2rad(3.0), abs=1e-6)
    assert (
        config['imu.gyro_noise_density'].value >= 0.0
        and 'estimates' in config['imu.gyro_noise_density'].origin
    )
    assert config['sources.map_origin'].value == [47.0, 8.0, 500.0]


def test_a_gnss_without_any_fix_is_named_and_left_out():
    flight = px4.flight_from_topics(px4_topics(fix_type=0), {}, source='synthetic', log_format='ulog')
    assert flight.gnss_status == 'no_fix' and flight.record.source_named('gnss') is None
    assert flight.record.map_origin is None
    assert any('20 of 20 samples without a 3D fix' in n for n in flight.notes)


def test_a_log_without_imu_is_refused_in_one_line():
    topics = px4_topics()
    del topics['sensor_combined']
    with pytest.raises(InputError, match=r'^synthetic: no IMU: the log has neither sensor_combined'):
        px4.flight_from_topics(topics, {}, source='synthetic', log_format='ulog')


def test_an_accelerometer_sampled_apart_is_interpolated_onto_the_gyro_stamps():
    topics = px4_topics()
    sc = topics['sensor_combined'][0]
    sc['accelerometer_timestamp_relative'] = np.full(400, -2500)  # half a sample earlier
    sc['accelerometer_m_s2[0]'] = np.arange(400) * 0.1  # a ramp: the gyro-time value is half a step on
    imu, _ = px4.imu_series(topics, 'synthetic')
    np.testing.assert_allclose(imu.linear_acceleration[1:-1, 0], np.arange(1, 399) * 0.1 + 0.05)


def test_record_for_takes_the_configured_sources_by_topic():
    from flight_state_estimator.core.options import SourceOptions
    from flight_state_estimator.params.names import TopicNames

    flight = px4.flight_from_topics(px4_topics(), {}, source='synthetic', log_format='ulog')
    wanted = [SourceOptions('fix', 'navsatfix', '/gnss/fix', (1.0,) * 3, (False,) * 3)]
    record = record_for(flight, TopicNames(), wanted)
    assert [s.name for s in record.sources] == ['fix'] and record.sources[0].t.size == 17
    with pytest.raises(
        InputError,
        match=r'topic /gps of source fix \(navsatfix\) is not in the log; topics of the '
        r'log: /imu \(imu\), /gnss/fix \(navsatfix\)',
    ):
        record_for(
            flight, TopicNames(), [SourceOptions('fix', 'navsatfix', '/gps', (1.0,) * 3, (False,) * 3)]
        )
    with pytest.raises(InputError, match=r'sources.fix.type is point; fix sources.fix.type'):
        record_for(
            flight, TopicNames(), [SourceOptions('fix', 'point', '/gnss/fix', (1.0,) * 3, (False,) * 3)]
        )


# ------------------------------------------------------------------------------------- ArduPilot


def test_ardupilot_euler_angles_both_ways():
    # roll 0, pitch 0, yaw 90 deg (nose east) = ROS yaw 0
    np.testing.assert_allclose(
        np.abs(ardupilot.ros_quaternion_from_euler_deg([0.0], [0.0], [90.0])),
        [[0.0, 0.0, 0.0, 1.0]],
        atol=1e-12,
    )
    # nose up 10 deg (ArduPilot pitch +10) = ROS pitch -10 deg
    q = ardupilot.ros_quaternion_from_euler_deg([0.0], [10.0], [90.0])
    R = R_nb_from_ros_quaternion(q)[0]  # FRD -> NED: the nose (FRD x) points up (NED z < 0)
    assert R[2, 0] == pytest.approx(-np.sin(np.deg2rad(10.0)))
    roll, pitch, yaw = RNG.uniform(-80, 80, 6), RNG.uniform(-80, 80, 6), RNG.uniform(0, 360, 6)
    back = ardupilot.euler_deg_from_ros_quaternion(ardupilot.ros_quaternion_from_euler_deg(roll, pitch, yaw))
    np.testing.assert_allclose(np.column_stack(back), np.column_stack([roll, pitch, yaw]), atol=1e-9)


def test_ardupilot_units_and_velocity_both_ways():
    np.testing.assert_allclose(
        ardupilot.tesla_from_milligauss([[217.0, 4.0, -586.0]]), [[2.17e-5, 4e-7, -5.86e-5]]
    )
    b = RNG.normal(size=(4, 3)) * 1e-5
    np.testing.assert_allclose(ardupilot.tesla_from_milligauss(ardupilot.milligauss_from_tesla(b)), b)
    np.testing.assert_allclose(ardupilot.ned_velocity([2.0], [90.0], [0.5]), [[0.0, 2.0, 0.5]], atol=1e-12)
    v = RNG.normal(size=(6, 3))
    np.testing.assert_allclose(ardupilot.ned_velocity(*ardupilot.speed_course(v)), v, atol=1e-12)


def ardupilot_messages(n: int = 200, *, old: bool = False) -> dict:
    """A level copter at rest, nose east (yaw 90), 50 Hz IMU, 5 Hz GPS; 2015 fields (TimeMS) or modern."""
    t = 10_000 + np.arange(n) * 20  # ms
    tg = t[::10]
    m = tg.size
    time = {'TimeMS': t} if old else {'TimeUS': t * 1000}
    gtime = {'TimeMS': np.full(m, 603882400), 'T': tg} if old else {'TimeUS': tg * 1000}
    imu = {
        **time,
        'GyrX': np.full(n, 0.01),
        'GyrY': np.full(n, 0.02),
        'GyrZ': np.full(n, 0.03),
        'AccX': np.zeros(n),
        'AccY': np.zeros(n),
        'AccZ': np.full(n, -G),
    }
    gps = {
        **gtime,
        'Status': np.where(np.arange(m) < 2, 1, 3),
        'Lat': np.full(m, -35.36),
        'Lng': np.full(m, 149.16),
        'Alt': np.full(m, 590.0),
        'Spd': np.full(m, 2.0),
        'GCrs': np.full(m, 90.0),
        'VZ': np.full(m, 0.5),
        'HDop': np.full(m, 1.2),
    }
    mag = {**time, 'MagX': np.full(n, 0.0), 'MagY': np.full(n, -217.0), 'MagZ': np.full(n, -586.0)}
    ekf = {
        **time,
        'Roll': np.zeros(n),
        'Pitch': np.zeros(n),
        'Yaw': np.full(n, 90.0),
        'VN': np.zeros(n),
        'VE': np.full(n, 2.0),
        'VD': np.zeros(n),
        'PN': np.zeros(n),
        'PE': np.zeros(n),
        'PD': np.zeros(n),
    }
    out = {
        'IMU': imu,
        'GPS': gps,
        'MAG': mag,
        'BARO': {**time, 'Press': np.full(n, 95167.0)},
        'EKF1' if old else 'XKF1': ekf,
    }
    if old:  # the 2015 u-blox accuracy message
        out['UBX3'] = {
            'TimeMS': tg,
            'hAcc': np.full(m, 0.9),
            'vAcc': np.full(m, 1.4),
            'sAcc': np.full(m, 0.2),
        }
    else:
        out['GPA'] = {
            'TimeUS': tg * 1000,
            'HAcc': np.full(m, 0.9),
            'VAcc': np.full(m, 1.4),
            'SAcc': np.full(m, 0.2),
        }
    return out


@pytest.mark.parametrize('old', [False, True])
def test_ardupilot_messages_map_into_ros_frames(old):
    params = {
        'GPS_DELAY_MS': 120.0,
        'GPS_POS1_X': 0.2,
        'GPS_POS1_Y': 0.0,
        'GPS_POS1_Z': -0.1,
        'COMPASS_DEC': 0.21,
    }
    flight = ardupilot.flight_from_messages(ardupilot_messages(old=old), params, source='synthetic')
    r = flight.record
    np.testing.assert_allclose(r.imu.linear_acceleration[0], [0.0, 0.0, G])
    np.testing.assert_allclose(r.imu.angular_velocity[0], [0.01, -0.02, -0.03])
    assert r.imu.t[0] == pytest.approx(10.0)
    gnss = r.source_named('gnss')
    assert gnss.t.size == 18 and gnss.t[0] == pytest.approx(10.4)  # boot time (old: T, not GPS TimeMS)
    np.testing.assert_allclose(np.diagonal(gnss.data['position_covariance'][0]), [0.81, 0.81, 1.96])
    np.testing.assert_allclose(
        r.source_named('gnss_velocity').data['velocity'][0], [2.0, 0.0, -0.5], atol=1e-12
    )
    np.testing.assert_allclose(r.source_named('mag').data['magnetic_field'][0], [0.0, 2.17e-5, 5.86e-5])
    ref = r.reference_named('odometry')
    np.testing.assert_allclose(np.abs(ref.data['orientation'][0]), [0.0, 0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(ref.data['velocity'][0], [2.0, 0.0, 0.0])
    config = {c.key: c.value for c in flight.config}
    assert config['sources.gnss.delay'] == pytest.approx(0.12) and config['sources.mag.declination'] == 0.21
    np.testing.assert_allclose(config['sources.gnss.lever_arm'], [0.2, 0.0, 0.1])  # FRD z -0.1 = 0.1 m up


def test_an_ardupilot_log_without_imu_is_refused_in_one_line():
    messages = ardupilot_messages()
    del messages['IMU']
    with pytest.raises(InputError, match=r'^synthetic: no IMU: the log has no IMU messages'):
        ardupilot.flight_from_messages(messages, {}, source='synthetic')


# ------------------------------------------------------------------------------------- TF


def test_transform_tree_both_ways():
    half = np.sqrt(0.5)
    edges = [
        ('base_link', 'imu_link', np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, half, half])),  # yaw 90
        ('imu_link', 'gps', np.array([0.0, 0.5, 0.2]), np.array([0.0, 0.0, 0.0, 1.0])),
    ]
    tree = TransformTree(edges)
    R, t = tree.pose_in('base_link', 'gps')
    np.testing.assert_allclose(t, [0.1 - 0.5, 0.0, 0.2], atol=1e-12)  # imu's y is base_link's -x
    R_back, t_back = tree.pose_in('gps', 'base_link')
    np.testing.assert_allclose(R_back, R.T, atol=1e-12)
    np.testing.assert_allclose(t_back, -R.T @ t, atol=1e-12)
    assert tree.pose_in('base_link', 'nowhere') is None


def test_sensors_are_rotated_into_base_link_and_lever_arms_come_from_the_tree(caplog):
    from flight_state_estimator.core.options import EstimatorOptions, SourceOptions
    from flight_state_estimator.core.records import FlightRecord, ImuSeries, SourceSeries
    from flight_state_estimator.sensor_frames import to_base_link

    half = np.sqrt(0.5)
    edges = (
        ('base_link', 'imu_link', np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, half, half])),
        ('base_link', 'gps', np.array([0.3, 0.0, 0.2]), np.array([0.0, 0.0, 0.0, 1.0])),
    )
    n = 5
    imu = ImuSeries(
        np.arange(n) * 0.01,
        np.tile([1.0, 0.0, 0.0], (n, 1)),
        np.tile([0.0, 0.0, G], (n, 1)),
        frame_id='imu_link',
    )
    fix = SourceSeries(
        'gnss', 'point', '/fix', np.arange(n) * 0.1, {'position': np.zeros((n, 3))}, frame_id='gps'
    )
    options = EstimatorOptions(sources=(SourceOptions('gnss', 'point', '/fix', (1.0,) * 3, (False,) * 3),))
    record, out = to_base_link(FlightRecord(imu=imu, sources=(fix,), transforms=edges), options)
    np.testing.assert_allclose(record.imu.angular_velocity[0], [0.0, 1.0, 0.0], atol=1e-12)  # imu x = base y
    np.testing.assert_allclose(record.imu.linear_acceleration[0], [0.0, 0.0, G], atol=1e-12)
    np.testing.assert_allclose(out.sources[0].lever_arm, [0.2, 0.0, 0.2])  # antenna minus IMU, base_link
    given = EstimatorOptions(
        sources=(SourceOptions('gnss', 'point', '/fix', (1.0,) * 3, (False,) * 3, lever_arm=(1.0, 0.0, 0.0)),)
    )
    assert to_base_link(FlightRecord(imu=imu, sources=(fix,), transforms=edges), given)[1].sources[
        0
    ].lever_arm == (1.0, 0.0, 0.0)  # the config's own lever arm wins, with a warning
    assert 'overrides the TF tree' in caplog.text
    lost = ImuSeries(imu.t, imu.angular_velocity, imu.linear_acceleration, frame_id='imu_2')
    with pytest.raises(
        InputError, match=r'IMU \(imu_2\): frame imu_2 is not connected to base_link in the bag'
    ):
        to_base_link(FlightRecord(imu=lost, transforms=edges), EstimatorOptions())
    untouched, _ = to_base_link(
        FlightRecord(imu=lost), EstimatorOptions()
    )  # no tree at all: taken as base_link
    np.testing.assert_array_equal(untouched.imu.angular_velocity, imu.angular_velocity)
    rotated, _ = to_base_link(FlightRecord(imu=imu), EstimatorOptions(), imu_rotation=(0.0, 0.0, np.pi / 2))
    np.testing.assert_allclose(rotated.imu.angular_velocity[0], [0.0, 1.0, 0.0], atol=1e-12)  # imu.rotation
