"""Autopilot logs and the bags of real stacks, end to end: `fse import`, `fse estimate LOG` without -c,
a px4_msgs bag written here from a ULog (the same estimate), a MAVROS bag, an ArduPilot DataFlash log,
and bad logs (truncated, no IMU, no GNSS) as one-line errors.

Real logs: ../shared/realdata (PX4) and test/data (ArduPilot, a PX4 flight with GNSS; see its README)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from flight_state_estimator import autoconfig, bagio, cli
from flight_state_estimator import params as config
from flight_state_estimator.importers import TOPICS, read_log
from flight_state_estimator.params.names import FrameNames, TopicNames

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT / '..' / 'shared' / 'realdata'
SAMPLE = SHARED / 'sample_px4_events.ulg'
INTERFERENCE = SHARED / 'gps_interference.ulg'
DATA = ROOT / 'test' / 'data'
ARDUPILOT = DATA / 'log171_first_1300000_bytes.bin'
PX4_MSGS = {
    'sensor_combined': 'SensorCombined',
    'vehicle_gps_position': 'SensorGps',
    'vehicle_air_data': 'VehicleAirData',
    'vehicle_magnetometer': 'VehicleMagnetometer',
    'vehicle_attitude': 'VehicleAttitude',
    'vehicle_local_position': 'VehicleLocalPosition',
    'estimator_sensor_bias': 'EstimatorSensorBias',
}
LEVER_ARM = (0.12, -0.05, 0.2)  # m, base_link FLU: the GNSS antenna of the TF tree of the px4_msgs bag


def summary_of(bag: Path) -> dict:
    return bagio.read_output(bag).summary


def fse(capsys, *args) -> tuple[int, str, str]:
    """`fse ARGS` in this process (faster than a subprocess): (exit code, stdout, stderr). The package
    logger gets back its handlers afterwards: `fse` points them at this test's captured stderr."""
    import logging

    logger = logging.getLogger('flight_state_estimator')
    saved = logger.handlers[:], logger.level, logger.propagate
    try:
        code = cli.main([str(a) for a in args])
    finally:
        logger.handlers[:], logger.level, logger.propagate = saved
    captured = capsys.readouterr()
    return code, captured.out, captured.err


# ------------------------------------------------------------------------------------------ fse import


def test_import_writes_the_contract_topics_and_the_bag_reads_as_the_log(capsys, tmp_path):
    bag = tmp_path / 'sample'
    code, out, err = fse(capsys, 'import', SAMPLE, '-o', bag)
    assert code == 0, err
    assert out.startswith(f'wrote {bag} (ulog, PX4 ')
    flight = read_log(SAMPLE)
    info = {t.name: t for t in bagio.describe_bag(bag).topics}
    for topic in (
        '/imu',
        '/gnss/fix',
        '/gnss/velocity',
        '/baro',
        '/mag',
        '/reference/odometry',
        '/reference/bias/accel',
        '/autopilot/parameters',
    ):
        assert topic in info, topic
    record = autoconfig.imported_bag(bag).record  # read back through bagio, by the topics of importers.TOPICS
    np.testing.assert_allclose(record.imu.t, flight.record.imu.t, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(record.imu.angular_velocity, flight.record.imu.angular_velocity)
    for name in ('gnss', 'gnss_velocity', 'baro', 'mag'):
        written, read = flight.record.source_named(name), record.source_named(name)
        for key, values in written.data.items():
            if key in read.data:
                np.testing.assert_allclose(read.data[key], values, rtol=1e-12, err_msg=f'{name}.{key}')
    ref, back = flight.record.reference_named('odometry'), record.reference_named('odometry')
    for key in ('orientation', 'position', 'velocity'):
        np.testing.assert_allclose(back.data[key], ref.data[key], atol=1e-12, err_msg=key)
    # the imported bag's generated config is the log's (its parameters went along)
    assert autoconfig.for_input(bag).values() == autoconfig.for_log(flight).values()
    assert fse(capsys, 'import', SAMPLE, '-o', bag) == (
        4,
        '',
        f'fse: error: {bag}: exists; allow replacing it with --overwrite\n',
    )


# ------------------------------------------------------------------------------ estimate without a config


def test_the_sitl_log_is_estimated_without_a_config_and_agrees_with_its_ekf2(capsys, tmp_path):
    out = tmp_path / 'out'
    code, _, err = fse(capsys, 'estimate', SAMPLE, '-o', out, '--set', 'solver.max_iterations=12')
    assert code in (0, 6, 7), err  # written, flagged when not converged / a poor fit
    assert f'fse: no -c: using the config generated from {SAMPLE}' in err
    ekf2 = summary_of(out)['references']['odometry']
    # the SITL vehicle hovers: roll and pitch within 1 deg of EKF2 and heading within 2 deg (both rest on
    # the same simulated sensors; their own error bars are about 0.5 deg here)
    assert ekf2['roll_rms_deg'] < 1.0 and ekf2['pitch_rms_deg'] < 1.0 and ekf2['yaw_rms_deg'] < 2.0, ekf2
    assert '/reference/odometry' in {t.name for t in bagio.describe_bag(out).topics}


def test_the_real_log_without_gnss_fix_uses_the_vision_it_has(capsys, tmp_path):
    out = tmp_path / 'out'
    code, _, err = fse(
        capsys,
        'estimate',
        INTERFERENCE,
        '-o',
        out,
        '--set',
        'window.end=20.0',
        '--set',
        'solver.max_iterations=20',
    )
    assert code in (0, 6, 7), err
    assert 'GNSS: 312 of 312 samples without a 3D fix (fix_type < 3) dropped, jamming_indicator 46..54' in err
    generated = autoconfig.for_input(INTERFERENCE).values()
    assert generated['topics.pose'] == TOPICS['pose'] and 'gnss' not in generated['sources.names']
    assert generated['pose.attitude_sigma'][:2] == [0.0, 0.0]  # vision measures yaw, not roll and pitch
    ekf2 = summary_of(out)['references']['odometry']
    assert ekf2['attitude_rms_deg'] < 5.0 and ekf2['position_rms_m'] < 0.2, ekf2


# ----------------------------------------------------------------------------------- px4_msgs bags


def write_px4_bag(ulog: Path, bag: Path, lever_arm: tuple[float, float, float] = LEVER_ARM) -> None:
    """The ULog's topics as a px4_msgs ROS 2 bag (types from test/data/px4_msgs, stored in the .mcap) with
    a /tf_static tree base_link -> gps_link; record time = the PX4 timestamp."""
    from pyulog import ULog
    from rosbags.interfaces import Nodetype
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    for msg in PX4_MSGS.values():
        store.register(
            get_types_from_msg((DATA / 'px4_msgs' / f'{msg}.msg').read_text(), f'px4_msgs/msg/{msg}')
        )
    log = ULog(str(ulog), list(PX4_MSGS))
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for d in sorted((d for d in log.data_list if d.multi_id == 0), key=lambda d: d.name):
            msgtype = f'px4_msgs/msg/{PX4_MSGS[d.name]}'
            conn = writer.add_connection(f'/fmu/out/{d.name}', msgtype, typestore=store)
            n = len(d.data['timestamp'])
            columns = {}
            for name, (node, desc) in store.fielddefs[msgtype][1]:
                if node == Nodetype.ARRAY:
                    (_, (base, _)), size = desc
                    columns[name] = (
                        base,
                        np.column_stack([d.data.get(f'{name}[{i}]', np.zeros(n)) for i in range(size)]),
                    )
                else:
                    columns[name] = (desc[0], np.asarray(d.data.get(name, np.zeros(n))))
            for i in range(n):
                fields = {
                    name: np.asarray(v[i], dtype=base)
                    if v.ndim == 2
                    else (bool(v[i]) if base == 'bool' else float(v[i]) if 'float' in base else int(v[i]))
                    for name, (base, v) in columns.items()
                }
                writer.write(
                    conn,
                    int(d.data['timestamp'][i]) * 1000,
                    store.serialize_cdr(store.types[msgtype](**fields), msgtype),
                )
        T = store.types
        tf = T['geometry_msgs/msg/TransformStamped'](
            header=T['std_msgs/msg/Header'](
                stamp=T['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='base_link'
            ),
            child_frame_id='gps_link',
            transform=T['geometry_msgs/msg/Transform'](
                translation=T['geometry_msgs/msg/Vector3'](x=lever_arm[0], y=lever_arm[1], z=lever_arm[2]),
                rotation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        )
        conn = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage', typestore=store)
        writer.write(
            conn,
            int(log.start_timestamp) * 1000,
            store.serialize_cdr(T['tf2_msgs/msg/TFMessage'](transforms=[tf]), 'tf2_msgs/msg/TFMessage'),
        )


def test_a_px4_msgs_bag_with_a_tf_tree_gives_the_estimate_of_its_ulog(capsys, tmp_path):
    bag = tmp_path / 'px4'
    write_px4_bag(SAMPLE, bag)
    generated = autoconfig.for_input(bag).values()  # no parameters in a px4_msgs bag: the tree's lever arm
    assert generated['sources.gnss.lever_arm'] == list(LEVER_ARM)
    assert generated['sources.gnss_velocity.lever_arm'] == list(LEVER_ARM)
    # one config for both (the log's, with the tree's antenna), a short window and few iterations
    values = {
        **autoconfig.for_input(SAMPLE).values(),
        'sources.gnss.lever_arm': list(LEVER_ARM),
        'sources.gnss_velocity.lever_arm': list(LEVER_ARM),
        'window.end': 14.0,
        'solver.max_iterations': 4,
    }
    cfg = tmp_path / 'both.yaml'
    cfg.write_text(config.to_params_yaml(values))
    rows = {}
    for name, source in (('ulog', SAMPLE), ('bag', bag)):
        code, out, err = fse(capsys, 'estimate', source, '-o', tmp_path / name, '-c', cfg, '--json', '-q')
        assert code in (0, 6, 7), err
        rows[name] = {p['name']: p for p in json.loads(out)['parameters']}
    assert rows['ulog'].keys() == rows['bag'].keys()
    for name, p in rows['ulog'].items():
        q = rows['bag'][name]
        assert q['value'] == pytest.approx(p['value'], rel=1e-9, abs=1e-12), name
        assert q['std_error'] == pytest.approx(p['std_error'], rel=1e-9, abs=1e-12), name
    a, b = bagio.read_output(tmp_path / 'ulog').odometry, bagio.read_output(tmp_path / 'bag').odometry
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.orientation, a.orientation, rtol=0, atol=1e-12)


# ----------------------------------------------------------------------------------- MAVROS bags


def test_a_mavros_bag_is_read_with_its_fused_topics_as_references(tmp_path):
    import dataclasses

    from flight_state_estimator import pipeline
    from flight_state_estimator.core.records import FlightRecord

    flight = read_log(SAMPLE).record
    topic = {
        'gnss': '/mavros/global_position/raw/fix',
        'gnss_velocity': '/mavros/global_position/raw/gps_vel',
        'mag': '/mavros/imu/mag',
        'baro': '/mavros/imu/static_pressure',
    }
    sources = tuple(dataclasses.replace(s, topic=topic[s.name]) for s in flight.sources)
    ekf2 = flight.reference_named('odometry')
    fused = dataclasses.replace(
        flight.imu,
        t=ekf2.t,
        angular_velocity=np.zeros((ekf2.t.size, 3)),
        linear_acceleration=np.zeros((ekf2.t.size, 3)),
        orientation=ekf2.data['orientation'],
    )
    bag = tmp_path / 'mavros'
    names = TopicNames(imu='/mavros/imu/data_raw')
    bagio.write_input_bag(bag, FlightRecord(imu=flight.imu, sources=sources), topics=names)
    bagio.write_input_bag(
        tmp_path / 'fused', FlightRecord(imu=fused), topics=TopicNames(imu='/mavros/imu/data')
    )
    merged = _merge([bag, tmp_path / 'fused'], tmp_path / 'merged')
    generated = autoconfig.for_input(merged)
    values = generated.values()
    assert values['topics.imu'] == '/mavros/imu/data_raw'
    kinds = {values[f'sources.{n}.topic']: values[f'sources.{n}.type'] for n in values['sources.names']}
    assert kinds == {
        '/mavros/global_position/raw/fix': 'navsatfix',
        '/mavros/global_position/raw/gps_vel': 'gnss_velocity',
        '/mavros/imu/mag': 'magnetometer',
        '/mavros/imu/static_pressure': 'baro',
    }
    assert any(
        n.startswith('/mavros/imu/data:') and 'compared with, not fitted' in n for n in generated.notes
    )
    settings = config.load_settings(
        None,
        ['window.start=9.0', 'window.end=15.0', 'solver.max_iterations=3'],
        {'input_bag': str(merged)},
        base=('generated', values),
    )
    result = pipeline.run(settings)
    assert result.outputs.summary['references']['odometry']['reference'] == 'MAVROS /mavros/imu/data'


def _merge(bags: list[Path], target: Path) -> Path:
    """A rosbag2 folder with every message of ``bags`` (the CDR payloads as they are)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer

    from flight_state_estimator.bagio.messages import TYPESTORE

    with (
        AnyReader(bags, default_typestore=TYPESTORE) as reader,
        Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer,
    ):
        conns = {(c.topic, c.msgtype): None for c in reader.connections}
        for key in conns:
            conns[key] = writer.add_connection(*key, typestore=TYPESTORE)
        for c, ns, raw in reader.messages():
            writer.write(conns[c.topic, c.msgtype], ns, raw)
    return target


# ----------------------------------------------------------------------------------- ArduPilot


def test_an_ardupilot_dataflash_log_is_imported_and_estimated(capsys, tmp_path):
    bag = tmp_path / 'ap'
    code, out, err = fse(capsys, 'import', ARDUPILOT, '-o', bag)
    assert code == 0, err
    assert '(dataflash, APM:Copter V3.3-dev (ae3192b8): /imu, /gnss/fix, /gnss/velocity, /baro, /mag' in out
    out = tmp_path / 'out'
    code, _, err = fse(
        capsys,
        'estimate',
        ARDUPILOT,
        '-o',
        out,
        '--set',
        'window.start=40.0',
        '--set',
        'window.end=55.0',
        '--set',
        'solver.max_iterations=10',
    )
    assert code in (0, 6, 7), err
    assert 'IMU logged at 49 Hz' in err
    assert 'odometry' in summary_of(out)['references']


# ----------------------------------------------------------------------------------- bad logs


def _ulog_without(topics: tuple[str, ...], target: Path) -> Path:
    from pyulog import ULog

    log = ULog(str(SAMPLE))
    log._data_list = [d for d in log.data_list if d.name not in topics]
    log.write_ulog(str(target))
    return target


def test_bad_logs_are_one_line_errors(capsys, tmp_path):
    cut = tmp_path / 'cut.ulg'
    cut.write_bytes(SAMPLE.read_bytes()[:200])  # the header and part of the definitions
    garbage = tmp_path / 'garbage.bin'
    garbage.write_bytes(b'not a log' * 100)
    no_imu = _ulog_without(('sensor_combined',), tmp_path / 'no_imu.ulg')
    no_gnss = _ulog_without(('vehicle_gps_position', 'sensor_gps'), tmp_path / 'no_gnss.ulg')
    cases = {
        cut: (4, f'fse: error: {cut}: the ULog holds no logged data (200 bytes: cut short'),
        garbage: (4, f'fse: error: {garbage}: not an ArduPilot DataFlash log (no message formats in it)'),
        no_imu: (3, f'fse: error: {no_imu}: no IMU: the log has neither sensor_combined nor sensor_gyro'),
        no_gnss: (
            3,
            f'fse: error: {no_gnss}: nothing measures the horizontal position or velocity (GNSS absent, no '
            'external vision)',
        ),
    }
    for path, (code, start) in cases.items():
        exit_code, _, err = fse(capsys, 'estimate', path, '-o', tmp_path / 'out')
        assert exit_code == code, (path, err)
        error = [line for line in err.splitlines() if line.startswith('fse: error:')]
        assert len(error) == 1 and error[0].startswith(start), err
        assert not (tmp_path / 'out').exists()
    truncated = tmp_path / 'truncated.ulg'
    truncated.write_bytes(SAMPLE.read_bytes()[:900_000])  # cut mid-flight: read up to its last message
    flight = read_log(truncated)
    assert 0 < flight.record.imu.t.size < read_log(SAMPLE).record.imu.t.size


def test_a_bag_with_a_tf_tree_has_its_imu_rotated_into_base_link(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from flight_state_estimator import pipeline
    from flight_state_estimator.bagio.messages import TYPESTORE
    from flight_state_estimator.core.records import FlightRecord, ImuSeries
    from flight_state_estimator.progress import Progress
    from flight_state_estimator.sensor_frames import to_base_link

    n = 50
    t = 100.0 + np.arange(n) * 0.01
    imu = ImuSeries(t, np.tile([0.1, 0.0, 0.0], (n, 1)), np.tile([0.0, 0.0, 9.8], (n, 1)))
    bagio.write_input_bag(
        tmp_path / 'imu', FlightRecord(imu=imu), frames=FrameNames(base_link='imu_link')
    )
    T = TYPESTORE.types
    half = np.sqrt(0.5)
    tf = T['geometry_msgs/msg/TransformStamped'](
        header=T['std_msgs/msg/Header'](
            stamp=T['builtin_interfaces/msg/Time'](sec=100, nanosec=0), frame_id='base_link'
        ),
        child_frame_id='imu_link',
        transform=T['geometry_msgs/msg/Transform'](
            translation=T['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
            rotation=T['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=half, w=half),
        ),
    )
    with Writer(tmp_path / 'tf', version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection('/tf_static', 'tf2_msgs/msg/TFMessage', typestore=TYPESTORE)
        writer.write(
            conn,
            100 * 10**9,
            TYPESTORE.serialize_cdr(T['tf2_msgs/msg/TFMessage'](transforms=[tf]), 'tf2_msgs/msg/TFMessage'),
        )
    bag = _merge([tmp_path / 'imu', tmp_path / 'tf'], tmp_path / 'merged')
    record = bagio.read_flight(bag, need_pose=False, need_air_data=False)
    assert record.imu.frame_id == 'imu_link' and [e[:2] for e in record.transforms] == [
        ('base_link', 'imu_link')
    ]
    settings = config.load_settings(None, overrides={'input_bag': str(bag)})
    rotated, _ = to_base_link(pipeline.read_input(settings, Progress('off')), settings.estimator)
    np.testing.assert_allclose(rotated.imu.angular_velocity[0], [0.0, 0.1, 0.0], atol=1e-12)  # imu x = base y
    np.testing.assert_allclose(rotated.imu.linear_acceleration[0], [0.0, 0.0, 9.8], atol=1e-12)
