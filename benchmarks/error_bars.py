#!/usr/bin/env python3
"""Monte Carlo check of the error bars: for each free parameter, the spread of its error over many
simulated seeds against the mean standard error the estimator reported.

    python benchmarks/error_bars.py --seeds 50                       # XV-5 and GNSS + AHRS
    python benchmarks/error_bars.py --seeds 50 --scenarios wake_vortex

Each seed is a new simulated flight (sensor noise, biases, gusts) estimated with the scenario's shipped
config. "spread / se" is the rms of (estimate - truth) over the seeds divided by the mean reported
standard error: 1 means honest error bars, the design allows 0.67 - 1.5 (issue 7). The 95% band of the
ratio from sampling alone is about 1 +- 1.96 / sqrt(2 N) (N seeds): +-0.2 with 50 seeds. The docs'
(docs/accuracy.md) error-bar table comes from this script; test/accuracy/test_error_bars.py runs the
same function on fewer seeds in CI.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_SCENARIOS = ('xv5_transition', 'gnss_ahrs')
BIASES = ('accel_bias', 'gyro_bias', 'pose_', 'air_data_bias')


def monte_carlo(scenario: str, seeds: range, uncertainty: str | None = None) -> dict:
    """Per free parameter: rms error, mean reported se and mean Cramer-Rao bound over ``seeds``."""
    from flight_state_estimator.core import estimate
    from flight_state_estimator.core.results import truth_error
    from flight_state_estimator.params import load_settings
    from flight_state_estimator.sim.flight import simulate

    overrides = {} if uncertainty is None else {'solver.uncertainty': uncertainty}
    options = load_settings(scenario, overrides=overrides).estimator
    errors, ses, crs, converged, seconds = [], [], [], 0, []
    names: list[str] = []
    for seed in seeds:
        flight = simulate(scenario, seed)
        started = time.perf_counter()
        est = estimate(flight.record, options)
        seconds.append(time.perf_counter() - started)
        converged += bool(est.converged)
        rows = [r for r in est.parameter_rows() if r.std_error > 0]
        names = [r.name for r in rows]
        errors.append([truth_error(r, flight.truth.parameters[r.name]) for r in rows])
        ses.append([r.std_error for r in rows])
        crs.append([r.std_error_cramer_rao for r in rows])
    errors, ses, crs = np.array(errors), np.array(ses), np.array(crs)
    rms = np.sqrt(np.mean(errors**2, axis=0))
    return {'names': names, 'rms': rms, 'se': ses.mean(axis=0), 'cramer_rao': crs.mean(axis=0),
            'ratio': rms / ses.mean(axis=0), 'ratio_cramer_rao': rms / crs.mean(axis=0),
            'worst': np.max(np.abs(errors) / ses, axis=0), 'converged': converged, 'seeds': len(seeds),
            'median_seconds': float(np.median(seconds))}


def is_bias(name: str) -> bool:
    return name.startswith(BIASES)


def table(scenario: str, result: dict) -> str:
    """A markdown table: parameter, spread / se, spread / Cramer-Rao, worst |error| / se."""
    lines = [f'### {scenario}: {result["seeds"]} seeds, {result["converged"]} converged, '
             f'median estimate {result["median_seconds"]:.2f} s', '',
             '| parameter | spread / se | spread / Cramer-Rao | worst error / se |',
             '| --- | --- | --- | --- |']
    for i, name in enumerate(result['names']):
        lines.append(f'| `{name}` | {result["ratio"][i]:.2f} | {result["ratio_cramer_rao"][i]:.2f} | '
                     f'{result["worst"][i]:.1f} |')
    biases = [r for n, r in zip(result['names'], result['ratio']) if is_bias(n)]
    others = [r for n, r in zip(result['names'], result['ratio']) if not is_bias(n)]
    lines += ['', f'biases: {min(biases):.2f} - {max(biases):.2f}; initial conditions: {min(others):.2f} - '
                  f'{max(others):.2f}; sampling band (95%) +-{1.96 / math.sqrt(2 * result["seeds"]):.2f}']
    return '\n'.join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seeds', type=int, default=50)
    parser.add_argument('--scenarios', nargs='+', default=list(DEFAULT_SCENARIOS))
    args = parser.parse_args()
    for scenario in args.scenarios:
        started = time.perf_counter()
        result = monte_carlo(scenario, range(args.seeds))
        print(table(scenario, result))
        print(f'({time.perf_counter() - started:.0f} s)\n', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
