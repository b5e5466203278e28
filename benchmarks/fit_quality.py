"""The fit-quality gate on simulated flights: how often it passes the right configs (its false alarms,
designed to be about 1 %) and how often it fails each sabotage of issue 13 with the right cause named.

    python benchmarks/fit_quality.py --seeds 10 [--scenarios xv5_transition gnss_ahrs ...]

Per scenario and seed, with the scenario's shipped config: the right config; every position sigma / 10;
the pose stamps 0.3 s late; the other attitude model; the IMU in FRD read as FLU. Prints a markdown table
(the figures of docs/accuracy.md) and, with --json, the per-run outcomes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flight_state_estimator.core import estimate  # noqa: E402
from flight_state_estimator.errors import FseError  # noqa: E402
from flight_state_estimator.params import load_settings  # noqa: E402
from flight_state_estimator.sim.flight import simulate  # noqa: E402

#: sabotage -> the cause the gate must name (the failing test's name)
EXPECTED = {'right': None, 'sigma / 10': 'scale', 'pose 0.3 s late': 'delay',
            'other attitude model': 'attitude_model', 'FRD read as FLU': 'imu_biases'}


def sabotages(scenario: str, record):
    """(name, record, --set items) of each sabotage that applies to the scenario's config."""
    pose = load_settings(scenario).estimator.pose
    yield 'right', record, []
    if any(pose.position_sigma):
        tenth = ','.join(str(s / 10) for s in pose.position_sigma)
        yield 'sigma / 10', record, [f'pose.position_sigma=[{tenth}]']
    if record.pose is not None:
        late = dataclasses.replace(record.pose, t=record.pose.t + 0.3)
        yield 'pose 0.3 s late', dataclasses.replace(record, pose=late), []
    if any(pose.attitude_sigma) and not load_settings(scenario).estimator.prior:
        other = 'misalignment' if pose.attitude_model == 'euler' else 'euler'
        yield 'other attitude model', record, [f'pose.attitude_model={other}']
    imu = record.imu
    frd = dataclasses.replace(imu, angular_velocity=imu.angular_velocity * [1, -1, -1],
                              linear_acceleration=imu.linear_acceleration * [1, -1, -1])
    yield 'FRD read as FLU', dataclasses.replace(record, imu=frd), []


def one(scenario: str, seed: int) -> list[dict]:
    record = simulate(scenario, seed).record
    out = []
    for name, rec, sets in sabotages(scenario, record):
        started = time.perf_counter()
        try:
            est = estimate(rec, load_settings(scenario, sets).estimator)
            worst = est.fit_quality().worst
            row = {'status': est.status, 'cause': worst.name if worst else None,
                   'message': est.fit_quality().message()}
        except FseError as err:  # refused before or during the estimate, with its one-line error
            row = {'status': 'error', 'cause': type(err).__name__, 'message': str(err)}
        row.update(scenario=scenario, seed=seed, sabotage=name, seconds=time.perf_counter() - started)
        out.append(row)
    return out


def table(rows: list[dict]) -> str:
    scenarios = sorted({r['scenario'] for r in rows}, key=lambda s: [r['scenario'] for r in rows].index(s))
    lines = ['| scenario | sabotage | runs | gate fails | right cause named | other outcome |',
             '| --- | --- | ---: | ---: | ---: | --- |']
    for scenario in scenarios:
        for name, cause in EXPECTED.items():
            runs = [r for r in rows if r['scenario'] == scenario and r['sabotage'] == name]
            if not runs:
                continue
            fails = [r for r in runs if r['status'] != 'converged']
            right = [r for r in fails
                     if cause is not None and (r['cause'] == cause or r['status'] == 'error')]
            others = sorted({f"{r['status']}:{r['cause']}" for r in runs
                             if (cause is None and r['status'] != 'converged') or
                             (cause is not None and r not in right)})
            lines.append(f"| {scenario} | {name} | {len(runs)} | {len(fails)} | "
                         f"{'-' if cause is None else len(right)} | {', '.join(others) or '-'} |")
    return '\n'.join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    parser.add_argument('--scenarios', nargs='+', default=['xv5_transition', 'wake_vortex', 'gnss_ahrs'])
    parser.add_argument('--json', action='store_true', help='also print every run as JSON')
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    rows = [row for scenario in args.scenarios for seed in range(args.seeds) for row in one(scenario, seed)]
    print(table(rows))
    if args.json:
        print(json.dumps(rows, indent=1))


if __name__ == '__main__':
    main()
