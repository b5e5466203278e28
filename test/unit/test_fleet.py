"""The fleet's parts without a cluster: inputs, output rules, digests, row columns, the table, trends data."""

from __future__ import annotations

import datetime
import hashlib
import json
import math
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from flight_state_estimator import cli
from flight_state_estimator.bagio.metadata import BagMetadata, bag_metadata
from flight_state_estimator.errors import BagError, ConfigError, FseError
from flight_state_estimator.fleet import cluster, flight, identity, layout, planning, table
from flight_state_estimator.report import trends

UTC = datetime.timezone.utc


def _bag_folder(root: Path, name: str, payload: bytes = b'messages') -> Path:
    """A stand-in rosbag2 folder: metadata.yaml and one storage file."""
    folder = root / name
    folder.mkdir(parents=True)
    (folder / 'metadata.yaml').write_text(
        'rosbag2_bagfile_information:\n  custom_data:\n    vehicle: UAV-7\n'
        '  starting_time:\n    nanoseconds_since_epoch: 1700000004000000000\n')
    (folder / f'{name}.mcap').write_bytes(payload)
    return folder


# ------------------------------------------------------------------------------------------ inputs


def test_stems_and_output_names():
    assert planning.output_for('logs/a.mcap', 'o') == Path('o/a_estimate')
    assert planning.output_for('logs/run_7/', 'o') == Path('o/run_7_estimate')
    assert planning.stem('b.db3') == 'b' and planning.stem('c.bag') == 'c' and planning.stem('d.ULG') == 'd'
    assert planning.stem('s3://bucket/logs/e.mcap') == 'e'


def test_globs_keep_flights_and_take_a_rosbag2_folder_for_its_files(tmp_path):
    _bag_folder(tmp_path / 'logs', 'f1.mcap')
    _bag_folder(tmp_path / 'logs', 'f2')
    (tmp_path / 'logs' / 'f1.mcap.truth.npz').write_bytes(b'truth')  # beside a simulated bag: not a flight
    (tmp_path / 'logs' / 'p.ulg').write_bytes(b'ULog')
    found = planning.expand_inputs([str(tmp_path / 'logs' / '**' / '*')])
    assert [Path(p).name for p, _ in found] == ['f1.mcap', 'f2', 'p.ulg']
    again = planning.expand_inputs([str(tmp_path / 'logs' / '*.mcap'), str(tmp_path / 'logs' / 'f1.mcap')])
    assert [Path(p).name for p, _ in again] == ['f1.mcap']  # duplicates dropped
    with pytest.raises(BagError, match=r'\*\.db3: the pattern matches no log'):
        planning.expand_inputs([str(tmp_path / 'logs' / '*.db3')])
    with pytest.raises(BagError, match='missing.mcap: no such bag or log'):
        planning.expand_inputs([str(tmp_path / 'missing.mcap')])


def test_list_files_plain_and_csv_with_vehicles(tmp_path):
    _bag_folder(tmp_path, 'a')
    _bag_folder(tmp_path, 'b')
    (tmp_path / 'list.txt').write_text('# season 1\na\n\nb\n')
    assert [(Path(p).name, v) for p, v in planning.expand_inputs([], str(tmp_path / 'list.txt'))] == [
        ('a', None), ('b', None)]
    (tmp_path / 'list.csv').write_text('path,vehicle\na,UAV-1\nb,\n')
    assert [(Path(p).name, v) for p, v in planning.expand_inputs([], str(tmp_path / 'list.csv'))] == [
        ('a', 'UAV-1'), ('b', None)]
    (tmp_path / 'bad.csv').write_text('file,vehicle\na,UAV-1\n')
    with pytest.raises(ConfigError, match='bad.csv: a .csv list needs a header with a "path" column'):
        planning.expand_inputs([], str(tmp_path / 'bad.csv'))
    with pytest.raises(ConfigError, match='no input'):
        planning.expand_inputs([])


# ------------------------------------------------------------------------------------------ outputs


def _job(root: Path, name: str) -> planning.FlightJob:
    return planning.FlightJob(str(root / f'{name}.mcap'), name, str(root / 'out' / f'{name}_estimate'))


def _our_bag(path: Path) -> None:
    """A bag folder as ``outputs.is_ours`` knows ours: our entry in its metadata's custom_data."""
    path.mkdir(parents=True)
    (path / 'metadata.yaml').write_text('rosbag2_bagfile_information:\n  custom_data:\n    fse: output bag '
                                        'written by flight_state_estimator\n')


def test_output_rules(tmp_path):
    out = tmp_path / 'out'
    a, b = _job(tmp_path, 'a'), _job(tmp_path, 'b')
    twin = planning.FlightJob(str(tmp_path / 'other' / 'a.mcap'), 'a', a.output)
    with pytest.raises(ConfigError, match='would both be written to .*a_estimate'):
        planning.check_outputs([a, twin], out, {}, 'S', overwrite=True)
    planning.check_outputs([a, b], out, {}, 'S', overwrite=False)  # nothing there yet
    Path(a.output).mkdir(parents=True)  # a folder we did not write: never replaced
    with pytest.raises(BagError, match='a_estimate: output bag exists already; .* --overwrite'):
        planning.check_outputs([a], out, {}, 'S', overwrite=False)
    with pytest.raises(BagError, match='a_estimate: exists and was not written by flight_state_estimator'):
        planning.check_outputs([a], out, {}, 'S', overwrite=True)
    own = {'a': {'flight': 'a', 'input': a.input, 'status': 'converged', 'settings_sha256': 'S'}}
    with pytest.raises(BagError, match='not written by flight_state_estimator'):  # whatever the table says
        planning.check_outputs([a], out, own, 'S', overwrite=False)
    Path(a.output).rmdir()
    _our_bag(Path(a.output))
    planning.check_outputs([a], out, {}, 'S', overwrite=True)  # ours: --overwrite replaces it
    with pytest.raises(BagError, match='a_estimate: output bag exists already'):
        planning.check_outputs([a], out, {}, 'S', overwrite=False)  # ours, but no row says whose
    planning.check_outputs([a], out, own, 'S', overwrite=False)  # the flight's own estimate: resume skips it
    with pytest.raises(BagError, match='holds the estimate of .*a.mcap with other settings; pass'):
        planning.check_outputs([a], out, own, 'T', overwrite=False)
    Path(a.input).write_bytes(b'')  # the row's input is still there: twin is another flight
    with pytest.raises(BagError, match='already holds flight a from .*a.mcap'):
        planning.check_outputs([twin], out, own, 'S', overwrite=False)
    Path(a.input).unlink()  # moved: twin may be the same flight (the worker compares the digests)
    planning.check_outputs([twin], out, own, 'S', overwrite=False)
    layout.staging_dir(out, 'a').mkdir(parents=True)  # a worker died writing it: its own, may be replaced
    planning.check_outputs([a], out, {}, 'S', overwrite=False)


def test_no_output_on_inside_or_around_an_input(tmp_path):
    same = planning.FlightJob(str(tmp_path / 'x_estimate'), 'x_estimate', str(tmp_path / 'x_estimate'))
    with pytest.raises(BagError, match='x_estimate: the output bag is the input .*x_estimate; writing it '
                                       'could destroy the input'):
        planning.check_outputs([same], tmp_path, {}, 'S', overwrite=True)
    bag = _bag_folder(tmp_path, 'bag')  # OUTDIR inside an input (a rosbag2 folder)
    inside = planning.FlightJob(str(bag), 'bag', str(bag / 'out' / 'bag_estimate'))
    with pytest.raises(BagError, match='bag_estimate: the output bag is inside the input'):
        planning.check_outputs([inside], bag / 'out', {}, 'S', overwrite=False)
    out = tmp_path / 'out'
    a = _job(tmp_path, 'a')
    nested = planning.FlightJob(str(out / 'a_estimate' / 'c.mcap'), 'c', str(out / 'c_estimate'))
    with pytest.raises(BagError, match='a_estimate: the output bag contains the input .*c.mcap'):  # another's
        planning.check_outputs([a, nested], out, {}, 'S', overwrite=True)
    link = tmp_path / 'link'
    link.symlink_to(tmp_path / 'x_estimate')  # the real place counts, not the name
    via_link = planning.FlightJob(str(link), 'link', str(tmp_path / 'x_estimate'))
    with pytest.raises(BagError, match='the output bag is the input .*link'):
        planning.check_outputs([via_link], tmp_path, {}, 'S', overwrite=True)
    with pytest.raises(BagError, match='flights.csv: the table file is the input'):  # a list file
        planning.check_outputs([a], out, {}, 'S', overwrite=False, inputs=[str(out / 'flights.csv')])


def test_the_table_is_replaced_only_when_it_is_ours(tmp_path):
    a = _job(tmp_path, 'a')
    (tmp_path / 'out').mkdir()
    (tmp_path / 'out' / 'flights.csv').write_text('path,vehicle\n')  # someone's list, no table beside it
    with pytest.raises(BagError, match='flights.csv: exists and is not the table of an fse batch'):
        planning.check_outputs([a], tmp_path / 'out', {}, 'S', overwrite=True)
    pa = pytest.importorskip('pyarrow')
    import pyarrow.parquet

    pyarrow.parquet.write_table(pa.table({'flight': ['a']}), tmp_path / 'out' / 'flights.parquet')
    with pytest.raises(BagError, match="flights.parquet: not a flights table of fse \\(no column 'input'\\)"):
        planning.plan([str(_bag_folder(tmp_path, 'b'))], str(tmp_path / 'out'), 'xv5_transition', [])
    written = table.write_table(tmp_path / 'out', [{'flight': 'a', 'status': 'failed'}])
    assert [p.name for p in written] == ['flights.parquet', 'flights.csv']
    assert table.read_table(written[0]).schema.metadata[b'fse'].startswith(b'flights table written by')
    assert sorted(p.name for p in (tmp_path / 'out').iterdir()) == ['flights.csv', 'flights.parquet']


def test_plan_refuses_what_cannot_work(tmp_path):
    _bag_folder(tmp_path, 'a')
    with pytest.raises(ConfigError, match='give -o OUTDIR'):
        planning.plan([str(tmp_path / 'a')], None, 'xv5_transition', [])
    with pytest.raises(ConfigError, match='OUTDIR must be a path that the workers and this machine share'):
        planning.plan([str(tmp_path / 'a')], 's3://bucket/out', 'xv5_transition', [])
    with pytest.raises(ConfigError, match="unknown key 'solver.max_iteration'"):
        planning.plan([str(tmp_path / 'a')], str(tmp_path / 'o'), 'xv5_transition',
                      ['solver.max_iteration=3'])
    fleet = planning.plan([str(tmp_path / 'a')], str(tmp_path / 'o'), 'xv5_transition', [])
    assert (tmp_path / 'o').is_dir() and fleet.jobs[0].output == str(tmp_path / 'o' / 'a_estimate')
    assert fleet.batch.values['input_bag'] == '' and fleet.batch.settings_sha256 == identity.settings_digest(
        fleet.batch.values)


def test_a_plan_without_a_config_leaves_each_flight_its_generated_config(tmp_path):
    _bag_folder(tmp_path, 'a')
    fleet = planning.plan([str(tmp_path / 'a')], str(tmp_path / 'o'), None, ['solver.max_iterations=9'],
                          storage='sqlite3')
    batch = fleet.batch
    assert (batch.generated, batch.config, batch.sets, batch.storage) == (
        True, planning.GENERATED, ('solver.max_iterations=9',), 'sqlite3')
    assert batch.values['solver.max_iterations'] == 9  # the --set checked once, here
    assert batch.settings_sha256 != identity.settings_digest(batch.values)  # not the same as -c defaults
    again = planning.plan([str(tmp_path / 'a')], str(tmp_path / 'o'), None, ['solver.max_iterations=9'],
                          storage='sqlite3')
    assert again.batch.settings_sha256 == batch.settings_sha256  # so a batch resumes
    with pytest.raises(ConfigError, match="unknown key 'solver.max_iteration'"):
        planning.plan([str(tmp_path / 'a')], str(tmp_path / 'o'), None, ['solver.max_iteration=3'])


def test_the_temporaries_of_killed_workers_are_removed_when_the_batch_ends(tmp_path):
    out = tmp_path / 'out'
    targets = planning.targets([_job(tmp_path, 'a'), _job(tmp_path, 'b')], out)
    _our_bag(out / 'b_estimate')
    dead = out / '.a_estimate.fse-x1.partial'  # killed while writing a's bag
    (dead / 'a_estimate').mkdir(parents=True)
    aside = out / '.b_estimate.fse-x2.partial'  # killed replacing b's: the old bag aside, the new not in
    aside.mkdir()
    (out / 'b_estimate').rename(aside / '.replaced')
    cluster._remove_leftovers(targets)
    assert sorted(p.name for p in out.iterdir()) == ['b_estimate']  # the old b put back, nothing else
    assert (out / 'b_estimate' / 'metadata.yaml').is_file()
    from flight_state_estimator import outputs

    with outputs.Claim(targets[:1]):  # another run holds a's lock: its temporaries are its own
        (out / '.a_estimate.fse-x3.partial').mkdir()
        cluster._remove_leftovers(targets)
        assert (out / '.a_estimate.fse-x3.partial').is_dir()


def test_two_batches_cannot_write_one_folder(tmp_path):
    from flight_state_estimator import outputs

    (tmp_path / 'out').mkdir()
    first = planning.targets([_job(tmp_path, 'a')], tmp_path / 'out')
    second = planning.targets([_job(tmp_path, 'b')], tmp_path / 'out')  # other flights, the same table
    assert [t.path.name for t in first] == ['a_estimate', 'flights.parquet', 'flights.csv']
    with outputs.Claim(first):
        with pytest.raises(BagError, match=r'flights\.(csv|parquet): another run is writing this'):
            with outputs.Claim(second):
                pass
    with outputs.Claim(second):  # released when the batch ends
        pass
    assert list((tmp_path / 'out').iterdir()) == []  # no lock file left


# ------------------------------------------------------------------------------------------ identity


def test_digests_of_a_file_and_a_folder(tmp_path):
    (tmp_path / 'f.ulg').write_bytes(b'x' * 3000)
    assert identity.input_digest(tmp_path / 'f.ulg') == (hashlib.sha256(b'x' * 3000).hexdigest(), 3000)
    folder = _bag_folder(tmp_path, 'bag', b'abc')
    meta = (folder / 'metadata.yaml').read_bytes()
    expected = hashlib.sha256()
    expected.update(f'bag.mcap\0{3}\0'.encode() + b'abc')
    expected.update(f'metadata.yaml\0{len(meta)}\0'.encode() + meta)
    assert identity.input_digest(folder) == (expected.hexdigest(), 3 + len(meta))
    (folder / 'bag.mcap').write_bytes(b'abd')
    assert identity.input_digest(folder)[0] != expected.hexdigest()


def test_a_url_is_copied_to_staging_with_the_same_digest(tmp_path):
    folder = _bag_folder(tmp_path, 'bag', b'payload')
    local, digest, size = identity.fetch_input(folder.as_uri(), tmp_path / 'staging')
    assert (digest, size) == identity.input_digest(folder)
    assert local == tmp_path / 'staging' / 'input' / 'bag' and (local / 'bag.mcap').read_bytes() == b'payload'
    with pytest.raises(BagError, match='nothing-here.mcap: no such bag or log at that URL'):
        identity.fetch_input((tmp_path / 'nothing-here.mcap').as_uri(), tmp_path / 'staging2')
    with pytest.raises(BagError, match='nope://x/a.mcap: cannot open the URL .*install the fsspec driver'):
        identity.fetch_input('nope://x/a.mcap', tmp_path / 'staging3')


def test_settings_digest_ignores_paths_not_settings():
    base = {'input_bag': 'a', 'output_bag': 'b', 'solver.max_iterations': 20, 'live.window': 30.0}
    moved = dict(base, input_bag='elsewhere', output_bag='x', **{'live.window': 10.0})
    assert identity.settings_digest(base) == identity.settings_digest(moved)
    fewer = dict(base, **{'solver.max_iterations': 5})
    assert identity.settings_digest(base) != identity.settings_digest(fewer)


def test_what_a_single_mcap_file_says_of_itself(tmp_path):
    from mcap.writer import Writer

    with open(tmp_path / 'a.mcap', 'wb') as f:
        writer = Writer(f)
        writer.start()
        info = 'custom_data: null\nstarting_time:\n  nanoseconds_since_epoch: 1700000004000000000\n'
        writer.add_metadata('rosbag2', {'serialized_metadata': info})
        writer.add_metadata('flight', {'vehicle': 'UAV-9', 'pilot': 'A. N. Other'})
        writer.finish()
    meta = bag_metadata(tmp_path / 'a.mcap')
    assert meta.records['flight'] == {'vehicle': 'UAV-9', 'pilot': 'A. N. Other'}
    facts = identity.log_facts(tmp_path / 'a.mcap')
    assert facts == identity.LogFacts('UAV-9', datetime.datetime(2023, 11, 14, 22, 13, 24, tzinfo=UTC))
    (tmp_path / 'b.mcap').write_bytes(b'\x89MCAP0\r\n' + b'\0' * 40)  # no footer: nothing said, no error
    assert bag_metadata(tmp_path / 'b.mcap') == BagMetadata()


def test_what_a_bag_says_of_itself(tmp_path):
    facts = identity.log_facts(_bag_folder(tmp_path, 'bag'))
    assert facts.vehicle == 'UAV-7'
    assert facts.start_time == datetime.datetime(2023, 11, 14, 22, 13, 24, tzinfo=UTC)
    assert identity.log_facts(tmp_path / 'nothing.mcap') == identity.LogFacts()
    assert identity.utc_from_stamp(1_700_000_004.0).year == 2023
    assert identity.utc_from_stamp(274.6) is None  # a boot-time clock says nothing of the date


# ------------------------------------------------------------------------------------------ row columns


def test_status_from_the_contract_and_from_the_flags():
    assert flight.flight_status({'status': 'poor_fit', 'converged': True}, True) == 'poor_fit'
    assert flight.flight_status({}, True) == 'converged'
    assert flight.flight_status({}, False) == 'not_converged'
    assert flight.flight_status({'diverged': True}, False) == 'diverged'
    assert flight.EXIT_CODES == {'converged': 0, 'diverged': 5, 'not_converged': 6, 'poor_fit': 7}


def test_fit_columns_from_the_gate():
    summary = {'fit_quality': {'passed': False, 'worst': 'pose.x', 'causes': ['bias drift', 'coloured'],
                               'remedy': 'estimate the random walk', 'chi2_per_dof': 2.5,
                               'defects': {'velocity': {'chi2_per_dof': 4.0}},
                               'components': {'pose.x': {'rms_sigma': 3.0, 'whiteness': 0.2, 'p_value': 1e-5,
                                                         'note': 'text is not a figure'}}},
               'residuals': {'pose.x': {'rms': 0.9, 'mean': 0.3, 'sigma': 0.6}}}
    cols = flight.fit_columns(summary)
    assert cols['fit_passed'] is False and cols['fit_worst'] == 'pose.x'
    assert cols['fit_causes'] == 'bias drift; coloured' and cols['fit_remedy'] == 'estimate the random walk'
    assert cols['fit.pose.x.rms_sigma'] == 3.0  # the gate's own figure wins over the residual ratio
    assert cols['fit.pose.x.mean_sigma'] == pytest.approx(0.5) and 'fit.pose.x.note' not in cols
    assert cols['fit_chi2_per_dof'] == 2.5 and cols['fit.defects.velocity.chi2_per_dof'] == 4.0


def test_fit_columns_without_a_gate():
    summary = {'residuals': {'pose.x': {'rms': 0.6, 'mean': 0.06, 'sigma': 0.6},
                             'pose.roll': {'rms': 0.02, 'mean': 0.0, 'sigma': 0.01}}}
    cols = flight.fit_columns(summary)
    assert 'fit_passed' not in cols  # no gate, no verdict
    assert cols['fit.pose.x.rms_sigma'] == pytest.approx(1.0) and cols['fit.pose.roll.rms_sigma'] == 2.0
    assert cols['fit_worst'] == 'pose.roll'


@pytest.mark.parametrize('east, north, blows_from', [(0.0, -5.0, 0.0), (-5.0, 0.0, 90.0), (0.0, 5.0, 180.0),
                                                     (3.0, 3.0, 225.0)])
def test_wind_direction_is_where_it_blows_from(east, north, blows_from):
    import numpy as np

    wind = SimpleNamespace(t=np.arange(3.0), velocity=np.tile([east, north, 0.5], (3, 1)))
    cols = flight.wind_columns(wind)
    assert cols['wind.from'] == pytest.approx(blows_from)
    assert cols['wind.speed'] == pytest.approx(math.hypot(east, north)) and cols['wind.std'] == 0.0
    # back: the direction and speed give the velocity again
    angle = math.radians(cols['wind.from'])
    assert -cols['wind.speed'] * math.sin(angle) == pytest.approx(east, abs=1e-12)
    assert -cols['wind.speed'] * math.cos(angle) == pytest.approx(north, abs=1e-12)
    assert flight.wind_columns(None) == {}


def test_exit_code_of_a_batch():
    def rows(*statuses):
        return [{'status': s, 'exit_code': c} for s, c in statuses]

    assert cluster.exit_code(rows(('converged', 0), ('converged', 0))) == 0
    assert cluster.exit_code(rows(('converged', 0), ('poor_fit', 7), ('not_converged', 6))) == 6
    assert cluster.exit_code(rows(('poor_fit', 7), ('diverged', 5))) == 5
    assert cluster.exit_code(rows(('not_converged', 6), ('failed', 3))) == 3
    assert cluster.exit_code(rows(('failed', 4), ('failed', 3))) == 1


def test_progress_note_of_a_batch():
    rows = [{'status': 'converged'}, {'status': 'failed'}, {'status': 'converged', 'skipped': True}]
    # two flights worked in 30 s, 7 left: about 105 s at that rate
    assert cluster._note(rows, 2, 10, 30.0) == '1 failed, 1 skipped, 2 running, about 1 min 45 s left'
    assert cluster._note([], 2, 10, 3.0) == '0 failed, 2 running'  # no rate yet
    assert cluster._note(rows, 0, 3, 12.04, final=True) == '3 of 3 flights in 12.0 s: 1 failed, 1 skipped'
    assert cluster._duration(3725.0) == '1 h 2 min' and cluster._duration(9.4) == '9 s'


# ------------------------------------------------------------------------------------------ table


def _row(flight_name: str, **extra) -> dict:
    row = {'flight': flight_name, 'input': f'/logs/{flight_name}.mcap', 'status': 'converged', 'exit_code': 0,
           'start_time': '2024-05-01T10:00:00+00:00', 'param.gyro_bias_x': 1e-3, 'param.gyro_bias_x.se': 1e-4,
           '_units': {'param.gyro_bias_x': 'rad/s', 'param.gyro_bias_x.se': 'rad/s'}}
    row.update(extra)
    return row


def test_table_round_trip_with_units_and_nulls(tmp_path):
    rows = [_row('a', iterations=5, **{'wind.speed': 3.0}),
            _row('b', status='failed', exit_code=3, message='required topic /pose', start_time=None,
                 **{'param.gyro_bias_x': None, 'param.gyro_bias_x.se': None})]
    written = table.write_table(tmp_path, rows)
    assert [p.name for p in written] == ['flights.parquet', 'flights.csv']
    assert sorted(p.name for p in tmp_path.iterdir()) == ['flights.csv', 'flights.parquet']  # no staged file
    back = table.read_rows(tmp_path / 'flights.parquet')
    assert [r['flight'] for r in back] == ['a', 'b']
    assert back[0]['start_time'] == datetime.datetime(2024, 5, 1, 10, tzinfo=UTC)
    assert back[0]['iterations'] == 5 and back[1]['iterations'] is None
    assert back[1]['param.gyro_bias_x'] is None
    assert back[0]['_units']['param.gyro_bias_x'] == 'rad/s' and back[0]['_units']['wind.speed'] == 'm/s'
    schema = table.read_table(tmp_path / 'flights.parquet').schema
    assert schema.field('duration').metadata[b'unit'] == b's'
    assert schema.field('peak_memory').metadata[b'unit'] == b'MiB'
    csv_lines = (tmp_path / 'flights.csv').read_text().splitlines()
    assert csv_lines[0].startswith('"flight","input","input_sha256"') and len(csv_lines) == 3
    assert 'required topic /pose' in csv_lines[2]


def test_rows_in_the_journal_update_the_table(tmp_path):
    table.write_table(tmp_path, [_row('a'), _row('b', status='failed')])
    journal = layout.journal_dir(tmp_path)
    journal.mkdir(parents=True)
    (journal / 'b.json').write_text(json.dumps(_row('b', iterations=4)))
    (journal / 'c.json').write_text(json.dumps(_row('c')))
    (journal / 'torn.json').write_text('{"flight": ')  # not written by a worker (they rename whole files)
    rows = table.previous_rows(tmp_path)
    assert list(rows) == ['a', 'b', 'c'] and rows['b']['status'] == 'converged'
    table.clear_journal(tmp_path, ['b', 'c'])
    assert sorted(p.name for p in journal.iterdir()) == ['torn.json']


def test_a_damaged_table_is_one_line(tmp_path):
    (tmp_path / 'flights.parquet').write_bytes(b'PAR1 not really')
    with pytest.raises(BagError, match='flights.parquet: cannot read the flights table'):
        table.previous_rows(tmp_path)


# ------------------------------------------------------------------------------------------ dependencies


def test_without_dask_a_batch_says_how_to_install_it(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, 'distributed', None)  # import distributed raises ImportError
    with pytest.raises(FseError, match=r'distributed is not installed: pip install "\.\[fleet\]"'):
        cluster.require('distributed')
    code = cli.main(['estimate', 'a.mcap', 'b.mcap', '-o', str(tmp_path / 'o'), '-c', 'xv5_transition'])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and err[0].startswith('fse: error: many flights run on Dask')
    assert len(err[0]) < 300 and not (tmp_path / 'o').exists()


def test_fleet_flags_only_for_many_flights(capsys, tmp_path):
    code = cli.main(['estimate', 'a', 'b', '-o', str(tmp_path), '-c', 'xv5_transition', '--json'])
    assert code == 2 and '--json: only with a single input bag' in capsys.readouterr().err
    code = cli.main(['estimate', 'a', 'b', '-o', str(tmp_path), '-c', 'xv5_transition', '--workers', '2',
                     '--scheduler', 'tcp://h:8786'])
    assert code == 2 and '--workers and --scheduler: give one' in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ trends


def test_trends_by_date_per_vehicle_and_by_order_otherwise():
    day = datetime.datetime(2024, 5, 1, tzinfo=UTC)
    rows = [_row('b', vehicle='UAV-2', start_time=day + datetime.timedelta(days=2)),
            _row('a', vehicle='UAV-1', start_time=day, **{'param.accel_scale_x': 1e-3,
                                                          'param.accel_scale_x.se': 2e-4,
                                                          'param.x0': 3.0, 'param.x0.se': 0.1}),
            _row('c', vehicle=None, status='failed', start_time=None)]
    data = trends.collect(rows)
    assert data.by_date and [r['flight'] for r in data.estimated] == ['a', 'b']  # sorted by date
    assert [(key, names) for key, _, names in data.groups] == [('gyro_bias', ['gyro_bias_x']),
                                                              ('accel_scale', ['accel_scale_x'])]
    assert data.vehicles == ['UAV-1', 'UAV-2']
    assert any('1 of 3 flights have no estimate' in n for n in data.notes)
    same_time = trends.collect([_row('a'), _row('b')])  # simulated flights share their start time
    assert not same_time.by_date and same_time.x == [1, 2] and same_time.vehicles == ['(vehicle unknown)']
    assert any('in table order instead of by date' in n for n in same_time.notes)
