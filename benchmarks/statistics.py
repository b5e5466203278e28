#!/usr/bin/env python3
"""Robust weighting, estimated noise levels and coloured-residual standard errors, from simulated truth.

Prints, over several seeds (shipped configs):
  wake vortex without its hand-set zero-weight window, plain and robust (solver.robust tukey,
  robust_window 1 s, robust_scale sigma): the largest |estimate - windowed estimate| / windowed se over
  the 15 parameters, the swirl error and the iterations;
  GNSS + AHRS with 2 % position outliers of 20-50 m (1-s bursts), plain / huber / tukey: the largest
  |estimate - clean-flight estimate| / clean se, and the samples rejected;
  XV-5 with every sigma 3x too large and solver.noise estimated: estimated / simulated sigma and the
  standard errors against those of the right config.
The figures of docs/accuracy.md for these features come from this script:

    python benchmarks/statistics.py --seeds 8
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flight_state_estimator.core import estimate  # noqa: E402
from flight_state_estimator.params import load_settings  # noqa: E402
from flight_state_estimator.sim.flight import simulate  # noqa: E402
from flight_state_estimator.sim.truth import wake_wind_error  # noqa: E402

WAKE_ROBUST = {'air_data.zero_weight_windows': [], 'solver.robust': 'tukey', 'solver.robust_window': 1.0,
               'solver.robust_scale': 'sigma'}
OUTLIERS = {'outlier_fraction': 0.02, 'outlier_magnitude': (20.0, 50.0), 'outlier_burst': 10}


def run(flight, scenario: str, **overrides):
    t0 = time.perf_counter()
    est = estimate(flight.record, load_settings(scenario, overrides=overrides).estimator)
    return est, time.perf_counter() - t0


def largest_difference(est, ref) -> float:
    v, v0, se0 = est.parameter_values(), ref.parameter_values(), ref.standard_errors()
    return max(abs(v[n] - v0[n]) / se0[n] for n in v0 if se0[n] > 0)


def wake(seeds: int) -> None:
    print('\n== wake vortex without the hand-set window: largest |d| / se of the windowed estimate ==')
    rows = {'plain': [], 'robust': []}
    for seed in range(seeds):
        flight = simulate('wake_vortex', seed)
        ref, _ = run(flight, 'wake_vortex')
        for name, overrides in (('plain', {'air_data.zero_weight_windows': []}), ('robust', WAKE_ROBUST)):
            est, dt = run(flight, 'wake_vortex', **overrides)
            swirl = wake_wind_error(flight, est.outputs().wind) / wake_wind_error(flight, ref.outputs().wind)
            rows[name].append((largest_difference(est, ref), swirl, len(est.solution.history), dt))
    for name, r in rows.items():
        r = np.array(r)
        print(f'  {name:7s} |d|/se per seed {np.round(r[:, 0], 2).tolist()}; swirl error / windowed: '
              f'median {np.median(r[:, 1]):.3f}, worst {r[:, 1].max():.3f}; iterations median '
              f'{np.median(r[:, 2]):.0f}, time median {np.median(r[:, 3]):.2f} s')


def gnss(seeds: int) -> None:
    print('\n== GNSS + AHRS, 2 % outliers of 20-50 m in 1-s bursts: largest |d| / se of the clean one ==')
    rows = {'plain': [], 'huber': [], 'tukey': []}
    for seed in range(seeds):
        clean = simulate('gnss_ahrs', seed)
        dirty = simulate('gnss_ahrs', seed, **OUTLIERS)
        ref, _ = run(clean, 'gnss_ahrs')
        for name in rows:
            est, dt = run(dirty, 'gnss_ahrs', **({} if name == 'plain' else {'solver.robust': name}))
            stats = est.residual_statistics()
            rejected = sum(stats[f'pose.{a}'].get('rejected', 0) for a in 'xyz')
            rows[name].append((largest_difference(est, ref), rejected, len(est.solution.history), dt))
    for name, r in rows.items():
        r = np.array(r)
        print(f'  {name:6s} |d|/se per seed {np.round(r[:, 0], 2).tolist()}; position samples rejected '
              f'(x+y+z) {r[:, 1].astype(int).tolist()}; iterations median {np.median(r[:, 2]):.0f}, time '
              f'median {np.median(r[:, 3]):.2f} s')


def noise(seeds: int) -> None:
    print('\n== XV-5 with every sigma 3x too large, solver.noise estimated ==')
    wrong = {'pose.position_sigma': [1.8, 1.8, 1.8], 'pose.attitude_sigma': [0.0105, 0.0105, 0.0]}
    sigma_ratio, se_ratio, se_wrong = [], [], []
    for seed in range(seeds):
        flight = simulate('xv5_transition', seed)
        right, _ = run(flight, 'xv5_transition')
        bad, _ = run(flight, 'xv5_transition', **wrong)
        est, _ = run(flight, 'xv5_transition', **wrong, **{'solver.noise': 'estimated'})
        n = flight.truth.noise
        true = {'pose.x': n['pose_position_sigma_y'], 'pose.y': n['pose_position_sigma_x'],
                'pose.z': n['pose_position_sigma_z'], 'pose.roll': n['pose_attitude_sigma_x'],
                'pose.pitch': n['pose_attitude_sigma_y']}
        stats = est.residual_statistics()
        sigma_ratio.append([stats[k]['sigma_estimated'] / s for k, s in true.items()])
        se, se_b, se_e = right.standard_errors(), bad.standard_errors(), est.standard_errors()
        free = [k for k in se if se[k] > 0]
        se_ratio.append([se_e[k] / se[k] for k in free])
        se_wrong.append([se_b[k] / se[k] for k in free])
    sr, er, wr = np.array(sigma_ratio), np.array(se_ratio), np.array(se_wrong)
    print(f'  estimated / simulated sigma (x, y, z, roll, pitch): mean '
          f'{np.round(sr.mean(axis=0), 3).tolist()}, range {sr.min():.3f} - {sr.max():.3f}')
    print(f'  standard errors / those of the right config: wrong sigmas {wr.min():.2f} - {wr.max():.2f}, '
          f'estimated {er.min():.3f} - {er.max():.3f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=8)
    parser.add_argument('--case', choices=('wake', 'gnss', 'noise'), action='append')
    args = parser.parse_args()
    for case in args.case or ('wake', 'gnss', 'noise'):
        {'wake': wake, 'gnss': gnss, 'noise': noise}[case](args.seeds)


if __name__ == '__main__':
    main()
