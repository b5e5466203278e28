"""Write a report file: checks at the front door, figures rendered once, files replaced atomically.

``report.html`` writes the page (figures embedded) and the same figures as PNGs in ``report_files/``
(with the marker file ``.fse-report``); ``report.pdf`` writes a PDF; ``pdf=True`` with an HTML path
writes ``report.pdf`` beside it too. Every file is staged in an ``outputs.Transaction`` (hidden
temporaries next to the targets) and renamed into place only when all of them are complete, so a
failure while rendering (or Ctrl-C, SIGTERM) leaves no partial file and the old report untouched;
``stage_report`` puts them into the caller's transaction, so that ``pipeline.run`` commits bag and
report together. The path rules of ``outputs.check_plan`` apply: no report onto an input, and only
our own reports are replaced.

Standard library at import time: matplotlib, numpy and scipy are imported when a report is written.
"""

from __future__ import annotations

import datetime
import io
import logging
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .. import outputs as output_files
from ..errors import ConfigError, ReportError

if TYPE_CHECKING:  # importing the report package stays cheap: no numpy, no matplotlib
    from matplotlib.figure import Figure

    from ..core.records import FlightRecord, OutputSeries

__all__ = ['HTML_SUFFIXES', 'PDF_SUFFIX', 'check_target', 'figure_dir', 'report_targets', 'stage_report',
           'write_report']

HTML_SUFFIXES = ('.html', '.htm')
PDF_SUFFIX = '.pdf'
_DPI = 300  # print resolution (the PDF's figures are vector graphics)

_log = logging.getLogger('flight_state_estimator')


def figure_dir(path: str | os.PathLike[str]) -> Path:
    """Where the PNGs of an HTML report go: ``report.html`` -> ``report_files/``."""
    path = Path(path)
    return path.with_name(path.stem + '_files')


def report_targets(path: str | os.PathLike[str], *, pdf: bool = False) -> list[output_files.Target]:
    """Every output a report at ``path`` writes (HTML: page and PNG folder, + PDF with ``pdf``).

    Raises ConfigError for a path that ends in neither .html nor .pdf.
    """
    given = os.fspath(path)
    suffix = Path(given).suffix.lower()
    if suffix == PDF_SUFFIX:
        return [output_files.target(output_files.PDF, given)]
    if suffix not in HTML_SUFFIXES:  # a bad argument (exit code 2), like a bad 'report' key
        got = Path(given).suffix or 'no suffix'
        raise ConfigError(f'{given}: a report must end in .html or .pdf (got {got!r})')
    targets = [output_files.target(output_files.REPORT, given),
               output_files.target(output_files.FIGURES, figure_dir(given))]
    if pdf:
        targets.append(output_files.target(output_files.PDF, Path(given).with_suffix(PDF_SUFFIX)))
    return targets


def check_target(path: str | os.PathLike[str], *, overwrite: bool = False, pdf: bool = False,
                 inputs: Iterable[str | os.PathLike[str]] = ()) -> None:
    """Refuse, before any work, a report that cannot be written: suffix, parent folder, existing files
    (without overwrite, or not ours), a path on one of ``inputs`` (``outputs.check_plan``)."""
    output_files.check_plan(inputs, report_targets(path, pdf=pdf), overwrite=overwrite)


def write_report(
    path: str | os.PathLike[str],
    outputs: OutputSeries,
    record: FlightRecord | None = None,
    truth: Any = None,
    *,
    pdf: bool = False,
    overwrite: bool = False,
    sources: Mapping[str, str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    inputs: Iterable[str | os.PathLike[str]] = (),
) -> list[Path]:
    """Render the report of ``outputs`` (``core.records.OutputSeries``) and write it; returns the paths.

    record: the input ``FlightRecord`` (measured points and residuals; None = estimates only); truth:
    a ``sim.truth.Truth`` (true values) or None; sources: label -> text shown in the header (bags).
    progress(figures done, figures): called while the figures are drawn. ``inputs``: the bags it was
    made from, which it must not touch. Raises ReportError (or BagError for a path on an input).
    """
    targets = report_targets(path, pdf=pdf)
    output_files.check_plan(inputs, targets, overwrite=overwrite)
    with output_files.Claim(targets), output_files.Transaction(overwrite=overwrite) as tx:
        output_files.check_plan(inputs, targets, overwrite=overwrite)  # under the lock
        stage_report(tx, path, outputs, record, truth, pdf=pdf, sources=sources, progress=progress)
        written = tx.commit()
    _log.debug('wrote the report %s', ', '.join(t.given for t in written))
    return [Path(os.path.abspath(t.given)) for t in written]


def stage_report(tx: output_files.Transaction, path: str | os.PathLike[str], outputs: OutputSeries,
                 record: FlightRecord | None = None, truth: Any = None, *, pdf: bool = False,
                 sources: Mapping[str, str] | None = None,
                 progress: Callable[[int, int], None] | None = None) -> None:
    """Render the report and write its files into ``tx`` (committed by the caller, with the bag)."""
    targets = {t.kind: t for t in report_targets(path, pdf=pdf)}
    modules = _plotting()
    data = modules['data'].collect(outputs, record, truth)
    info = dict(sources or {})
    info['generated'] = datetime.datetime.now().astimezone().strftime('%Y-%m-%d %H:%M %Z')
    figures = modules['figures'].build(data, progress)
    try:
        if output_files.REPORT in targets:
            pngs = [(spec, _png(fig)) for spec, fig in figures]
            html_text = modules['html'].render_html(data, pngs, info)
            tx.stage(targets[output_files.REPORT]).write_text(html_text, encoding='utf-8')
            folder = tx.stage(targets[output_files.FIGURES])
            folder.mkdir()
            for spec, png in pngs:
                (folder / f'{spec.name}.png').write_bytes(png)
            (folder / output_files.FIGURES_MARKER).write_text('report figures by flight_state_estimator\n')
        if output_files.PDF in targets:
            modules['pdf'].write_pdf(tx.stage(targets[output_files.PDF]), data, figures, info)
    except OSError as err:
        raise ReportError(f'Writing {os.fspath(path)}: {" ".join(str(err).split())}') from err


def _plotting() -> dict[str, Any]:
    """The report's plotting modules; a one-line ReportError when matplotlib is not installed."""
    try:
        from . import data, figures, html, pdf  # here: importing report stays cheap (no matplotlib)
    except ImportError as err:
        raise ReportError(f'the report needs matplotlib ({err}); install it: pip install "matplotlib>=3.8,<4"'
                          ) from err
    return {'data': data, 'figures': figures, 'html': html, 'pdf': pdf}


def _png(fig: Figure) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format='png', dpi=_DPI, metadata={'Software': 'flight_state_estimator (matplotlib)'})
    return buffer.getvalue()
