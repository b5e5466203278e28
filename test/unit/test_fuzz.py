"""Fuzz: record -> repair -> estimate, in process, over damaged message arrays and random configs.

Whatever the input, the pipeline either returns an estimate whose every output array is finite, or
raises one of the documented errors (InputError, EstimationError, ConfigError). Nothing else: no
other exception, no NaN. The flights are short slices of a simulated XV-5 flight so each example
takes a fraction of a second. Reproducible by default (derandomized, 150 examples, about 30 s);
explore more with ``FSE_FUZZ_EXAMPLES=500 FSE_FUZZ_RANDOM=1 python -m pytest test/unit/test_fuzz.py``.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from flight_state_estimator import params as config
from flight_state_estimator.core import estimate
from flight_state_estimator.core.options import PARAMETER_NAMES
from flight_state_estimator.core.records import AirDataSeries, FlightRecord, ImuSeries, PoseSeries
from flight_state_estimator.core.repair import repair_record
from flight_state_estimator.errors import ConfigError, EstimationError, InputError
from flight_state_estimator.sim.flight import simulate

DOCUMENTED = (InputError, EstimationError, ConfigError)
EXAMPLES = int(os.environ.get('FSE_FUZZ_EXAMPLES', '150'))
FLIGHT = simulate('xv5_transition', 0, duration=20.0).record
EULER_NAMES = [n for n in PARAMETER_NAMES if 'misalignment' not in n]

finite_scale = st.sampled_from([1.0, 1.0, 1.0, -1.0, 1e3, 1e-6, 1e8, 0.0, 1e-300, 1.3])
bad_value = st.sampled_from([np.nan, np.inf, -np.inf, 1e30, -1e30, 0.0, 1e6, -4e4])


def damage(data: st.DataObject, t: np.ndarray, arrays: list[np.ndarray], label: str) -> np.ndarray:
    """Random defects in place: bad values, extreme scaling, repeated, swapped and random stamps."""
    n = t.size
    if n == 0:
        return t
    for _ in range(data.draw(st.sampled_from([0, 0, 0, 1, 1, 3]), label=f'{label} defects')):
        kind = data.draw(st.sampled_from(['value', 'repeat', 'scale', 'swap', 'value', 'stamp', 'shift']),
                         label=label)
        i = data.draw(st.integers(0, n - 1), label=f'{label} index')
        if kind == 'value':
            a = arrays[data.draw(st.integers(0, len(arrays) - 1))]
            a[i, data.draw(st.integers(0, a.shape[1] - 1))] = data.draw(bad_value)
        elif kind == 'scale':
            j = data.draw(st.integers(i, min(n, i + 50)))
            for a in arrays:
                a[i:j] *= data.draw(finite_scale)
        elif kind == 'repeat' and i > 0:
            t[i] = t[i - 1]
        elif kind == 'swap' and i + 1 < n:
            t[[i, i + 1]] = t[[i + 1, i]]
        elif kind == 'stamp':
            t[i] = data.draw(st.sampled_from([np.nan, np.inf, t[0] - 100.0, t[-1] + 100.0, 0.0]))
        elif kind == 'shift':
            t[i:] += data.draw(st.sampled_from([-30.0, -0.5, 0.3, 2.0, 1e6]))
    return t


def record(data: st.DataObject) -> FlightRecord:
    """A slice of the simulated flight, possibly decimated, with damaged arrays."""
    n_all = FLIGHT.imu.t.size
    n = data.draw(st.sampled_from([400, 200, 800, 60, 400, 300, 150, 800, 12, 0]), label='IMU samples')
    step = data.draw(st.sampled_from([1, 1, 2, 5]), label='decimation')
    start = data.draw(st.integers(0, max(0, n_all - n * step - 1)), label='start')
    sl = slice(start, start + n * step, step)
    imu = ImuSeries(FLIGHT.imu.t[sl].copy(), FLIGHT.imu.angular_velocity[sl].copy(),
                    FLIGHT.imu.linear_acceleration[sl].copy())
    damage(data, imu.t, [imu.angular_velocity, imu.linear_acceleration], 'imu')
    out = FlightRecord(imu)
    if imu.t.size and data.draw(st.sampled_from([True] * 9 + [False]), label='pose'):
        p = FLIGHT.pose
        keep = (p.t >= FLIGHT.imu.t[sl][0] - 1.0) & (p.t <= FLIGHT.imu.t[sl][-1] + 1.0)
        out.pose = PoseSeries(p.t[keep].copy(), p.position[keep].copy(), p.orientation[keep].copy())
        damage(data, out.pose.t, [out.pose.position, out.pose.orientation], 'pose')
    if imu.t.size and data.draw(st.sampled_from([True, True, False]), label='air data'):
        a = FLIGHT.air_data
        keep = (a.t >= FLIGHT.imu.t[sl][0]) & (a.t <= FLIGHT.imu.t[sl][-1])
        out.air_data = AirDataSeries(a.t[keep].copy(), a.velocity[keep].copy())
        damage(data, out.air_data.t, [out.air_data.velocity], 'air data')
    return out


sigma = st.sampled_from([0.6, 0.0, 0.0035, 0.0, 3.0, 1e-4, 1e3])


def sigmas(data: st.DataObject, usual: list[float], label: str) -> list[float]:
    """Mostly a usual setting, sometimes three random sigmas."""
    if data.draw(st.sampled_from([True, True, True, False]), label=label):
        return usual
    return [data.draw(sigma) for _ in range(3)]


def configuration(data: st.DataObject) -> dict:
    """Flat config keys: random sigmas, fixed parameters, window, priors, repair and solver options."""
    flat: dict = {
        'pose.position_sigma': sigmas(data, [0.6, 0.6, 0.6], 'position sigma'),
        'pose.attitude_sigma': sigmas(data, [0.0035, 0.0035, 0.0], 'attitude sigma'),
        'air_data.sigma': sigmas(data, [0.0, 0.0, 0.0], 'air-data sigma'),
        'imu.accel_noise_density': data.draw(st.sampled_from([0.0, 0.002, 1.0])),
        'imu.gyro_noise_density': data.draw(st.sampled_from([0.0, 0.0001, 0.1])),
        'parameters.fixed': data.draw(st.lists(st.sampled_from(EULER_NAMES), max_size=4, unique=True)),
        'solver.max_iterations': data.draw(st.sampled_from([30, 3, 1, 8])),
        'solver.uncertainty': data.draw(st.sampled_from(['process_noise', 'cramer_rao'])),
        'imu.gap_policy': data.draw(st.sampled_from(['split', 'bridge', 'error'])),
        'input.max_bad_fraction': data.draw(st.sampled_from([0.5, 0.01, 1.0, 0.0])),
        'imu.gyro_range': data.draw(st.sampled_from([0.0, 0.0, 0.05, 10.0])),
        'pose.estimate_position_bias': [data.draw(st.booleans()) for _ in range(3)],
        'air_data.estimate_bias': [data.draw(st.booleans()) for _ in range(3)],
    }
    if data.draw(st.sampled_from([False, False, False, True]), label='window'):
        flat['window.start'] = data.draw(st.sampled_from([0.5, 0.0, 1.0, 100.0]))
        flat['window.end'] = flat['window.start'] + data.draw(st.sampled_from([3.0, 0.4, 1e3]))
    for name in data.draw(st.lists(st.sampled_from(EULER_NAMES), max_size=3, unique=True), label='priors'):
        flat[f'prior.{name}'] = [data.draw(st.sampled_from([0.0, 0.1, -5.0, 1e6])),
                                 data.draw(st.sampled_from([1e-9, 0.01, 1.0, 1e9]))]
    for name in data.draw(st.lists(st.sampled_from(EULER_NAMES), max_size=2, unique=True), label='guesses'):
        flat[f'initial_guess.{name}'] = data.draw(st.sampled_from([0.0, 3.0, -1e4, 1e12]))
    return flat


def all_outputs_finite(outputs) -> list[str]:
    """Names of the output arrays that hold a non-finite value."""
    o = outputs.odometry
    named = {f'odometry.{f.name}': getattr(o, f.name) for f in dataclasses.fields(o)}
    if outputs.wind is not None:
        named.update({'wind.t': outputs.wind.t, 'wind.velocity': outputs.wind.velocity})
    b = outputs.biases
    named.update({f'biases.{f.name}': getattr(b, f.name) for f in dataclasses.fields(b)})
    for row in outputs.parameters:
        named[f'parameters.{row.name}'] = [row.value, row.std_error, row.std_error_cramer_rao]
    return [name for name, a in named.items() if not np.isfinite(np.asarray(a, dtype=float)).all()]


@settings(max_examples=EXAMPLES, deadline=None, derandomize=not os.environ.get('FSE_FUZZ_RANDOM'),
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.data())
def test_pipeline_gives_a_finite_estimate_or_a_documented_error(data):
    rec = record(data)
    flat = configuration(data)
    try:
        options = config.estimator_options(config.validate([('fuzz', flat)]))
        repaired = repair_record(rec, options)
        with np.errstate(all='ignore'):
            est = estimate(repaired.record, repaired.options)
            outputs = est.outputs()
    except DOCUMENTED as err:
        event(f"{type(err).__name__}: {str(err)[:70]}")  # --hypothesis-show-statistics: how examples ended
        return
    event('estimate, converged' if est.converged else 'estimate, not converged')
    assert all_outputs_finite(outputs) == [], est.message
    assert np.all(np.diff(outputs.odometry.t) > 0)


def test_clean_slices_estimate():
    """The fuzz's base case is a working estimate (so the fuzz is not all errors)."""
    flat = {'pose.position_sigma': [0.6, 0.6, 0.6], 'pose.attitude_sigma': [0.0035, 0.0035, 0.0]}
    options = config.estimator_options(config.validate([('fuzz', flat)]))
    est = estimate(FLIGHT, options)
    assert est.converged and all_outputs_finite(est.outputs()) == []


@pytest.mark.parametrize('n', [0, 1, 9])
def test_too_short_records_are_input_errors(n):
    imu = ImuSeries(FLIGHT.imu.t[:n], FLIGHT.imu.angular_velocity[:n], FLIGHT.imu.linear_acceleration[:n])
    options = config.estimator_options(config.validate([('fuzz', {'pose.position_sigma': [1.0, 1.0, 1.0]})]))
    with pytest.raises(InputError):
        repaired = repair_record(FlightRecord(imu, FLIGHT.pose), options)
        estimate(repaired.record, repaired.options)


# ============================================================= issue 15: paths, bytes, configs, arguments
#
# Fewer examples each (they are many kinds, and each example is cheap): every outcome is either the
# documented result or a documented one-line error, never another exception.

FEW = int(os.environ.get('FSE_FUZZ_FEW', '30'))
few = settings(max_examples=FEW, deadline=None, derandomize=not os.environ.get('FSE_FUZZ_RANDOM'),
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                      HealthCheck.function_scoped_fixture])

#: Places an output may be given, relative to a folder holding the input bag ``flights/in`` (with its
#: truth file), a foreign folder, an output of ours and a link to the input.
PLACES = ['flights', 'flights/in', 'flights/in/in.mcap', 'flights/in/x', 'flights/in.truth.npz', 'flights/x',
          'ours', 'foreign', 'fresh', 'link', 'link/x', '.', 'flights/../flights/in', 'missing/x', 'file/x']


def _inside(a: str, b: str) -> bool:
    """a equals, lies inside or contains b (both resolved): the rule, worked out independently."""
    a, b = os.path.realpath(a), os.path.realpath(b)
    return os.path.commonpath([a, b]) in (a, b)


@few
@given(st.lists(st.sampled_from(PLACES), min_size=1, max_size=3), st.booleans())
def test_fuzz_output_paths_are_refused_exactly_when_they_touch_an_input_another_output_or_a_foreign_file(
        places, overwrite):
    import tempfile

    from flight_state_estimator import outputs
    from flight_state_estimator.errors import BagError, one_line

    with tempfile.TemporaryDirectory() as root:
        old = os.getcwd()
        os.chdir(root)
        try:
            os.makedirs('flights/in')
            open('flights/in/in.mcap', 'w').close()
            open('flights/in.truth.npz', 'w').close()
            os.makedirs('foreign')
            os.makedirs('ours')
            with open('ours/metadata.yaml', 'w') as fh:
                fh.write("rosbag2_bagfile_information:\n  custom_data:\n    fse: 'x'\n")
            os.symlink('flights/in', 'link')
            open('file', 'w').close()
            before = sorted(os.walk('.'))
            inputs = ['flights/in', 'flights/in.truth.npz']
            ours = os.path.realpath('ours')
            targets = [outputs.target(outputs.BAG, place) for place in places]
            expected = (any(_inside(p, i) for p in places for i in inputs)
                        or any(_inside(a, b) for k, a in enumerate(places) for b in places[k + 1:])
                        or any(not os.path.isdir(os.path.dirname(os.path.realpath(p))) for p in places)
                        or any(os.path.lexists(p) and (not overwrite or os.path.realpath(p) != ours)
                               for p in places))
            try:
                outputs.check_plan(inputs, targets, overwrite=overwrite)
                refused = None
            except (BagError, ConfigError) as err:
                refused = one_line(err, 'fse: error: ')
            assert (refused is not None) == expected, (places, overwrite, refused)
            if refused:
                assert len(refused) < 300 and any(p in refused for p in places), refused
            assert sorted(os.walk('.')) == before  # checking touches nothing
        finally:
            os.chdir(old)


@pytest.fixture(scope='module')
def small_mcap(tmp_path_factory):
    """A 2-s flight as an mcap bag (its bytes, and how many messages each topic lists), written once."""
    from flight_state_estimator import bagio

    path = tmp_path_factory.mktemp('fuzz') / 'bag'
    short = FlightRecord(ImuSeries(FLIGHT.imu.t[:200].copy(), FLIGHT.imu.angular_velocity[:200].copy(),
                                   FLIGHT.imu.linear_acceleration[:200].copy()),
                         PoseSeries(FLIGHT.pose.t[:40].copy(), FLIGHT.pose.position[:40].copy(),
                                    FLIGHT.pose.orientation[:40].copy()))
    bagio.write_input_bag(path, short)
    return path, next(path.glob('*.mcap')).read_bytes(), {'/imu': 200, '/pose': 40}


@few
@given(st.data())
def test_fuzz_damaged_bytes_read_fully_or_counted_or_refused_never_short_in_silence(small_mcap, data):
    import shutil
    import tempfile

    from flight_state_estimator import bagio
    from flight_state_estimator.errors import BagError

    source, original, listed = small_mcap
    damaged = bytearray(original)
    for _ in range(data.draw(st.integers(1, 4), label='damages')):
        how = data.draw(st.sampled_from(['flip', 'flip', 'nine', 'cut']), label='how')
        at = data.draw(st.integers(8, len(damaged) - 1), label='at')
        if how == 'cut':
            del damaged[at:]
            if len(damaged) < 16:
                break
        else:
            for i in range(at, min(len(damaged), at + (9 if how == 'nine' else 1))):
                damaged[i] = data.draw(st.integers(0, 255), label='byte')
    with tempfile.TemporaryDirectory() as root:
        bag = Path(root) / 'bag'
        shutil.copytree(source, bag)
        next(bag.glob('*.mcap')).write_bytes(bytes(damaged))
        try:
            record = bagio.read_flight(bag, need_pose=False, need_air_data=False, check=False)
        except (BagError, InputError) as err:
            event(f'{type(err).__name__}: {str(err).replace(str(bag), "BAG")[:60]}')
            assert 'Traceback' not in str(err) and '\n' not in str(err)
            return
        short = {r.topic for r in record.repairs if r.kind in ('unread', 'mcap_salvaged')}
        read = {'/imu': record.imu.t.size, '/pose': None if record.pose is None else record.pose.t.size}
        for topic, count in read.items():
            if count is not None and count != listed[topic]:
                assert topic in short or 'bag' in short, (topic, count, record.repairs)  # counted, named
        event('read: ' + ('all' if read == listed else 'counted'))


@few
@given(st.lists(st.sampled_from([
    'estimator:', '  ros__parameters:', '    gravity: 9.8', '    pose: {position_sigma: [1, 1, 1]}',
    '    x: &a [1, 2, 3]', '    y: *a', '    z: [*a, *a, *a, *a]', '    <<: *a', 'a: &b {k: *b}',
    '    w: ' + '[' * 40 + ']' * 40, '    v: ' + '{a: ' * 40 + '1' + '}' * 40, '    s: "\\x00"',
    '    t: !!python/object:os.system echo', '\t- tab', '    gravity: 1e-300', '    gravity: .nan',
    '    output_storage: ' + 'x' * 5000, '    ' + 'k' * 2000 + ': 1', '{{', ': :', '    u: caf\xe9',
    '    imu: {accel_range: -1}', '    pose: {position_sigma: [1e-300, 0, 0]}', '', '---', '...',
]), max_size=12), st.sampled_from(['utf-8', 'latin-1', 'utf-16']))
def test_fuzz_configs_load_or_give_one_line_naming_the_file(tmp_path_factory, lines, encoding):
    import time

    from flight_state_estimator.errors import one_line

    path = tmp_path_factory.getbasetemp() / 'fuzz.yaml'
    path.write_bytes('\n'.join(lines).encode(encoding, errors='replace'))
    started = time.perf_counter()
    try:
        config.validate([(str(path), config.read_params_file(path))])
        event('valid')
    except ConfigError as err:
        text = one_line(err, 'fse: error: ')
        assert text.startswith(f'fse: error: {path}') and len(text) < 300, text
        event(f'refused: {str(err)[len(str(path)) + 2:][:40]}')
    assert time.perf_counter() - started < 2.0


@few
@given(st.sampled_from(['--rate', '--start', '--delay']),
       st.sampled_from(['nan', 'inf', '-inf', '-1', '0', '1e400', '-0.0', 'x', '', '1e-320', '3']))
def test_fuzz_replay_arguments_are_one_line_errors(capsys, name, value):
    from flight_state_estimator import replay, replay_args

    argv = ['nothing_here', f'{name}={value}']
    if value in ('x', ''):
        with pytest.raises(SystemExit) as exit_info:  # not a number: argparse's own one-line usage error
            replay_args.replay_parser().parse_args(argv)
        assert exit_info.value.code == 2
        assert f'argument {name}: invalid float value' in capsys.readouterr().err
        return
    args = replay_args.replay_parser().parse_args(argv)
    from flight_state_estimator.errors import BagError

    try:
        replay.plan_replay(args)
        raise AssertionError('a missing bag must not plan')
    except ConfigError as err:
        assert name in str(err) and len(str(err)) < 300
    except BagError as err:  # the value was fine: the missing bag is what is named
        assert 'nothing_here' in str(err)
