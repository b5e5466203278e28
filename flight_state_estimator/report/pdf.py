"""The report as a PDF (matplotlib's PdfPages): the tables as monospaced text, then a page per figure."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.figure import Figure

from .data import ReportData
from .figures import FigureSpec
from .html import FLAG_LEGEND, fit_lines, provenance_lines, topic_rows

__all__ = ['text_lines', 'write_pdf']

_PAGE = (8.27, 11.69)  # in, A4 portrait
_LINES_PER_PAGE = 92
_COLUMNS = 118
_FLAG_CODES = {'|corr|': 'C', 'se > |value|': 'W', 'prior-dominated': 'P'}


def _columns(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A text table: first column left-aligned, the others right-aligned, a rule under the head."""
    table = [list(map(str, head)), *[list(map(str, r)) for r in rows]]
    widths = [max(len(r[i]) for r in table) for i in range(len(head))]

    def line(cells: Sequence[str]) -> str:
        return '  '.join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))

    lines = [line(r) for r in table]
    lines.insert(1, '  '.join('-' * w for w in widths))
    return ['  ' + text.rstrip() for text in lines]


def _flag_codes(flags: Sequence[str]) -> str:
    return ''.join(code for flag in flags for prefix, code in _FLAG_CODES.items() if flag.startswith(prefix))


def _wrap(text: str) -> list[str]:
    return textwrap.wrap(text, _COLUMNS, subsequent_indent='    ')


def _parameter_lines(data: ReportData) -> list[str]:
    truth = any(p.true_value for p in data.parameters)
    coloured = any(p.coloured for p in data.parameters)
    head = ['parameter', 'value', 'std error', 'cramer-rao', *(['coloured'] if coloured else []), 'unit'] \
        + (['true', 'err/se'] if truth else [])
    rows = []
    for p in data.parameters:
        extra = [p.true_value, p.error_in_se] if truth else []
        rows.append([p.name, p.value, p.std_error, p.cramer_rao, *([p.coloured] if coloured else []), p.unit,
                     *extra, _flag_codes(p.flags)])
    legend = [f'{code} = {text}' for (_, text), code in zip(FLAG_LEGEND, _FLAG_CODES.values())]
    return (['PARAMETERS (angles in deg, rates in deg/s)'] + _columns(head + ['flags'], rows) + ['']
            + [wrapped for item in legend for wrapped in _wrap(item)])


def _residual_lines(data: ReportData) -> list[str]:
    robust = any(r.get('down_weighted') is not None for r in data.residual_table)
    rows = [[r['component'], f"{r['rms']:.4g}", f"{r['mean']:+.3g}", f"{r['sigma']:.4g}",
             '' if math.isnan(r['ratio']) else f"{r['ratio']:.2f}", r['unit'], str(r['samples'])]
            + ([str(r.get('down_weighted', '')), str(r.get('rejected', ''))] if robust else [])
            for r in data.residual_table]
    head = ['component', 'rms', 'mean', 'sigma', 'rms/sigma', 'unit', 'samples'] \
        + (['down-weighted', 'rejected'] if robust else [])
    return ['RESIDUALS'] + (_columns(head, rows) if rows else ['  no fitted component'])


def text_lines(data: ReportData, sources: Mapping[str, str]) -> list[str]:
    """The report's tables as lines of text (the first pages of the PDF)."""
    out = ['FLIGHT-TEST REPORT', ''] + [f'{k}: {v}' for k, v in sources.items()]
    for note in data.notes:
        out += [''] + _wrap('NOTE: ' + note)
    out += ['', 'FIT'] + [f'  {k:<16} {v}' for k, v in fit_lines(data)]
    out += [''] + _parameter_lines(data) + [''] + _residual_lines(data)
    pairs = sorted(data.summary.get('high_correlations', []) or [], key=lambda p: -abs(p[2]))
    correlations = [f'  {a} ~ {b}: {c:+.4f}' for a, b, c in pairs] or ['  none']
    out += ['', 'HIGH CORRELATIONS (> 0.95)'] + correlations
    out += ['', 'PROVENANCE'] + [line for k, v in provenance_lines(data) for line in _wrap(f'  {k}: {v}')]
    rows = topic_rows(data)
    return out + ([''] + _columns(['input topic', 'type', 'messages read'], rows) if rows else [])


def _text_page(lines: Sequence[str]) -> Figure:
    fig = Figure(figsize=_PAGE)
    FigureCanvasAgg(fig)
    fig.text(0.06, 0.965, '\n'.join(lines), family='monospace', fontsize=6.8, va='top', ha='left')
    return fig


def write_pdf(path: Path, data: ReportData, figures: Sequence[tuple[FigureSpec, Figure]],
              sources: Mapping[str, str]) -> int:
    """Write the PDF to ``path`` (the caller renames it into place); returns the number of pages."""
    lines = text_lines(data, sources)
    pages = 0
    with PdfPages(path, metadata={'Title': 'Flight-test report', 'Creator': 'flight_state_estimator'}) as pdf:
        for start in range(0, len(lines), _LINES_PER_PAGE):
            pdf.savefig(_text_page(lines[start:start + _LINES_PER_PAGE]))
            pages += 1
        for i, (spec, fig) in enumerate(figures, 1):
            _title(fig, f'Fig. {i}. {spec.title}')
            pdf.savefig(fig)
            pages += 1
    return pages


def _title(fig: Figure, title: str, room: float = 0.4) -> None:
    """A page title above the figure: the figure grows by ``room`` in, its axes keep their size."""
    height = fig.get_figheight()
    top, bottom = fig.subplotpars.top * height, fig.subplotpars.bottom * height
    fig.set_figheight(height + room)
    fig.subplots_adjust(top=top / (height + room), bottom=bottom / (height + room))
    fig.suptitle(title, y=1.0 - 0.12 / (height + room), va='top', fontsize=10, fontweight='bold')
