"""The flight-test report end to end (simulate -> estimate -> report) for the paper's two cases, and the
command line around it: --json, --quiet, the progress bar on a terminal and plain lines otherwise.

`fse` runs in this process (``cli.main``) with stdout and stderr captured, so matplotlib and the
estimator are imported once for the module.
"""

from __future__ import annotations

import base64
import io
import json
import logging
import re
import struct
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from flight_state_estimator import bagio, cli
from flight_state_estimator.report import data as report_data
from flight_state_estimator.report import figures, writer
from flight_state_estimator.sim import flight as simulate
from flight_state_estimator.sim.truth import load_truth

FIGURES = ['positions', 'attitude', 'velocities', 'residuals', 'wind', 'track', 'biases', 'convergence']
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


class _Stream(io.StringIO):
    def __init__(self, tty: bool) -> None:
        super().__init__()
        self._tty = tty

    def isatty(self) -> bool:
        return self._tty


def run_cli(*argv: object, tty: bool = False) -> SimpleNamespace:
    """`fse ARGV` in this process; stderr says it is a terminal when ``tty``. Logger state restored."""
    log = logging.getLogger('flight_state_estimator')
    saved = (log.handlers[:], log.level, log.propagate)
    out, err = io.StringIO(), _Stream(tty)
    try:
        with redirect_stdout(out), redirect_stderr(err):
            code = cli.main([str(a) for a in argv])
    finally:
        log.handlers[:], log.level, log.propagate = saved
    return SimpleNamespace(code=code, out=out.getvalue(), err=err.getvalue())


def png_size(data: bytes) -> tuple[int, int]:
    """(width, height) from the IHDR chunk of a PNG."""
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b'IHDR'
    return struct.unpack('>II', data[16:24])


def pdf_pages(path: Path) -> int:
    data = path.read_bytes()
    assert data.startswith(b'%PDF-') and data.rstrip().endswith(b'%%EOF')
    return len(re.findall(rb'/Type\s*/Page\b', data))


def section(html: str, anchor: str) -> str:
    start = html.index(f'<h2 id="{anchor}">')
    return html[start:html.index('<h2', start + 4)]


@pytest.fixture(scope='module')
def xv5(xv5_bag, tmp_path_factory):
    """XV-5: `fse estimate --report report.html --pdf --json` in one go."""
    folder = tmp_path_factory.mktemp('xv5_report')
    run = run_cli('estimate', xv5_bag, '-o', folder / 'out', '-c', 'xv5_transition',
                  '--report', folder / 'report.html', '--pdf', '--json')
    assert run.code == 0, run.err
    return SimpleNamespace(folder=folder, bag=xv5_bag, run=run)


@pytest.fixture(scope='module')
def wake(tmp_path_factory):
    """Wake vortex: `fse estimate -q`, then `fse report OUT --input IN -o report.html --pdf`."""
    folder = tmp_path_factory.mktemp('wake_report')
    bag = folder / 'in'
    simulate.write_simulation(bag, simulate.simulate('wake_vortex', 0))
    estimate = run_cli('estimate', bag, '-o', folder / 'out', '-c', 'wake_vortex', '-q')
    assert estimate.code == 0, estimate.err
    run = run_cli('report', folder / 'out', '--input', bag, '-o', folder / 'report.html', '--pdf')
    assert run.code == 0, run.err
    return SimpleNamespace(folder=folder, bag=bag, run=run, estimate=estimate)


@pytest.fixture(params=['xv5', 'wake'])
def case(request):
    return request.getfixturevalue(request.param)


# ------------------------------------------------------------------------------------------ the report


def png_dpi(data: bytes) -> float:
    """Dots per inch from the pHYs chunk of a PNG (pixels per metre)."""
    at = data.index(b'pHYs')
    per_metre, _, unit = struct.unpack('>IIB', data[at + 4:at + 13])
    assert unit == 1
    return per_metre * 0.0254


def test_every_figure_is_a_png_at_print_resolution(case):
    folder = case.folder / 'report_files'
    assert sorted(p.name for p in folder.iterdir()) == sorted([*(f'{name}.png' for name in FIGURES),
                                                               '.fse-report'])  # + the marker: ours
    for name in FIGURES:
        data = (folder / f'{name}.png').read_bytes()
        width, height = png_size(data)
        assert width == 2400 and 720 <= height <= 3700, (name, width, height)  # 8 in wide at 300 dpi
        assert png_dpi(data) == pytest.approx(300, abs=0.1)
        assert 20_000 < len(data) < 2_000_000, (name, len(data))


def test_the_html_embeds_every_figure_and_nothing_else(case):
    html = (case.folder / 'report.html').read_text()
    uris = re.findall(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', html)
    embedded = [base64.b64decode(b) for b in uris]
    files = [(case.folder / 'report_files' / f'{name}.png').read_bytes() for name in FIGURES]
    assert embedded == files  # the same images, in report order
    assert not re.search(r'(src|href)="(?!data:)', html)  # self-contained: no other file, no URL
    assert [m for m in re.findall(r'<figure id="(\w+)"', html)] == FIGURES


def test_the_parameter_table_holds_every_parameter(case):
    html = (case.folder / 'report.html').read_text()
    table = section(html, 'parameters')
    names = re.findall(r'<tr><td class="name">(\w+)</td>', table)
    written = bagio.read_output(case.folder / 'out')
    assert names == [r.name for r in written.parameters]
    assert '<th class="">true</th>' in table  # a simulated flight: true values beside
    residuals = section(html, 'residual-table')
    summary = written.summary
    assert re.findall(r'<tr><td class="name">([\w.]+)</td>', residuals) == sorted(
        summary['residuals'], key=[k for spec in (report_data.POSITIONS, report_data.ATTITUDE,
                                                  report_data.VELOCITIES) for k, *_ in spec].index)


def test_residuals_recomputed_from_the_bags_are_the_estimates_own(case):
    written = bagio.read_output(case.folder / 'out')
    record = bagio.read_flight(case.bag, need_pose=False, need_air_data=False)
    data = report_data.collect(written, record)
    stats = written.summary['residuals']
    assert sorted(r.key for r in data.residuals) == sorted(stats)
    for r in data.residuals:
        fitted = r.value[r.weighted]
        assert fitted.size == stats[r.key]['samples'] and r.sigma == stats[r.key]['sigma']
        assert np.sqrt(np.mean(fitted ** 2)) == pytest.approx(stats[r.key]['rms'], rel=1e-6), r.key
        assert np.mean(fitted) == pytest.approx(stats[r.key]['mean'], abs=1e-6 * stats[r.key]['rms']), r.key


def test_flags_name_high_correlation_and_a_prior_dominated_parameter(xv5, wake):
    def flags(case: SimpleNamespace) -> dict[str, str]:
        table = section((case.folder / 'report.html').read_text(), 'parameters')
        row = r'<tr><td class="name">(\w+)</td>.*?<td class="flags">([^<]*)</td></tr>'
        return dict(re.findall(row, table))

    xv5_flags, wake_flags = flags(xv5), flags(wake)
    assert 'pose_pitch_bias' in xv5_flags['accel_bias_x'] and '|corr| &gt; 0.95' in xv5_flags['accel_bias_x']
    assert xv5_flags['x0'] == xv5_flags['z0'] == ''
    # the wake's yaw bias and yaw0 are one unknown: the prior (1 deg) decides it
    assert 'prior-dominated' in wake_flags['pose_yaw_bias'] and wake_flags['x0'] == ''


def test_the_pdf_has_its_table_pages_and_a_page_per_figure(case):
    from flight_state_estimator.report import pdf

    written = bagio.read_output(case.folder / 'out')
    record = bagio.read_flight(case.bag, need_pose=False, need_air_data=False)  # as the report had it
    lines = pdf.text_lines(report_data.collect(written, record), {'output bag': '', 'input bag': '',
                                                                  'generated': ''})
    tables = -(-len(lines) // pdf._LINES_PER_PAGE)
    assert 1 <= tables <= 2 and 'PROVENANCE' in lines  # the provenance can take a second page
    assert pdf_pages(case.folder / 'report.pdf') == tables + len(FIGURES)


def test_wake_report_shows_the_zero_weight_window_and_relative_positions(wake):
    html = (wake.folder / 'report.html').read_text()
    assert 'positions are relative to the initial guess' in html
    assert 'No input bag given' not in html
    assert wake.run.out.startswith('wrote ') and str(wake.folder / 'report.pdf') in wake.run.out


def test_without_the_input_bag_the_report_says_it_shows_estimates_only(wake):
    run = run_cli('report', wake.folder / 'out', '-o', wake.folder / 'estimates.html')
    assert run.code == 0, run.err
    html = (wake.folder / 'estimates.html').read_text()
    assert 'No input bag given (--input): the figures show the estimates only' in html
    shown = re.findall(r'<figure id="(\w+)"', html)
    assert 'residuals' not in shown and {'positions', 'attitude', 'wind', 'track'} <= set(shown)
    assert not (wake.folder / 'estimates.pdf').exists()


def test_an_existing_report_is_kept_without_overwrite_and_bad_paths_are_one_line(wake, tmp_path):
    page = wake.folder / 'report.html'
    before = page.stat().st_mtime_ns
    run = run_cli('report', wake.folder / 'out', '-o', page)
    assert run.code == 4 and run.err.count('\n') == 1
    assert run.err.startswith(f'fse: error: {page}') and 'exists already' in run.err
    assert '--overwrite' in run.err
    assert page.stat().st_mtime_ns == before
    run = run_cli('report', wake.folder / 'out', '-o', tmp_path / 'report.txt')
    assert (run.code, run.err) == (2, f'fse: error: {tmp_path / "report.txt"}: a report must end in .html or '
                                      ".pdf (got '.txt')\n")
    run = run_cli('report', tmp_path / 'nope', '-o', tmp_path / 'r.html')
    assert run.code == 4 and run.err.startswith(f'fse: error: Reading {tmp_path / "nope"}: no such file')
    run = run_cli('estimate', wake.bag, '-c', 'wake_vortex', '--report', page)  # refused before estimating
    assert run.code == 4 and 'exists already' in run.err and 'iteration' not in run.err
    assert not list(tmp_path.iterdir())


def test_a_failure_while_writing_leaves_no_partial_file(wake, tmp_path, monkeypatch):
    outputs = bagio.read_output(wake.folder / 'out')
    few = figures.FIGURES[-1:]  # one small figure keeps this quick
    monkeypatch.setattr(figures, 'FIGURES', few)

    def broken_pdf(*args, **kwargs):
        raise OSError(28, 'No space left on device')

    from flight_state_estimator.report import pdf

    monkeypatch.setattr(pdf, 'write_pdf', broken_pdf)
    from flight_state_estimator.errors import ReportError

    with pytest.raises(ReportError, match=r'report\.html: \[Errno 28\] No space left on device'):
        writer.write_report(tmp_path / 'report.html', outputs, pdf=True)
    assert list(tmp_path.iterdir()) == []  # neither the page, nor the PNGs, nor a staging folder


def test_every_estimated_time_history_has_its_one_sigma_band(xv5):
    """The bands are the square roots of the output bag's own covariances (attitude: through the
    Euler Jacobian), drawn on every axis of the positions, attitude, velocities and wind figures."""
    from flight_state_estimator.core.frames import ros_rpy_covariance

    written = bagio.read_output(xv5.folder / 'out')
    data = report_data.collect(written)
    o = written.odometry
    sd = lambda cov: np.sqrt(np.diagonal(cov, axis1=1, axis2=2))  # noqa: E731
    np.testing.assert_array_equal(np.column_stack([c.sigma for c in data.positions]),
                                  sd(o.pose_covariance[:, :3, :3]))
    np.testing.assert_array_equal(np.column_stack([c.sigma for c in data.velocities]),
                                  sd(o.twist_covariance[:, :3, :3]))
    rpy = np.column_stack([c.estimate for c in data.attitude])
    np.testing.assert_allclose(np.column_stack([c.sigma for c in data.attitude]),
                               sd(ros_rpy_covariance(rpy, o.pose_covariance[:, 3:6, 3:6])), rtol=1e-12)
    assert data.attitude[2].sigma.max() > 1.5 * data.attitude[0].sigma.max()  # unmeasured yaw: wider
    np.testing.assert_array_equal(data.wind_sigma, sd(written.wind.covariance))
    built = dict((spec.name, fig) for spec, fig in figures.build(data))
    for name in ('positions', 'attitude', 'velocities', 'wind'):
        for ax in built[name].axes[:3]:
            bands = [c for c in ax.collections if c.get_label() == '+/- 1 sigma']
            assert len(bands) == 1, name


def captions(case: SimpleNamespace) -> dict[str, str]:
    html = (case.folder / 'report.html').read_text()
    return dict(re.findall(r'<figure id="(\w+)">.*?</b> ([^<]*)</figcaption>', html))


def test_captions_say_what_this_flight_had(xv5, wake):
    x, w = captions(xv5), captions(wake)
    assert 'roll and pitch measured by /pose' in x['attitude'] and 'yaw never measured' in x['attitude']
    assert 'Shaded' not in x['velocities'] and 'wake' not in ' '.join(x.values())  # XV-5: no window
    assert 'Shaded: zero-weight windows' in w['velocities'] and 'Shaded: zero-weight windows' in w['wind']
    assert 'x = true value of the simulated flight' in x['biases']
    assert 'x (east), y (north) and z (up) measured by /pose' in x['positions']
    assert 'none was measured by /pose' in w['positions']
    assert 'relative to the initial guess' in w['positions']


def test_time_axes_give_the_bag_time_and_utc_of_the_start(xv5):
    written = bagio.read_output(xv5.folder / 'out')
    data = report_data.collect(written)
    assert data.t0 == 1_700_000_004.0  # the simulated flights' clock
    built = dict((spec.name, fig) for spec, fig in figures.build(data))
    label = built['positions'].axes[2].get_xlabel()
    assert 'bag time 1700000004.000 s = 2023-11-14 22:13:24.000 UTC' in label
    first = built['positions'].axes[0]
    top = [ax for ax in first.child_axes if ax.get_xlabel() == 'UTC']  # the UTC clock along the top
    assert len(top) == 1 and figures.utc_text(100.0) == ''  # stamps that are no clock time: no UTC
    clock = top[0].xaxis.get_major_formatter()
    assert (clock(0.0, 0), clock(61.5, 1)) == ('22:13:24', '22:14:25')  # s from the start -> UTC


def test_provenance_names_version_config_digest_settings_and_input_topics(xv5, wake):
    import hashlib

    from flight_state_estimator import __version__
    from flight_state_estimator import params as config

    shipped = config.resolve_config('xv5_transition')
    for case in (xv5, wake):  # written by `fse estimate --report`, and by `fse report` from the bag
        table = section((case.folder / 'report.html').read_text(), 'provenance')
        assert f'flight_state_estimator {__version__}' in table
        written = bagio.read_output(case.folder / 'out')
        p = written.summary['provenance']
        record = bagio.read_flight(case.bag, need_pose=False, need_air_data=False)
        assert {t['topic']: t['messages'] for t in p['input_topics']} == {
            '/imu': len(record.imu.t), '/pose': len(record.pose.t), '/air_data': len(record.air_data.t)}
        for t in p['input_topics']:
            assert f'<td class="name">{t["topic"]}</td><td class="text">{t["type"]}</td><td class="">' \
                   f'{t["messages"]}</td>' in table
    table = section((xv5.folder / 'report.html').read_text(), 'provenance')
    assert f'{shipped} (sha256 {hashlib.sha256(shipped.read_bytes()).hexdigest()})' in table
    assert 'setting pose.position_sigma</td><td class="text">[0.6, 0.6, 0.6]' in table


# ------------------------------------------------------------------------------------------ the command line


def test_json_is_the_output_bags_parameters_and_fit(xv5):
    data = json.loads(xv5.run.out)
    written = bagio.read_output(xv5.folder / 'out')
    keys = ('name', 'value', 'std_error', 'std_error_cramer_rao', 'std_error_coloured', 'unit', 'free')
    assert [tuple(p[k] for k in keys) for p in data['parameters']] == [
        tuple(getattr(r, k) for k in keys) for r in written.parameters]
    truth = load_truth(xv5.bag).parameters
    assert all(p['true_value'] == truth[p['name']] for p in data['parameters'])
    s = written.summary
    assert (data['converged'], data['iterations'], data['cost']) == (True, s['iterations'], s['cost'])
    assert data['residuals'] == s['residuals'] and data['message'] == s['message']
    pairs = {(a, b) for a, b, _ in s['high_correlations']}
    assert {(c['a'], c['b']) for c in data['high_correlations']} == pairs
    assert data['output_bag'] == str(xv5.folder / 'out')
    assert data['report'] == [str(xv5.folder / n) for n in ('report.html', 'report_files', 'report.pdf')]
    assert 'fse: converged after' in xv5.run.err  # the closing line goes to stderr: stdout is JSON only


def test_quiet_prints_no_info_line(wake):
    err = wake.estimate.err.splitlines()
    assert err and all(line.startswith('fse: warning: ') for line in err), err  # the correlation warning
    assert wake.estimate.out.startswith('parameter ')  # the table still goes to stdout


def test_a_terminal_gets_a_progress_bar(xv5_bag):
    run = run_cli('estimate', xv5_bag, '-c', 'xv5_transition', tty=True)
    assert run.code == 0, run.err
    assert '\r\x1b[Kfse: reading ' in run.err and '\r\x1b[Kfse: iterating [' in run.err
    assert re.search(r'iterating \[#+\.*\] \d+/30 iterations, cost ', run.err)
    assert 'fse: iteration 1: cost' not in run.err  # the bar shows the iterations
    assert re.search(r'fse: reading \S+: \d+ messages in [\d.]+ s\n', run.err)


def test_a_pipe_gets_plain_log_lines(xv5_bag):
    run = run_cli('estimate', xv5_bag, '-c', 'xv5_transition', tty=False)
    assert run.code == 0, run.err
    assert '\r' not in run.err and '\x1b' not in run.err
    lines = run.err.splitlines()
    assert any(re.fullmatch(r'fse: reading \S+: \d+ messages in [\d.]+ s', line) for line in lines)
    assert sum(line.startswith('fse: iteration ') for line in lines) >= 3


def test_tables_show_the_coloured_bound_and_the_robust_counts_when_there_are_any():
    from flight_state_estimator.core.records import ParameterRow
    from flight_state_estimator.report import html, pdf

    rows = [ParameterRow('x0', 1.0, 0.2, 'm', std_error_cramer_rao=0.1, std_error_coloured=0.15)]
    stats = {'pose.x': {'rms': 1.0, 'mean': 0.0, 'sigma': 1.0, 'samples': 90, 'down_weighted': 7,
                        'rejected': 3}}
    data = SimpleNamespace(parameters=report_data.parameter_lines(rows, {}),
                           residual_table=report_data.residual_table({'residuals': stats}))
    assert data.parameters[0].coloured == '0.15'
    assert re.search(r'<th[^>]*>coloured</th>', html._parameters(data))
    assert re.search(r'<td[^>]*>0\.15</td>', html._parameters(data))
    assert re.search(r'<th[^>]*>down-weighted</th>', html._residuals(data))
    assert re.search(r'<td[^>]*>7</td>', html._residuals(data))
    assert any('coloured' in line for line in pdf._parameter_lines(data))
    assert any('rejected' in line for line in pdf._residual_lines(data))
    plain = SimpleNamespace(parameters=report_data.parameter_lines([ParameterRow('x0', 1.0, 0.2, 'm')], {}),
                            residual_table=report_data.residual_table(
                                {'residuals': {'pose.x': {'rms': 1.0, 'sigma': 1.0, 'samples': 90}}}))
    assert 'coloured' not in html._parameters(plain).split('<p')[0]
    assert 'down-weighted' not in html._residuals(plain)


def test_a_flagged_estimate_gives_its_first_remedy_as_settings():
    from types import SimpleNamespace

    from flight_state_estimator.report.data import _notes

    summary = {'status': 'poor_fit', 'converged': False,
               'fit_quality': {'message': 'poor fit: a delay', 'fix': {'sources.gnss.estimate_delay': True}}}
    notes = _notes(SimpleNamespace(relative_position=False, summary=summary), object())
    assert notes[0].startswith('POOR FIT') and 'poor fit: a delay' in notes[0]
    assert notes[1].endswith('estimate again: --set sources.gnss.estimate_delay=true')
    summary['fit_quality']['fix'] = {}
    assert len(_notes(SimpleNamespace(relative_position=False, summary=summary), object())) == 1
