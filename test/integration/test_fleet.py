"""Many flights on a real Dask LocalCluster (2 worker processes): the table, resume and append, URLs,
real PX4 logs without -c, the trends report, and (last: it leaves the cluster restarting a worker) a
killed worker.

Most batches run in this process against one module-wide cluster (``fleet.run(..., scheduler=ADDRESS)``,
the --scheduler path); one runs `fse estimate ... --workers 2` as a subprocess with its own LocalCluster.
"""

from __future__ import annotations

import datetime
import json
import logging
import os
import re
import shutil
import signal
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from flight_state_estimator import cli, fleet
from flight_state_estimator.bagio import read_output, write_input_bag
from flight_state_estimator.errors import BagError
from flight_state_estimator.fleet import cluster as fleet_cluster
from flight_state_estimator.fleet import identity, layout, planning, table
from flight_state_estimator.sim import flight as simulate

pytest.importorskip('distributed')
REALDATA = Path(__file__).resolve().parents[2] / '..' / 'shared' / 'realdata'
TESTDATA = Path(__file__).resolve().parents[1] / 'data'
OUTDIR_AFTER = ['f1_estimate', 'f2_estimate', 'f3_estimate', 'flights.csv', 'flights.parquet']
REAL_DIGESTS = {  # from ../shared/realdata/README.md
    'gps_interference': 'bed9a8ade82956510d89b507442310d27b38f73d01ce0ed72611ec9bc7ce3afe',
    'sample_px4_events': '4b43a23a7b7f649004facba5c7835d800bbc8cc13e71cbc96678d971451e3d7e',
}


def _name_vehicle(bag: Path, vehicle: str) -> None:
    """Say in the bag's metadata.yaml which vehicle flew it (rosbag2 custom_data)."""
    meta = bag / 'metadata.yaml'
    text = meta.read_text()
    assert '  custom_data:\n' in text  # our writer's marker is there: the vehicle goes beside it
    meta.write_text(text.replace('  custom_data:\n', f'  custom_data:\n    vehicle: {vehicle}\n', 1))


@pytest.fixture(scope='module')
def flights(tmp_path_factory) -> dict[str, Path]:
    """Four 20-s XV-5 flights of two vehicles (f1-f3 rosbag2 folders that name their vehicle, f4 a
    single .mcap file), one whose pose is stamped 0.3 s late (a poor fit), one without its /pose topic
    (which the config needs: it fails)."""
    root = tmp_path_factory.mktemp('flights')
    paths = {}
    for seed in (1, 2, 3, 4):
        path = root / (f'f{seed}' if seed < 4 else f'f{seed}.mcap')
        simulate.write_simulation(path, simulate.simulate('xv5_transition', seed, duration=20.0))
        if path.is_dir():
            _name_vehicle(path, 'XV-5A' if seed <= 2 else 'XV-5B')
        paths[f'f{seed}'] = path
    late = simulate.simulate('xv5_transition', 6, duration=20.0).record
    write_input_bag(root / 'late_pose', replace(late, pose=replace(late.pose, t=late.pose.t + 0.3)))
    paths['late_pose'] = root / 'late_pose'
    broken = simulate.simulate('xv5_transition', 5, duration=20.0).record
    write_input_bag(root / 'no_pose', replace(broken, pose=None))
    paths['no_pose'] = root / 'no_pose'
    return paths


@pytest.fixture(scope='module')
def cluster():
    """A LocalCluster of 2 worker processes and a client of it, for the tests that watch or kill workers."""
    import distributed

    local = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=':0', silence_logs=logging.ERROR)
    client = distributed.Client(local)
    yield local, client
    client.close()
    local.close()


@pytest.fixture(scope='module')
def cli_batch(flights, run_fse, tmp_path_factory):
    """`fse estimate f1 f2 f3 late_pose no_pose -o OUT --workers 2` (its own LocalCluster), once."""
    out = tmp_path_factory.mktemp('cli') / 'estimates'
    inputs = [flights[n] for n in ('f1', 'f2', 'f3', 'late_pose', 'no_pose')]
    proc = run_fse(['estimate', *inputs, '-o', out, '-c', 'xv5_transition', '--workers', '2'])
    return proc, out


def _batch(inputs, out: Path, scheduler: str, sets=(), **kwargs) -> fleet.cluster.BatchResult:
    plan = fleet.plan([str(p) for p in inputs], str(out), 'xv5_transition', list(sets), **kwargs)
    return fleet.run(plan, scheduler=scheduler)


def _by_flight(rows):
    return {r['flight']: r for r in rows}


def test_a_batch_on_a_local_cluster(cli_batch, flights):
    proc, out = cli_batch
    assert proc.returncode == 3, proc.stderr  # the failed flight's code (missing topic); the others completed
    assert 'Traceback' not in proc.stderr
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTDIR_AFTER + ['late_pose_estimate'])
    rows = table.read_rows(out / 'flights.parquet')
    assert [r['flight'] for r in rows] == ['f1', 'f2', 'f3', 'late_pose', 'no_pose']  # input order
    assert [r['status'] for r in rows] == ['converged'] * 3 + ['poor_fit', 'failed']
    assert [r['exit_code'] for r in rows] == [0, 0, 0, 7, 3]
    assert [r['fit_passed'] for r in rows] == [True] * 3 + [False, None]
    late, failed = rows[3], rows[4]
    assert 'time delay' in late['fit_causes'] and late['output'] == str(out / 'late_pose_estimate')
    assert 'required topic /pose' in failed['message'] and failed['output'] is None
    assert [r['vehicle'] for r in rows] == ['XV-5A', 'XV-5A', 'XV-5B', None, None]
    lines = proc.stdout.splitlines()
    assert lines[0].split() == ['flight', 'status', 'exit', 'iterations', 'time', '(s)', 'output']
    assert lines[4].split()[:3] == ['late_pose', 'poor_fit', '7'] and lines[5].split()[:3] == [
        'no_pose', 'failed', '3']
    assert lines[6] == '5 flights: 3 converged, 1 poor fit, 0 not converged, 0 diverged, 1 failed'
    assert lines[7] == f'table: {out / "flights.parquet"}, {out / "flights.csv"} (5 flights)'
    assert '2 Dask workers; dashboard: ' in proc.stderr
    assert sum(bool(re.search(r'\] f\d: converged after', line)) for line in proc.stderr.splitlines()) == 3
    assert any('late_pose: poor fit in' in line for line in proc.stderr.splitlines())
    assert any('no_pose: failed (exit 3)' in line for line in proc.stderr.splitlines())
    assert 'fse: flights: 5 of 5 flights in' in proc.stderr


def test_the_table_holds_what_a_single_estimate_gives(cli_batch, flights, tmp_path, capsys):
    _, out = cli_batch
    row = _by_flight(table.read_rows(out / 'flights.parquet'))['f1']
    code = cli.main(['estimate', str(flights['f1']), '-o', str(tmp_path / 'single'), '-c', 'xv5_transition',
                     '--json', '-q'])
    assert code == 0
    single = json.loads(capsys.readouterr().out)
    for p in single['parameters']:
        assert row[f'param.{p["name"]}'] == pytest.approx(p['value'], abs=1e-6 * p['std_error'] + 1e-15)
        assert row[f'param.{p["name"]}.se'] == pytest.approx(p['std_error'], rel=1e-9)
        assert row['_units'][f'param.{p["name"]}'] == p['unit']
    assert row['iterations'] == single['iterations']
    assert row['cost'] == pytest.approx(single['cost'], rel=1e-12)
    assert row['status'] == single['status'] and row['fit_passed'] == single['fit_quality']['passed']
    assert row['fit_chi2_per_dof'] == pytest.approx(single['fit_quality']['chi2_per_dof'], rel=1e-12)
    for label, figures in single['fit_quality']['components'].items():
        for key, value in figures.items():
            assert row[f'fit.{label}.{key}'] == pytest.approx(value, rel=1e-9, abs=1e-15)
    assert (row['input_sha256'], row['input_bytes']) == identity.input_digest(flights['f1'])
    assert row['start_time'] == datetime.datetime(2023, 11, 14, 22, 13, 24, tzinfo=datetime.timezone.utc)
    assert row['duration'] == pytest.approx(20.0) and row['imu_samples'] == 2001
    assert 20.0 < row['peak_memory'] < 4000.0 and row['runtime'] > 0.0
    wind = read_output(out / 'f1_estimate').wind.velocity.mean(axis=0)
    assert (row['wind.east'], row['wind.north'], row['wind.up']) == pytest.approx(tuple(wind), abs=1e-9)


def test_resume_a_stopped_batch_then_append(flights, cluster, tmp_path):
    local, _ = cluster
    out = tmp_path / 'out'
    first = _by_flight(_batch([flights['f1'], flights['f2']], out, local.scheduler_address).rows)
    assert [r['status'] for r in first.values()] == ['converged', 'converged']
    # Stop the batch the hard way: f2's row still in the journal (the table not yet rewritten); f3's
    # worker killed between renaming its output bag into place and its row into the journal (the bag:
    # f1's here, a bag of ours) and a rerun of it killed writing the bag (its temporary beside it).
    rows = table.read_rows(out / 'flights.parquet')
    table.write_table(out, rows[:1])
    journal = layout.journal_dir(out)
    journal.mkdir(parents=True, exist_ok=True)
    (journal / 'f2.json').write_text(json.dumps(rows[1], default=str))
    layout.staging_dir(out, 'f3').mkdir(parents=True)
    shutil.copytree(out / 'f1_estimate', out / 'f3_estimate')
    half = out / '.f3_estimate.fse-dead0001.partial' / 'f3_estimate'
    half.mkdir(parents=True)
    (half / 'f3_estimate_0.mcap').write_bytes(b'half a bag')

    resumed = _batch([flights['f1'], flights['f2'], flights['f3']], out, local.scheduler_address)
    by = _by_flight(resumed.rows)
    assert by['f1'].get('skipped') and by['f2'].get('skipped') and not by['f3'].get('skipped')
    assert by['f3']['status'] == 'converged'
    assert read_output(out / 'f3_estimate').summary['cost'] == pytest.approx(by['f3']['cost'], rel=1e-12)
    assert by['f3']['cost'] != pytest.approx(first['f1']['cost'])  # f3's own estimate replaced f1's copy
    assert sorted(p.name for p in out.iterdir()) == OUTDIR_AFTER  # the temporary removed, no lock left
    stored = table.read_rows(out / 'flights.parquet')
    assert [r['flight'] for r in stored] == ['f1', 'f2', 'f3']
    for row in stored[:2]:  # untouched: the rows of the first batch
        assert row['finished_at'] == datetime.datetime.fromisoformat(first[row['flight']]['finished_at'])
    assert not journal.exists() and not layout.staging_dir(out, 'f3').exists()

    f4 = tmp_path / 'day2' / 'f4.mcap'
    f4.parent.mkdir()
    shutil.copy2(flights['f4'], f4)
    (tmp_path / 'day2' / 'flights.csv').write_text('path,vehicle\nf4.mcap,XV-5B\n')  # the file's vehicle
    _batch([], out, local.scheduler_address, list_file=str(tmp_path / 'day2' / 'flights.csv'))  # appends
    appended = table.read_rows(out / 'flights.parquet')
    assert [r['flight'] for r in appended] == ['f1', 'f2', 'f3', 'f4']
    assert appended[:3] == stored
    assert appended[3]['vehicle'] == 'XV-5B' and appended[3]['batch'] != stored[2]['batch']
    moved = tmp_path / 'archive' / 'f4.mcap'  # the log archived elsewhere: the same flight, not run again
    moved.parent.mkdir()
    f4.rename(moved)
    (again,) = _batch([moved], out, local.scheduler_address).rows
    assert again.get('skipped') and table.read_rows(out / 'flights.parquet')[3]['input'] == str(moved)
    with pytest.raises(BagError, match='f1_estimate: holds the estimate of .* with other settings'):
        _batch([flights['f1']], out, local.scheduler_address, sets=['solver.max_iterations=7'])


def test_existing_outputs_refused_up_front_and_replaced_only_when_ours(flights, cluster, tmp_path, capsys):
    out = tmp_path / 'estimates'
    inputs = [str(flights['f1']), str(flights['f2'])]
    (out / 'f2_estimate').mkdir(parents=True)  # a folder we did not write: never replaced
    assert cli.main(['estimate', *inputs, '-o', str(out), '-c', 'xv5_transition', '--overwrite']) == 4
    assert 'f2_estimate: exists and was not written by flight_state_estimator' in capsys.readouterr().err
    (out / 'f2_estimate').rmdir()
    write_input_bag(out / 'f2_estimate', simulate.simulate('xv5_transition', 4, duration=20.0).record)
    assert cli.main(['estimate', *inputs, '-o', str(out), '-c', 'xv5_transition']) == 4
    assert 'f2_estimate: output bag exists already' in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ['f2_estimate']  # nothing was started
    rows = _batch(inputs, out, cluster[0].scheduler_address, overwrite=True).rows
    assert [r['status'] for r in rows] == ['converged', 'converged']
    assert read_output(out / 'f2_estimate').summary['converged']  # ours (a bag we wrote): replaced


def test_inputs_by_url_are_copied_and_hashed_on_the_worker(flights, cluster, tmp_path):
    local, _ = cluster
    result = _batch([flights['f2'].as_uri()], tmp_path / 'out', local.scheduler_address)
    (row,) = result.rows
    assert row['status'] == 'converged' and row['input'] == flights['f2'].as_uri()
    assert row['input_sha256'] == identity.input_digest(flights['f2'])[0] and row['vehicle'] == 'XV-5A'
    assert sorted(p.name for p in (tmp_path / 'out').iterdir()) == [
        'f2_estimate', 'flights.csv', 'flights.parquet']  # the copy of the input removed


def test_our_local_workers_keep_the_adaptive_malloc_and_one_blas_thread(monkeypatch):
    # a nanny sets its pre-spawn environment in its own process too: the module's plain cluster did
    monkeypatch.delenv('MALLOC_TRIM_THRESHOLD_', raising=False)
    with fleet_cluster.open_client(None, 1) as client:
        keys = ('MALLOC_TRIM_THRESHOLD_', 'OPENBLAS_NUM_THREADS')
        environ = client.run(lambda: [os.environ.get(k) for k in keys])
        assert list(environ.values()) == [[None, '1']]


@pytest.fixture(scope='module')
def real_rows(cluster, tmp_path_factory):
    """Two real PX4 logs as one batch without -c (each flight with the config generated from it, as
    `fse estimate LOG` alone): the SITL log of ../shared/realdata and the quadrotor of test/data."""
    logs = [REALDATA / 'sample_px4_events.ulg', TESTDATA / 'ekf_failure_first_40s.ulg']
    if not logs[0].exists():
        pytest.skip(f'no real logs in {REALDATA}')
    out = tmp_path_factory.mktemp('real') / 'out'
    plan = fleet.plan([str(p) for p in logs], str(out), None, [])
    return out, _by_flight(fleet.run(plan, scheduler=cluster[0].scheduler_address).rows)


def test_real_logs_are_rows_of_their_own_generated_configs(real_rows, tmp_path, capsys):
    out, rows = real_rows
    sitl, quad = rows['sample_px4_events'], rows['ekf_failure_first_40s']
    assert sitl['input_sha256'] == REAL_DIGESTS['sample_px4_events']
    assert sitl['vehicle'] == 'PX4_SITL'
    assert quad['vehicle'] == 'NXP_MR_TROPIC:00050000000000000000615bb0a12b3c19d7'
    assert sitl['start_time'].startswith('2024-03-18T14:49:10') and sitl['config'] == planning.GENERATED
    assert (quad['status'], quad['exit_code'], quad['output']) == (
        'poor_fit', 7, str(out / 'ekf_failure_first_40s_estimate'))  # flagged, written, the batch went on
    code = cli.main(['estimate', sitl['input'], '-o', str(tmp_path / 'single'), '--json', '-q'])
    single = json.loads(capsys.readouterr().out)
    assert (sitl['status'], sitl['exit_code']) == (single['status'], code) == ('converged', 0)
    assert sitl['iterations'] == single['iterations']
    for p in single['parameters']:
        assert sitl[f'param.{p["name"]}'] == pytest.approx(p['value'], abs=1e-6 * p['std_error'] + 1e-15)
        assert sitl[f'param.{p["name"]}.se'] == pytest.approx(p['std_error'], rel=1e-9)


def test_what_the_other_real_log_says_of_itself():
    """gps_interference.ulg (a minute's estimate: not run here) as the worker reads its identity."""
    log = REALDATA / 'gps_interference.ulg'
    if not log.exists():
        pytest.skip(f'no real logs in {REALDATA}')
    assert identity.input_digest(log) == (REAL_DIGESTS['gps_interference'], log.stat().st_size)
    facts = identity.log_facts(log)
    assert facts.vehicle == 'CUAV_7_NANO:000600000000303736303532511100290025' and facts.start_time is None


def test_fleet_report_of_the_table(cli_batch, tmp_path, capsys):
    _, out = cli_batch
    page = tmp_path / 'trends.html'
    assert cli.main(['fleet', 'report', str(out / 'flights.parquet'), '-o', str(page)]) == 0
    html = page.read_text()
    for text in ('Fleet trends', 'Gyro biases', 'Accelerometer biases', 'Attitude source biases',
                 'Fit quality', 'Wind per flight', 'XV-5A', 'XV-5B', 'required topic /pose',
                 '1 of 5 flights have no estimate', 'poor fit'):
        assert text in html
    assert sorted(p.name for p in (tmp_path / 'trends_files').iterdir()) == [
        '.fse-report', 'accel_bias.png', 'attitude_bias.png', 'fit.png', 'gyro_bias.png', 'wind.png']
    assert cli.main(['fleet', 'report', str(out / 'flights.parquet'), '-o', str(page)]) == 4
    assert 'trends.html: report exists already' in capsys.readouterr().err
    table_path = str(out / 'flights.parquet')
    assert cli.main(['fleet', 'report', table_path, '-o', str(page), '--overwrite']) == 0
    assert cli.main(['fleet', 'report', table_path, '-o', table_path]) == 2
    assert 'the fleet report is an HTML page' in capsys.readouterr().err


def test_a_worker_killed_mid_flight_is_rerun_and_leaves_no_partial_output(flights, cluster, tmp_path):
    local, client = cluster
    out = tmp_path / 'out'
    plan = fleet.plan([str(flights[n]) for n in ('f1', 'f2', 'f3')], str(out), 'xv5_transition', [])
    done: dict[str, object] = {}
    batch = threading.Thread(
        target=lambda: done.update(result=fleet.run(plan, scheduler=local.scheduler_address)))
    pids = client.run(os.getpid)
    batch.start()
    killed = None
    deadline = time.monotonic() + 60.0
    while killed is None and time.monotonic() < deadline:
        for worker, keys in client.processing().items():
            running = [j.flight for j in plan.jobs for k in keys if k.startswith(f'fse-flight-{j.flight}-')]
            if running and layout.staging_dir(out, running[0]).exists():  # the flight has started there
                os.kill(pids[worker], signal.SIGKILL)
                killed = (worker, running[0])
                break
        time.sleep(0.005)
    batch.join(timeout=120.0)
    assert killed is not None and not batch.is_alive()
    worker, victim = killed
    rows = _by_flight(done['result'].rows)
    summary = {f: (r['status'], r['worker'], r.get('message')) for f, r in rows.items()}
    assert rows[victim]['worker'] != worker, (killed, summary)  # rerun elsewhere
    assert all(r['status'] == 'converged' for r in rows.values()), (killed, summary)
    assert read_output(out / f'{victim}_estimate').summary['converged']
    assert sorted(p.name for p in out.iterdir()) == OUTDIR_AFTER  # no temporary, lock or staging left
