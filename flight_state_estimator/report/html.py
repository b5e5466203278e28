"""The report as one self-contained HTML page: tables as HTML, figures embedded as base64 PNGs."""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from html import escape
from typing import TYPE_CHECKING, Any

from ..core.solver import status_of
from .data import ReportData

if TYPE_CHECKING:
    from .figures import FigureSpec  # imports matplotlib; the page needs only the specs' text

__all__ = ['FLAG_LEGEND', 'fit_lines', 'provenance_lines', 'render_html', 'topic_rows']

FLAG_LEGEND = (
    ('|corr| > 0.95', 'the estimate correlates beyond 0.95 with the parameters named: this flight cannot '
                      'separate them well (their standard errors say how well each is known)'),
    ('se > |value|', 'the standard error exceeds the value: not distinguished from zero'),
    ('prior-dominated', 'the data carried less information than the prior (Cramer-Rao bound above 1/sqrt(2) '
                        'of the prior sigma): the value is mostly the prior'),
)

_CSS = """
body { font-family: system-ui, -apple-system, 'Segoe UI', sans-serif; color: #1d1d1f; max-width: 62rem;
       margin: 1.5rem auto; padding: 0 1rem; line-height: 1.4; }
h1 { font-size: 1.5rem; margin-bottom: 0.2rem; } h2 { font-size: 1.15rem; margin-top: 2rem;
     border-bottom: 1px solid #ccc; }
.meta { color: #555; font-size: 0.85rem; }
table { border-collapse: collapse; font-size: 0.82rem; margin: 0.5rem 0; }
th, td { padding: 2px 9px; border-bottom: 1px solid #e3e3e3; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; } td.name, th.name, td.text { text-align: left; }
td.flags { text-align: left; color: #a33c00; white-space: normal; }
.note { background: #fff5d6; border-left: 4px solid #e0b000; padding: 0.4rem 0.7rem; margin: 0.5rem 0; }
.bad { color: #b00000; font-weight: 600; }
figure { margin: 1.2rem 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 0.85rem; color: #333; }
"""


def fit_lines(data: ReportData) -> list[tuple[str, str]]:
    """(label, value) pairs describing the fit, from the estimate's summary."""
    s = data.summary
    converged = bool(s.get('converged', False))
    quality = s.get('fit_quality') or {}
    pairs = [
        ('status', status_of(s)),
        ('converged', 'yes' if converged else 'NO'),
        ('fit quality', ('passed' if quality.get('passed') else f"FAILED: {quality.get('message', '')}")
         if quality else 'not assessed'),
        ('message', str(s.get('message', ''))),
        ('iterations', str(s.get('iterations', ''))),
        ('final cost', _num(s.get('cost'))),
        ('free parameters', str(s.get('free_parameters', ''))),
        ('IMU samples', str(s.get('imu_samples', ''))),
        ('duration', f"{_num(s.get('duration'))} s"),
        ('error bars', str(s.get('uncertainty', ''))),
        ('attitude model', str(s.get('attitude_model', ''))),
    ]
    priors = s.get('priors') or {}
    if priors:
        pairs.append(('priors', ', '.join(f'{n}: [{v:.4g}, {sd:.4g}]' for n, (v, sd) in priors.items())))
    return pairs


def provenance_lines(data: ReportData) -> list[tuple[str, str]]:
    """(label, value) pairs saying where the estimate came from (the summary's ``provenance``): package
    version, parameters files with SHA-256, input bag, every setting that differs from its default."""
    p = data.summary.get('provenance') or {}
    if not p:
        return [('provenance', 'not recorded in this output bag (written before provenance was kept)')]
    pairs = [('package', f"flight_state_estimator {p.get('package_version', '?')}")]
    files = p.get('config_files') or []
    pairs += [('config file', f"{f.get('path', '')} (sha256 {f.get('sha256') or 'unreadable'})")
              for f in files]
    if not files:
        pairs.append(('config file', 'none: defaults and parameters given one by one'))
    pairs.append(('input bag', str(p.get('input_bag', ''))))
    changed = p.get('non_default_settings') or {}
    pairs += [(f'setting {key}', str(value)) for key, value in changed.items()]
    return pairs


def topic_rows(data: ReportData) -> list[list[str]]:
    """[topic, type, messages read] of every input topic the estimate read."""
    p = data.summary.get('provenance') or {}
    return [[t.get('topic', ''), t.get('type', ''), str(t.get('messages', ''))]
            for t in p.get('input_topics', [])]


def _provenance(data: ReportData) -> str:
    rows = topic_rows(data)
    topics = _table(['input topic', 'type', 'messages read'], rows, ['name', 'text']) if rows else ''
    return _table(['', ''], provenance_lines(data), ['name', 'text']) + topics


def _num(value: Any) -> str:
    return f'{value:.6g}' if isinstance(value, (int, float)) else ''


def _table(head: Sequence[str], rows: Sequence[Sequence[str]], classes: Sequence[str] = ()) -> str:
    cls = list(classes) + [''] * (len(head) - len(classes))
    out = ['<table><thead><tr>' + ''.join(f'<th class="{c}">{escape(h)}</th>' for h, c in zip(head, cls))
           + '</tr></thead><tbody>']
    for row in rows:
        cells = ''.join(f'<td class="{c}">{escape(str(v))}</td>' for v, c in zip(row, cls))
        out.append(f'<tr>{cells}</tr>')
    out.append('</tbody></table>')
    return '\n'.join(out)


def _parameters(data: ReportData) -> str:
    show_truth = any(p.true_value for p in data.parameters)
    show_coloured = any(p.coloured for p in data.parameters)
    head = ['parameter', 'value', 'std error', 'Cramer-Rao', *(['coloured'] if show_coloured else []),
            'unit'] + (['true', 'error / se'] if show_truth else []) + ['flags']
    rows = []
    for p in data.parameters:
        row = [p.name, p.value, p.std_error, p.cramer_rao, *([p.coloured] if show_coloured else []), p.unit]
        row += [p.true_value, p.error_in_se] if show_truth else []
        rows.append(row + ['; '.join(p.flags)])
    classes = ['name'] + [''] * (len(head) - 2) + ['flags']
    legend = ''.join(f'<li><b>{escape(k)}</b>: {escape(v)}</li>' for k, v in FLAG_LEGEND)
    return (_table(head, rows, classes) + '<p class="meta">Angles in deg, rates in deg/s (bags and topics '
            'keep rad). std error: honest (includes the integrated IMU noise); Cramer-Rao: the paper\'s '
            'bound; coloured: that bound corrected for the residuals\' autocorrelation (Morelli-Klein). '
            f'Flags:</p><ul class="meta">{legend}</ul>')


def _residuals(data: ReportData) -> str:
    if not data.residual_table:
        return '<p>No fitted component.</p>'
    robust = any(r.get('down_weighted') is not None for r in data.residual_table)
    rows = [[r['component'], f"{r['rms']:.4g}", f"{r['mean']:+.3g}", f"{r['sigma']:.4g}",
             '' if math.isnan(r['ratio']) else f"{r['ratio']:.2f}", r['unit'], str(r['samples'])]
            + ([str(r.get('down_weighted', '')), str(r.get('rejected', ''))] if robust else [])
            for r in data.residual_table]
    head = ['component', 'rms', 'mean', 'sigma', 'rms / sigma', 'unit', 'weighted samples'] \
        + (['down-weighted', 'rejected'] if robust else [])
    return _table(head, rows, ['name'])


def _correlations(data: ReportData) -> str:
    pairs = sorted(data.summary.get('high_correlations', []) or [], key=lambda p: -abs(p[2]))
    if not pairs:
        return '<p>No pair of free parameters correlates beyond 0.95.</p>'
    return _table(['parameter', 'parameter', 'correlation'], [[a, b, f'{c:+.4f}'] for a, b, c in pairs],
                  ['name', 'text'])


def _figures(figures: Sequence[tuple[FigureSpec, bytes]], report: ReportData) -> str:
    out = []
    for i, (spec, png) in enumerate(figures, 1):
        data = base64.b64encode(png).decode('ascii')
        title, caption = escape(spec.title), escape(spec.caption_for(report))
        out.append(f'<figure id="{spec.name}"><img src="data:image/png;base64,{data}" alt="{title}" '
                   'style="width: 100%">'
                   f'<figcaption><b>Fig. {i}. {title}.</b> {caption}</figcaption></figure>')
    return '\n'.join(out)


def render_html(data: ReportData, figures: Sequence[tuple[FigureSpec, bytes]],
                sources: Mapping[str, str]) -> str:
    """The whole page; ``figures``: (FigureSpec, PNG bytes) in order; ``sources``: label -> text."""
    meta = ' &middot; '.join(f'{escape(k)}: <code>{escape(v)}</code>' for k, v in sources.items())
    fit = _table(['', ''], fit_lines(data), ['name', 'text'])
    notes = ''.join(f'<p class="note">{escape(n)}</p>' for n in data.notes)
    title = 'Flight-test report' + (f": {escape(sources['output bag'])}" if 'output bag' in sources else '')
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="generator" content="flight_state_estimator">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{title}</title><style>{_CSS}</style></head>
<body>
<h1>Flight-test report</h1>
<p class="meta">{meta}</p>
{notes}
<h2 id="fit">Fit</h2>
{fit}
<h2 id="parameters">Parameters</h2>
{_parameters(data)}
<h2 id="residual-table">Residuals</h2>
{_residuals(data)}
<h2 id="correlations">High correlations</h2>
{_correlations(data)}
<h2 id="provenance">Provenance</h2>
{_provenance(data)}
<h2 id="figures">Figures</h2>
{_figures(figures, data)}
</body></html>
"""
