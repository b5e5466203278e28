#!/usr/bin/env python3
"""Accuracy on the paper's worked cases (and the GNSS + AHRS flight), from simulated truth.

Simulates each scenario for several seeds, estimates it with the shipped config, and prints per case:
time per estimate, iterations, position residual rms against the sensor sigma, heading error, wind
(vortex) error, and, over the seeds, the ratio of the empirical spread of every parameter error to its
mean reported standard error, for the honest (process-noise) error bars and for the plain Cramer-Rao
bound. The accuracy figures of docs/accuracy.md come from this script:

    python benchmarks/paper_cases.py --seeds 30
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flight_state_estimator.core import estimate  # noqa: E402
from flight_state_estimator.core.frames import wrap_angle  # noqa: E402
from flight_state_estimator.params import load_settings  # noqa: E402
from flight_state_estimator.sim.flight import simulate  # noqa: E402

ANGLES = ('roll0', 'pitch0', 'yaw0')
PAPER_CASES = ('xv5_transition', 'wake_vortex', 'gnss_ahrs')  # the shipped configs' flights


def one_run(scenario: str, seed: int) -> dict:
    settings = load_settings(scenario)
    flight = simulate(scenario, seed)
    t0 = time.perf_counter()
    est = estimate(flight.record, settings.estimator)
    elapsed = time.perf_counter() - t0
    out = est.outputs()
    truth = flight.truth
    yaw = Rotation.from_quat(out.odometry.orientation).as_euler('ZYX')[:, 0]
    yaw_true = Rotation.from_quat(truth.orientation).as_euler('ZYX')[:, 0]
    est_rot, true_rot = Rotation.from_quat(out.odometry.orientation), Rotation.from_quat(truth.orientation)
    att = (est_rot.inv() * true_rot).magnitude()
    rel = out.odometry.position - out.odometry.position[0]
    rel_true = truth.position - truth.position[0]
    wind_err = np.linalg.norm(out.wind.velocity - truth.wind_at_air_data, axis=1) if out.wind else None
    values, se = est.parameter_values(), est.standard_errors()
    se_cr = est.standard_errors(cramer_rao=True)
    se_col = est.standard_errors(coloured=True)
    names = [n for n in values if se[n] > 0]
    err = np.array([values[n] - truth.parameters[n] for n in names])
    idx = [i for i, n in enumerate(names) if n in ANGLES]
    err[idx] = wrap_angle(err[idx])
    return {
        'time': elapsed, 'iterations': len(est.solution.history), 'converged': est.converged,
        'residuals': est.residual_statistics(),
        'yaw_rms_deg': float(np.degrees(np.sqrt(np.mean(wrap_angle(yaw - yaw_true) ** 2)))),
        'attitude_rms_deg': float(np.degrees(np.sqrt(np.mean(att**2)))),
        'position_rms': np.sqrt(np.mean((out.odometry.position - truth.position) ** 2, axis=0)),
        'relative_position_max': float(np.abs(rel - rel_true).max()),
        'wind_rms': None if wind_err is None else float(np.sqrt(np.mean(wind_err**2))),
        'wind_max': float(np.linalg.norm(truth.wind_at_air_data, axis=1).max()),
        'names': names, 'err': err, 'se': np.array([se[n] for n in names]),
        'se_cr': np.array([se_cr[n] for n in names]),
        'se_col': np.array([se_col[n] for n in names]),
    }


def report(scenario: str, runs: list[dict]) -> None:
    print(f'\n== {scenario}: {len(runs)} seeds, {len(runs[0]["names"])} free parameters ==')
    t = np.array([r['time'] for r in runs])
    print(f'estimate time: median {np.median(t):.2f} s, iterations median '
          f'{np.median([r["iterations"] for r in runs]):.0f}, converged {sum(r["converged"] for r in runs)}'
          f'/{len(runs)}')
    labels = runs[0]['residuals'].keys()
    for label in labels:
        rms = np.array([r['residuals'][label]['rms'] for r in runs])
        sigma = runs[0]['residuals'][label]['sigma']
        print(f'  residual {label:14s} rms {np.mean(rms):.4g} (sigma {sigma:.4g}, '
              f'ratio {np.mean(rms) / sigma:.3f})')
    for key, unit in (('yaw_rms_deg', 'deg'), ('attitude_rms_deg', 'deg'), ('relative_position_max', 'm'),
                      ('wind_rms', 'm/s')):
        vals = [r[key] for r in runs if r[key] is not None]
        if vals:
            print(f'  {key:22s} median {np.median(vals):.3g} {unit}, worst {np.max(vals):.3g} {unit}')
    pos = np.array([r['position_rms'] for r in runs])
    print(f'  position rms error (E, N, U) median {np.round(np.median(pos, axis=0), 3)} m')
    print(f'  peak wind / swirl {runs[0]["wind_max"]:.2f} m/s')
    errs = np.array([r['err'] for r in runs])
    se = np.array([r['se'] for r in runs])
    se_cr = np.array([r['se_cr'] for r in runs])
    se_col = np.array([r['se_col'] for r in runs])
    # process_noise_coloured: the sandwich with M^-1 replaced by the coloured bound (core.estimator)
    se_pnc = np.sqrt(np.maximum(se**2 - se_cr**2 + se_col**2, 0.0))
    spread = np.sqrt(np.mean(errs**2, axis=0))
    print(f'  {"parameter":22s} {"spread/se":>10s} {"spread/cramer-rao":>18s} {"spread/coloured":>16s} '
          f'{"spread/pn+coloured":>19s}  {"max |err/se|":>12s}')

    def ratio(x, i):
        return spread[i] / x[:, i].mean() if x[:, i].mean() > 0 else float('nan')

    for i, name in enumerate(runs[0]['names']):
        print(f'  {name:22s} {ratio(se, i):10.2f} {ratio(se_cr, i):18.2f} {ratio(se_col, i):16.2f} '
              f'{ratio(se_pnc, i):19.2f}  {np.abs(errs[:, i] / se[:, i]).max():12.2f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=20)
    # multi_source: benchmarks/multi_source.py; long_flight: benchmarks/long_flight.py
    parser.add_argument('--scenario', choices=PAPER_CASES, action='append')
    args = parser.parse_args()
    for scenario in args.scenario or PAPER_CASES:
        report(scenario, [one_run(scenario, seed) for seed in range(args.seeds)])


if __name__ == '__main__':
    main()
