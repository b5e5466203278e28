"""What `fse estimate` and `fse demo` print at the end: the fit as JSON, the closing line, the exit code."""

from __future__ import annotations

import sys

from ..errors import one_line

TYPE_CHECKING = False  # not typing.TYPE_CHECKING: importing typing costs `fse --help` 3 ms
if TYPE_CHECKING:
    from ..pipeline import RunResult

__all__ = ['fit_json', 'status_line']


def fit_json(result: RunResult, truth: dict[str, float] | None, input_bag: str) -> str:
    """The fit as JSON: ``core.results.fit_summary`` plus the files read and written."""
    import json

    from ..core.results import fit_summary

    data: dict[str, object] = {'input_bag': input_bag, 'output_bag': result.output_bag or None,
                               'report': list(result.report)}
    data.update(fit_summary(result.outputs.parameters, result.outputs.summary, truth))
    data.update(status=result.status, converged=bool(result.converged), message=str(result.message))
    return json.dumps(data, indent=2, allow_nan=False)


def status_line(result: RunResult, to_log: bool = False) -> int:
    """The closing line (stdout, or the log when stdout carries JSON); the exit code."""
    import logging

    summary = getattr(result.outputs, 'summary', {}) or {}
    where = f'; wrote {result.output_bag}' if result.output_bag else '; no output bag (give -o OUT)'
    where += ''.join(f', {path}' for path in getattr(result, 'report', []))
    if getattr(result, 'diverged', False):
        text = f'{result.message}{where} (the last good estimate, flagged diverged)'
        print(one_line(text, 'fse: error: '), file=sys.stderr)
        return result.exit_code
    if result.converged:
        iterations = summary.get('iterations')
        tail = f' after {iterations} iterations' if iterations is not None else ''
        if to_log:
            logging.getLogger('flight_state_estimator').info('converged%s%s', tail, where)
        else:
            print(f'converged{tail}{where}')
        return 0
    if result.status == 'poor_fit':
        # the gate's causes and remedies in full (not cut at 300 characters as an error line is)
        print(one_line(f'flagged poor_fit{where}: its error bars do not hold', 'fse: warning: '),
              file=sys.stderr)
        print('fse: warning: ' + ' '.join(str(result.message).split()), file=sys.stderr)
    else:
        print(one_line(f'not converged: {result.message}{where}', 'fse: warning: '), file=sys.stderr)
    fix = (summary.get('fit_quality') or {}).get('fix')
    if fix:
        from ..params import set_arguments

        print(f'fse: warning: the first remedy as settings (add them, or put them in the parameters file): '
              f'{set_arguments(fix)}', file=sys.stderr)
    return result.exit_code
