#!/usr/bin/env python3
"""Hours of flight, in seconds: `fse estimate` end to end on long simulated flights, and a baseline.

For each flight length (default 5, 20 and 60 minutes) this script

1. simulates the ``long_flight`` scenario (100 Hz IMU with drifting gyro biases, 5 Hz GNSS positions +
   AHRS attitude as the pose, 50 Hz air data in wind and turbulence) and writes it as an mcap bag;
2. runs ``fse estimate BAG -o OUT -c CONFIG [--set ...]`` in a child process (read -> estimate ->
   write), with a timeout, and reports its wall time, time per flight-minute, peak resident memory
   (``os.wait4`` rusage of that child), exit status and the errors against the simulated truth;
3. runs the baseline the issue asks for, the straightforward approach to the same problem: per-message
   bag decoding (``read_flight(bulk=False)``), single shooting from one initial condition, influence
   functions by forward finite differences (n_free + 1 propagations per iteration,
   ``core.evaluation.evaluate(jacobian=False)``), plain Gauss-Newton with step halving; in a child
   process with the same timeout;
4. times the kernels per 1000 IMU samples: one multiple-shooting Gauss-Newton iteration (every segment
   evaluated with its sensitivities, the defects, the sparse solve), the kinematics alone, the error
   bars, and the baseline's finite-difference Jacobian.

``--set KEY=VALUE`` is passed to `fse estimate` (and to the baseline and the kernels), so the
segment settings of multiple shooting can be given once they exist. The end-to-end figures of
docs/performance.md come from:

    python benchmarks/long_flight.py --minutes 5 20 60
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flight_state_estimator.sim import flight as simulate  # noqa: E402
from flight_state_estimator.sim.truth import load_truth  # noqa: E402

NS_PER_S = 1e9


# ------------------------------------------------------------------------------------ child processes


def run_child(argv: list[str], timeout: float, env: dict[str, str] | None = None) -> dict:
    """Run argv; wall time s, peak RSS MiB (this child's own rusage), exit code, stdout, stderr tail."""
    out, err = tempfile.TemporaryFile(), tempfile.TemporaryFile()
    started = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=out, stderr=err, env=env, start_new_session=True)
    status, usage, timed_out = None, None, False
    while True:
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        if pid:
            break
        if time.perf_counter() - started > timeout:
            os.killpg(proc.pid, signal.SIGKILL)  # the child and anything it started
            _, status, usage = os.wait4(proc.pid, 0)
            timed_out = True
            break
        time.sleep(0.05)
    wall = time.perf_counter() - started
    proc.returncode = os.waitstatus_to_exitcode(status)
    out.seek(0)
    err.seek(0)
    return {'wall': wall, 'peak_mib': usage.ru_maxrss / 1024.0, 'code': proc.returncode,
            'timed_out': timed_out, 'stdout': out.read().decode(errors='replace'),
            'stderr': err.read().decode(errors='replace')}


def source_env() -> dict[str, str]:
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), *filter(None, [env.get('PYTHONPATH')])])
    return env


def status_of(result: dict) -> str:
    if result['timed_out']:
        return 'timed out'
    return {0: 'converged', 6: 'not converged'}.get(result['code'], f'failed (exit {result["code"]})')


# --------------------------------------------------------------------------------------- accuracy


def errors_against_truth(output_bag: Path, input_bag: Path) -> dict:
    """Position rms (m), attitude rms (deg) and gyro-bias error (deg/h, worst axis) of an output bag."""
    from scipy.spatial.transform import Rotation

    from flight_state_estimator.bagio import read_output

    out, truth = read_output(output_bag), load_truth(input_bag)
    index = np.searchsorted(truth.t, out.odometry.t)
    position = np.sqrt(np.mean(np.sum((out.odometry.position - truth.position[index]) ** 2, axis=1)))
    estimated = Rotation.from_quat(out.odometry.orientation)
    rotation = estimated.inv() * Rotation.from_quat(truth.orientation[index])
    attitude = math.degrees(float(np.sqrt(np.mean(rotation.magnitude() ** 2))))
    gyro_true = np.array([truth.parameters[f'gyro_bias_{a}'] for a in 'xyz'])
    gyro = np.abs(out.biases.gyro - gyro_true).max() * 180.0 / math.pi * 3600.0
    return {'position_rms_m': float(position), 'attitude_rms_deg': attitude,
            'gyro_bias_err_deg_h': float(gyro)}


# --------------------------------------------------------------------------------------- baseline


def baseline(bag: str, config: str, sets: list[str], max_iterations: int) -> dict:
    """Per-message decoding + single shooting + finite-difference influence functions (Gauss-Newton)."""
    from flight_state_estimator.bagio import read_flight
    from flight_state_estimator.core.evaluation import evaluate
    from flight_state_estimator.core.problem import build_problem, initial_values
    from flight_state_estimator.params import load_settings

    timings = {}
    started = time.perf_counter()
    settings = load_settings(config, sets)
    pose, air = settings.estimator.pose, settings.estimator.air_data
    record = read_flight(bag, settings.topics, need_pose=any(pose.position_sigma) or any(pose.attitude_sigma),
                         need_air_data=any(air.sigma), bulk=False)
    timings['read_s'] = time.perf_counter() - started
    problem = build_problem(record, settings.estimator)
    values = initial_values(problem)
    n_free = problem.layout.free.size
    r = evaluate(problem, values, jacobian=False).r
    cost = 0.5 * float(r @ r)
    stop, iterations = 'iteration limit', 0
    for iterations in range(1, max_iterations + 1):
        J = finite_difference_jacobian(problem, values, r, evaluate)
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        for scale in (1.0, 0.5, 0.25, 0.125, 0.0625):
            candidate = problem.layout.stepped(values, scale * step)
            r_new = evaluate(problem, candidate, jacobian=False).r
            new_cost = 0.5 * float(r_new @ r_new)
            if np.isfinite(new_cost) and new_cost < cost:
                break
        else:
            stop = 'stalled'  # no step along the finite-difference direction lowers the cost
            break
        relative = (cost - new_cost) / max(cost, 1e-300)
        values, r, cost = candidate, r_new, new_cost
        print(f'baseline iteration {iterations}: cost {cost:.6g}', file=sys.stderr, flush=True)
        if relative < settings.estimator.solver.cost_tolerance:
            stop = 'converged'
            break
    timings['total_s'] = time.perf_counter() - started
    return {'iterations': iterations, 'stop': stop, 'cost': cost, 'n_free': n_free, **timings}


def finite_difference_jacobian(problem, values, r: np.ndarray, evaluate, h: float = 1e-6) -> np.ndarray:
    """d r / d(free coordinates) by forward differences: one propagation per free parameter."""
    n_free = problem.layout.free.size
    J = np.empty((r.size, n_free))
    for j in range(n_free):
        e = np.zeros(n_free)
        e[j] = h
        J[:, j] = (evaluate(problem, problem.layout.stepped(values, e), jacobian=False).r - r) / h
    return J


# ---------------------------------------------------------------------------------------- kernels


def kernels(minutes: list[float], config: str, sets: list[str], repeat: int = 3) -> list[dict]:
    """Per 1000 IMU samples: one multiple-shooting Gauss-Newton iteration (every segment evaluated with
    its sensitivities, the defects, the sparse normal-equation solve), the kinematics alone (integration
    + sensitivities of every segment), the error bars (selected sandwich blocks + state covariances),
    and the finite-difference Jacobian of single shooting (the baseline's kernel)."""
    from flight_state_estimator.core import segments
    from flight_state_estimator.core.evaluation import evaluate, trajectory
    from flight_state_estimator.core.problem import build_problem, initial_values
    from flight_state_estimator.core.segments import plan as segment_plan
    from flight_state_estimator.core.segments import shooting
    from flight_state_estimator.core.segments import uncertainty as segment_uncertainty
    from flight_state_estimator.params import load_settings

    settings = load_settings(config, sets)
    rows = []
    for length in minutes:
        record = simulate.simulate('long_flight', 0, duration=60.0 * length).record
        problem = build_problem(record, settings.estimator)
        plan = segments.plan_segments(problem.t, settings.estimator, problem.t_shift)
        shared = settings.estimator.segments.bias_model == 'shared'
        segs, n_coords = segment_plan.build_segments(problem, plan, shared)
        values = shooting._initial(segs)

        def iteration():
            st = shooting._evaluate(segs, n_coords, values, True)
            shooting._solve_normal(st.normal, st.gradient, 0.0)
            return st

        def kinematics():
            for seg, v in zip(segs, values):
                trajectory(seg.problem, v)

        best = {'iteration': math.inf, 'kinematics': math.inf, 'error_bars': math.inf}
        for _ in range(repeat):
            best['iteration'] = min(best['iteration'], _timed(iteration))
            best['kinematics'] = min(best['kinematics'], _timed(kinematics))
        st = iteration()
        traj, keep = shooting._concatenate(segs, st.evaluations, problem)
        best['error_bars'] = _timed(
            lambda: segment_uncertainty.segmented_uncertainty(problem, segs, st, keep, traj.t.size))
        single = initial_values(problem)
        r = evaluate(problem, single, jacobian=False).r
        best['fd_jacobian'] = _timed(lambda: finite_difference_jacobian(problem, single, r, evaluate))
        n = problem.t.size
        rows.append({'minutes': length, 'imu_samples': n, 'segments': len(segs), 'coordinates': n_coords,
                     **{f'{k}_s': v for k, v in best.items()},
                     **{f'{k}_ms_per_1000': 1e6 * v / n for k, v in best.items()}})
    return rows


def _timed(fn) -> float:
    started = time.perf_counter()
    fn()
    return time.perf_counter() - started


# ------------------------------------------------------------------------------------------- main


def build_bag(root: Path, length: float, seed: int) -> tuple[Path, float]:
    bag = root / f'long_{length:g}min.mcap'
    started = time.perf_counter()
    flight = simulate.simulate('long_flight', seed, duration=60.0 * length)
    simulate.write_simulation(bag, flight, overwrite=True)
    return bag, time.perf_counter() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--minutes', type=float, nargs='+', default=[5.0, 20.0, 60.0])
    parser.add_argument('-c', '--config', default='gnss_ahrs',
                        help='config for fse estimate (default gnss_ahrs)')
    parser.add_argument('--set', action='append', default=[], dest='sets', metavar='KEY=VALUE',
                        help='passed to fse estimate, the baseline and the kernels (repeatable)')
    parser.add_argument('--timeout', type=float, default=900.0, help='s per child run (default 900)')
    parser.add_argument('--baseline-iterations', type=int, default=30)
    parser.add_argument('--no-baseline', action='store_true')
    parser.add_argument('--kernel-minutes', type=float, nargs='*', default=[1.0, 5.0, 20.0, 60.0])
    parser.add_argument('--keep', metavar='DIR', help='keep the bags in DIR (default: a temporary folder)')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--baseline-child', nargs=2, metavar=('BAG', 'JSON'), help=argparse.SUPPRESS)
    args = parser.parse_args()

    if args.baseline_child:  # the baseline runs in a child of its own: time, memory, timeout
        result = baseline(args.baseline_child[0], args.config, args.sets, args.baseline_iterations)
        Path(args.baseline_child[1]).write_text(json.dumps(result))
        return 0

    root = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix='fse_long_'))
    root.mkdir(parents=True, exist_ok=True)
    sets = [arg for s in args.sets for arg in ('--set', s)]
    rows = []
    try:
        for length in args.minutes:
            bag, build_s = build_bag(root, length, args.seed)
            out = root / f'long_{length:g}min_estimate'
            shutil.rmtree(out, ignore_errors=True)
            command = [sys.executable, '-m', 'flight_state_estimator', 'estimate', str(bag), '-o', str(out),
                       '-c', args.config, '--overwrite', '-q', *sets]
            fse = run_child(command, args.timeout, source_env())
            row = {'minutes': length, 'build_s': build_s, 'fse': fse, 'status': status_of(fse)}
            if out.exists():
                row['errors'] = errors_against_truth(out, bag)
            if not args.no_baseline:
                report = root / f'baseline_{length:g}min.json'
                report.unlink(missing_ok=True)
                command = [sys.executable, __file__, '--baseline-child', str(bag), str(report), '-c',
                           args.config, '--baseline-iterations', str(args.baseline_iterations), *sets]
                child = run_child(command, args.timeout, source_env())
                row['baseline'] = child
                row['baseline_result'] = json.loads(report.read_text()) if report.exists() else None
            rows.append(row)
            print_row(row)
    finally:
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
    print_table(rows)
    if args.kernel_minutes:
        print_kernels(kernels(args.kernel_minutes, args.config, args.sets))
    return 0


def print_row(row: dict) -> None:
    fse = row['fse']
    print(f'{row["minutes"]:g} min: fse estimate {row["status"]} in {fse["wall"]:.1f} s, '
          f'peak {fse["peak_mib"]:.0f} MiB; bag built in {row["build_s"]:.1f} s', flush=True)
    if fse['code'] not in (0, 6):
        tail = fse['stderr'].strip().splitlines()[-3:]
        print('   ' + '\n   '.join(tail), flush=True)
    if 'baseline' in row:
        b, result = row['baseline'], row['baseline_result']
        what = f'{result["iterations"]} iterations, {result["stop"]}' if result else status_of(b)
        print(f'   baseline: {what} in {b["wall"]:.1f} s, peak {b["peak_mib"]:.0f} MiB', flush=True)


def print_table(rows: list[dict]) -> None:
    print('\n| flight | IMU samples | fse estimate | wall s | s per flight-min | marginal s per flight-min | '
          'peak MiB | position rms m | attitude rms deg | baseline | baseline wall s | baseline peak MiB | '
          'speed-up |')
    print('| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: |')
    previous = None
    for row in rows:
        fse, err = row['fse'], row.get('errors')
        n = int(round(row['minutes'] * 60 * 100)) + 1
        position = f'{err["position_rms_m"]:.2f}' if err else '-'
        attitude = f'{err["attitude_rms_deg"]:.2f}' if err else '-'
        # beyond the fixed start-up (interpreter, imports): the cost of the added minutes
        marginal = '-' if previous is None else \
            f'{(fse["wall"] - previous["fse"]["wall"]) / (row["minutes"] - previous["minutes"]):.2f}'
        previous = row
        cells = [f'{row["minutes"]:g} min', str(n), row['status'], f'{fse["wall"]:.1f}',
                 f'{fse["wall"] / row["minutes"]:.2f}', marginal, f'{fse["peak_mib"]:.0f}', position,
                 attitude]
        if 'baseline' in row:
            b, result = row['baseline'], row['baseline_result']
            what = f'{result["iterations"]} it., {result["stop"]}' if result else status_of(b)
            bound = '>' if b['timed_out'] else ''
            ratio = '?' if b['timed_out'] and fse['timed_out'] else '<' if fse['timed_out'] else bound
            speed_up = f'{ratio}{b["wall"] / fse["wall"]:.1f}x'
            cells += [what, f'{bound}{b["wall"]:.1f}', f'{b["peak_mib"]:.0f}', speed_up]
        else:
            cells += ['-', '-', '-', '-']
        print('| ' + ' | '.join(cells) + ' |')


def print_kernels(rows: list[dict]) -> None:
    print('\n| flight | IMU samples | segments | coordinates | iteration ms per 1000 samples | '
          'of it kinematics | error bars ms per 1000 | single-shooting FD Jacobian ms per 1000 |')
    print('| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |')
    for r in rows:
        print(f'| {r["minutes"]:g} min | {r["imu_samples"]} | {r["segments"]} | {r["coordinates"]} | '
              f'{r["iteration_ms_per_1000"]:.2f} | {r["kinematics_ms_per_1000"]:.2f} | '
              f'{r["error_bars_ms_per_1000"]:.2f} | {r["fd_jacobian_ms_per_1000"]:.2f} |')


if __name__ == '__main__':
    sys.exit(main())
