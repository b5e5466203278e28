#!/usr/bin/env python3
"""Real autopilot logs, first try: what `fse estimate LOG -o OUT` gives with no config (issue 14).

For each log: the config generated from it (``autoconfig``), the estimate through the pipeline exactly
as `fse estimate` runs it, and per log the status (converged, iterations), the worst and the median
residual rms per sigma (the sigma the data or the generated config state, not the one the fit
estimates with ``solver.noise: estimated``: above 1 the data are noisier than stated), the attitude
difference to the autopilot's own EKF (rms of the rotation angle, and per roll, pitch, yaw), the
position difference where the EKF's is in the same map frame, and the run time. The EKF is a
reference, not truth: it saw the same sensors. The figures of docs/logs.md:

    python benchmarks/real_logs.py                      # the logs of ../shared/realdata and test/data
    python benchmarks/real_logs.py more.ulg other.bin   # and any others
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flight_state_estimator import autoconfig, pipeline  # noqa: E402
from flight_state_estimator import params as config  # noqa: E402
from flight_state_estimator.errors import FseError  # noqa: E402

LOGS = [ROOT / '..' / 'shared' / 'realdata' / 'gps_interference.ulg',
        ROOT / '..' / 'shared' / 'realdata' / 'sample_px4_events.ulg',
        ROOT / 'test' / 'data' / 'ekf_failure_first_40s.ulg',
        ROOT / 'test' / 'data' / 'log171_first_1300000_bytes.bin']


def measure(path: Path, sets: list[str]) -> dict:
    t0 = time.perf_counter()
    generated = autoconfig.for_input(path)
    base = ('generated', generated.values())
    settings = config.load_settings(None, sets, {'input_bag': str(path)}, base=base)
    try:
        result = pipeline.run(settings)
    except FseError as err:
        return {'log': path.name, 'status': f'error (exit {err.exit_code}): {err}',
                'seconds': time.perf_counter() - t0}
    except Exception as err:  # noqa: BLE001 - a bug, but the other logs still get measured
        crash = f'CRASH {type(err).__name__}: {err}'
        return {'log': path.name, 'status': crash, 'seconds': time.perf_counter() - t0}
    summary = result.outputs.summary
    ratios = {}
    for label, r in summary.get('residuals', {}).items():
        sigma = r.get('sigma')  # the data's own (configured or reported) sigma, not the one estimated
        if sigma:
            ratios[label] = r['rms'] / sigma
    ref = next(iter(summary.get('references', {}).values()), {})
    status = summary.get('status') or ('diverged' if result.diverged else 'converged' if result.converged
                                       else 'not converged')
    worst = max(ratios, key=ratios.get) if ratios else ''
    return {'log': path.name, 'status': f'{status} ({summary.get("iterations")} it.)',
            'median_rms_sigma': float(np.median(list(ratios.values()))) if ratios else float('nan'),
            'worst': f'{worst} {ratios.get(worst, float("nan")):.2f}',
            'attitude': ref.get('attitude_rms_deg', float('nan')),
            'rpy': tuple(ref.get(f'{a}_rms_deg', float('nan')) for a in ('roll', 'pitch', 'yaw')),
            'position': ref.get('position_rms_m', float('nan')), 'seconds': time.perf_counter() - t0}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('logs', nargs='*', type=Path, help='more logs (default: the repository\'s)')
    parser.add_argument('--set', action='append', default=[], dest='sets', metavar='KEY=VALUE')
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)
    rows = [measure(p, args.sets) for p in LOGS + args.logs if p.exists()]
    print('| log | status | residual rms / sigma: median, worst | attitude vs EKF deg rms (roll, pitch, yaw) '
          '| position vs EKF m rms | time s |')
    print('|---|---|---|---|---|---|')
    for r in rows:
        if 'attitude' not in r:
            print(f'| {r["log"]} | {r["status"]} | - | - | - | {r["seconds"]:.1f} |')
            continue
        rpy = ', '.join(f'{x:.2f}' for x in r['rpy'])
        fit = f'{r["median_rms_sigma"]:.2f}, {r["worst"]}'
        print(f'| {r["log"]} | {r["status"]} | {fit} | {r["attitude"]:.2f} ({rpy}) | {r["position"]:.3g} | '
              f'{r["seconds"]:.1f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
