#!/usr/bin/env python3
"""Accuracy of the multi-source fit (issue 3) against each position source alone, from simulated truth.

Simulates ``multi_source`` for several seeds (two radars with their own biases, baro and radio
altimeters, GNSS, the IMU's AHRS), estimates it with the shipped config and again with each position
source alone (GNSS, radar A, radar B: with the IMU and the AHRS; a lone radar's biases held at 0, as
they cannot be separated without a reference), and prints per run the position error rms against the
truth and the largest source-bias error in reported standard errors, then per source bias the spread
of its error over the seeds against its reported standard error (1 = honest error bars). The figures
of docs/configuration.md:

    python benchmarks/multi_source.py --seeds 10
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flight_state_estimator.core import estimate  # noqa: E402
from flight_state_estimator.geodesy import localize  # noqa: E402
from flight_state_estimator.params import load_settings  # noqa: E402
from flight_state_estimator.sim.flight import simulate  # noqa: E402

SOURCE_BIASES = ('radar_a_', 'radar_b_', 'baro_', 'radalt_', 'ahrs_')
ALONE = ('gnss', 'radar_a', 'radar_b')


def run(flight, options) -> tuple[object, float, float]:
    record, options = localize(flight.record, options)
    t0 = time.perf_counter()
    est = estimate(record, options)
    elapsed = time.perf_counter() - t0
    error = est.outputs().odometry.position - flight.truth.position
    return est, float(np.sqrt(np.mean(np.sum(error**2, axis=1)))), elapsed


def alone(options, name: str):
    kept = [
        dataclasses.replace(s, estimate_bias=(False,) * len(s.sigma))
        for s in options.sources
        if s.name == name
    ]
    kept += [s for s in options.sources if s.kind == 'imu_orientation']
    return dataclasses.replace(options, sources=tuple(kept))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=5)
    args = parser.parse_args()
    options = load_settings('multi_source').estimator
    rows, zs = [], {}
    print('seed  joint m  ' + '  '.join(f'{n} alone m' for n in ALONE) + '  worst |bias error|/se  time s')
    for seed in range(args.seeds):
        flight = simulate('multi_source', seed)
        est, joint, elapsed = run(flight, options)
        values, se = est.parameter_values(), est.standard_errors()
        for n in values:
            if n.startswith(SOURCE_BIASES) and se[n] > 0:
                zs.setdefault(n, []).append((values[n] - flight.truth.parameters[n]) / se[n])
        z = max(abs(v[-1]) for v in zs.values())
        singles = [run(flight, alone(options, n))[1] for n in ALONE]
        rows.append([joint, *singles, z])
        print(
            f'{seed:4d}  {joint:7.3f}  '
            + '  '.join(f'{x:{len(n) + 8}.3f}' for x, n in zip(singles, ALONE))
            + f'  {z:21.2f}  {elapsed:6.2f}'
        )
    a = np.array(rows)
    print(
        'median  '
        + '  '.join(f'{x:.3f}' for x in np.median(a[:, :4], axis=0))
        + f'   worst z {a[:, 4].max():.2f}; joint better than every single source in '
        f'{int(np.sum(np.all(a[:, :1] < a[:, 1:4], axis=1)))}/{len(a)} seeds'
    )
    print('spread / se (rms of error / reported se over the seeds) per source bias:')
    for n, v in zs.items():
        print(f'  {n:24s} {np.sqrt(np.mean(np.square(v))):.2f}')


if __name__ == '__main__':
    main()
