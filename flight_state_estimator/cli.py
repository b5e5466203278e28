"""`fse`: the plain command line (no ROS environment needed, except for `fse replay`).

A thin layer: arguments -> ``config.load_settings`` -> ``pipeline.run`` -> printed table (or JSON with
``--json``). It starts fast: nothing heavy is imported at module level (never rclpy: `fse replay`
imports ``replay`` when it runs; numpy, scipy, rosbags, matplotlib only inside the command that needs
them). The replay arguments are defined here once, for `fse replay` and the `replay` executable alike.
Every ``FseError`` becomes one line ``fse: error: <message>`` on stderr and its ``exit_code``; a
non-converged estimate still writes its output, warns, and exits with 6. Log lines and progress go
to stderr (``progress``: a bar on a terminal, plain lines otherwise, nothing but warnings and errors
with ``--quiet``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import __version__

TYPE_CHECKING = False  # not typing.TYPE_CHECKING: importing typing costs `fse --help` 3 ms
if TYPE_CHECKING:
    from .progress import Progress

__all__ = ['main', 'replay_parser', 'split_ros_args']

# The simulator's SCENARIOS, copied so that `fse --help` does not import numpy (a test checks they agree).
SCENARIOS = ('xv5_transition', 'wake_vortex', 'gnss_ahrs', 'multi_source', 'calibration', 'platform',
             'long_flight')
STORAGES = ('mcap', 'sqlite3')
DEMO_DIR = 'demo_output'


def main(argv: Sequence[str] | None = None) -> int:
    """Run `fse` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    from .outputs import Terminated, handle_termination

    handle_termination()  # SIGTERM / SIGHUP unwind like Ctrl-C: no temporary is left behind
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(own)
    if ros_args and args.command != 'replay':
        parser.error('--ros-args only applies to fse replay')
    args.ros_args = ros_args
    args.progress = _setup_logging(args.verbose - args.quiet)
    from .errors import FseError

    try:
        code = int(args.func(args))
        sys.stdout.flush()  # here, so that a closed pipe is noticed below, not at exit
        return code
    except FseError as err:
        args.progress.finish()
        print(_one_line(err, 'fse: error: '), file=sys.stderr)
        return err.exit_code
    except BrokenPipeError:
        return _closed_stdout()
    except Terminated as err:
        args.progress.finish()
        print(f'fse: {err}: stopped, nothing written', file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        args.progress.finish()
        print('fse: interrupted', file=sys.stderr)
        return 130


def _closed_stdout() -> int:
    """The reader of our stdout went away (`fse info BAG | head -n 1`): end quietly, as Unix tools do
    (exit 141 = 128 + SIGPIPE), without Python's complaint about the unflushed stream at exit."""
    import os

    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return 141


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog='fse', description='Flight state estimation from recorded flights (quasi-linearization).')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    _add_verbosity(parser, 0)
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    common = argparse.ArgumentParser(add_help=False)
    _add_verbosity(common, argparse.SUPPRESS)  # also after the command: fse estimate ... -q
    _add_estimate(sub, common)
    _add_report(sub, common)
    _add_info(sub, common)
    _add_export(sub, common)
    _add_import(sub, common)
    _add_simulate(sub, common)
    _add_demo(sub, common)
    _add_config(sub, common)
    _add_fleet(sub, common)
    _add_replay(sub, common)
    return parser


def _add_verbosity(p: argparse.ArgumentParser, default: object) -> None:
    p.add_argument('-v', '--verbose', action='count', default=default, help='more log output (debug)')
    p.add_argument('-q', '--quiet', action='count', default=default,
                   help='only warnings and errors (no progress, no INFO lines)')


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(own arguments, ``--ros-args ...`` and everything after it, for rclpy)."""
    argv = list(argv)
    i = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    return argv[:i], argv[i:]


def _add_config_args(p: argparse.ArgumentParser, required: bool) -> None:
    p.add_argument('-c', '--config', required=required, metavar='CONFIG',
                   help='ROS 2 parameters YAML file, or a shipped config name (xv5_transition, wake_vortex, '
                        'gnss_ahrs)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE', dest='sets',
                   help='override one key, YAML syntax, repeatable: --set air_data.sigma=[0.3,0.3,0.3]')


def _add_estimate(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('estimate', parents=[common], help='estimate states, biases and wind from a bag',
                       description='Estimate from IN, write the output bag, print the parameter table. '
                                   'With several IN (paths, globs, --from-list), --workers or --scheduler: '
                                   'estimate each flight as a Dask task, write OUTDIR/<stem of IN>_estimate '
                                   'and the table OUTDIR/flights.parquet (needs pip install .[fleet]).')
    p.add_argument('input', metavar='IN', nargs='?',
                   help='input bag (rosbag2 folder, .mcap, .db3, ROS 1 .bag) or autopilot log (PX4 .ulg, '
                        'ArduPilot .bin / .log); for many, a glob or URL')
    p.add_argument('more_inputs', metavar='IN', nargs='*', help='more inputs: a batch of flights (fleet)')
    p.add_argument('-o', '--output', metavar='OUT',
                   help='output bag (default: the config\'s output_bag); with several IN: the output folder')
    p.add_argument('--workers', type=_positive_int, metavar='N',
                   help='a local Dask cluster of N worker processes (default: one per CPU)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='run the flights on the Dask cluster of this scheduler (tcp://host:8786); its '
                        'workers must see the inputs and OUTDIR at the same paths')
    p.add_argument('--from-list', metavar='FILE', dest='from_list',
                   help='more inputs, one per line (or a .csv with columns path, vehicle)')
    _add_config_args(p, required=False)
    p.add_argument('--storage', choices=STORAGES, help='output storage (default: mcap)')
    p.add_argument('--overwrite', action='store_true',
                   help='replace an existing output bag and report (only ones this tool wrote)')
    p.add_argument('--report', metavar='REPORT',
                   help='also write the flight-test report: .html (+ PNGs in REPORT_files/) or .pdf '
                        '(default: the config\'s report)')
    p.add_argument('--pdf', action='store_true', help='with an .html report: write its PDF beside it too')
    p.add_argument('--json', action='store_true',
                   help='print the parameters and the fit as JSON on stdout instead of the table')
    p.set_defaults(func=cmd_estimate)


def _add_report(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('report', parents=[common], help='write the flight-test report of an output bag',
                       description='The paper\'s figures (measured against estimated states, residuals, '
                                   'wind, ground track) and the parameter tables, as one self-contained HTML '
                                   'file (+ the PNGs beside it) or a PDF.')
    p.add_argument('bag', metavar='OUTPUT_BAG', help='an output bag of `fse estimate` (or of the node)')
    p.add_argument('--input', metavar='IN', help='its input bag: the measured points and residuals (and the '
                                                 'true values of a simulated flight); without it the report '
                                                 'shows the estimates only')
    p.add_argument('-o', '--output', metavar='REPORT', required=True,
                   help='report.html (figures also in report_files/) or report.pdf')
    p.add_argument('--pdf', action='store_true', help='with an .html report: write its PDF beside it too')
    p.add_argument('--overwrite', action='store_true', help='replace an existing report')
    _add_config_args(p, required=False)
    p.set_defaults(func=cmd_report)


def _add_export(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('export', parents=[common], help='an output bag as CSV or Parquet tables',
                       description='Write the smoothed states with standard deviations to FILE, the wind to '
                                   'FILE_wind and the parameter table to FILE_parameters (same suffix); '
                                   'columns and units: docs/usage.md. Parquet needs pyarrow (the parquet '
                                   'extra).')
    p.add_argument('bag', metavar='OUTPUT_BAG', help='an output bag of `fse estimate` (or of the node)')
    p.add_argument('--format', choices=('csv', 'parquet'), default='csv', help='file format (default csv)')
    p.add_argument('-o', '--output', metavar='FILE', required=True, help='the states table, e.g. flight.csv')
    p.add_argument('--overwrite', action='store_true', help='replace existing files')
    _add_config_args(p, required=False)
    p.set_defaults(func=cmd_export)


def _add_info(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('info', parents=[common], help='describe a bag or log and suggest a config',
                       description='Topics, types, rates, durations, gaps, the shipped config that fits, '
                                   'and a generated config (what `fse estimate IN` uses without -c).')
    p.add_argument('input', metavar='IN', help='bag or autopilot log to describe')
    p.add_argument('--config-skeleton', action='store_true',
                   help='print only the generated parameters file (noise estimated from the data)')
    p.set_defaults(func=cmd_info)


def _add_import(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('import', parents=[common], help='convert an autopilot log into a ROS 2 bag',
                       description='Write a PX4 ULog, an ArduPilot DataFlash log or a px4_msgs bag as a '
                                   'rosbag2 bag on the contract topics (ROS frames and units), with the '
                                   'autopilot\'s own estimate on /reference/* and the log\'s parameters on '
                                   '/autopilot/parameters (see docs/logs.md).')
    p.add_argument('input', metavar='LOG', help='PX4 .ulg, ArduPilot .bin / .log, or a px4_msgs bag')
    p.add_argument('-o', '--output', metavar='BAG', required=True, help='bag to write')
    p.add_argument('--storage', choices=STORAGES, default='mcap')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    p.set_defaults(func=cmd_import)


def _add_simulate(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('simulate', parents=[common], help='write a simulated flight bag (and its truth file)',
                       description='Simulate a flight with realistic sensors on the default topics.')
    p.add_argument('--scenario', choices=SCENARIOS, required=True)
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('-o', '--output', metavar='BAG', required=True, help='bag to write')
    p.add_argument('--storage', choices=STORAGES, default='mcap')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    p.add_argument('--duration', type=float, metavar='S',
                   help='flight duration, s (default: the scenario\'s own)')
    p.set_defaults(func=cmd_simulate)


def _add_demo(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('demo', parents=[common],
                       help='simulate the XV-5 transition, estimate, print the table, write the report',
                       description=f'Writes DIR/input (simulated bag), DIR/output (estimate) and '
                                   f'DIR/report.html (+ DIR/report_files/); re-running replaces them. DIR '
                                   f'defaults to ./{DEMO_DIR}.')
    p.add_argument('-o', '--output', metavar='DIR', default=DEMO_DIR, help=f'folder (default ./{DEMO_DIR})')
    p.set_defaults(func=cmd_demo)


def _add_config(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('config', parents=[common],
                       help='validate a config and print the effective parameters',
                       description='Print the merged, validated configuration as a ROS 2 parameters file '
                                   '(readable by --params-file and -c), or the table of every key.')
    _add_config_args(p, required=False)
    p.add_argument('--keys', action='store_true', help='print every key (markdown table) and exit')
    p.add_argument('--list', action='store_true', help='list the shipped configs and exit')
    p.set_defaults(func=cmd_config)


def _add_fleet(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('fleet', parents=[common],
                       help='across flights: the trends of a flights.parquet table',
                       description='Commands over the table that `fse estimate IN... -o OUTDIR` writes.')
    fleet_sub = p.add_subparsers(dest='fleet_command', required=True, metavar='COMMAND')
    r = fleet_sub.add_parser('report', parents=[common],
                             help='instrument trends, fit quality and wind per flight',
                             description='Instrument biases and scale factors against date with their error '
                                         'bars, per vehicle; fit quality and wind per flight: one HTML page '
                                         '(+ the PNGs beside it).')
    r.add_argument('table', metavar='TABLE', help='OUTDIR/flights.parquet')
    r.add_argument('-o', '--output', metavar='REPORT', required=True,
                   help='trends.html (figures in trends_files/)')
    r.add_argument('--overwrite', action='store_true', help='replace an existing report')
    r.set_defaults(func=cmd_fleet_report)


_REPLAY_HELP = 'publish bags at their recorded timing, with /clock (needs ROS 2)'
_REPLAY_DESCRIPTION = (
    "Publish an output bag's smoothed odometry, wind, biases, parameters (and /tf where tf2_msgs is "
    'installed) at the recorded timing, and /clock for nodes on sim time; with --input also the raw input '
    'topics of a recorded flight, merged in time. Topics recorded as offered transient_local (biases, path, '
    'parameters; without recorded QoS: topics with a single message) are latched; the others reliable, '
    'volatile. Remap with --ros-args -r FROM:=TO.')


def _add_replay_args(p: argparse.ArgumentParser) -> None:
    p.add_argument('output', nargs='?', metavar='OUTPUT_BAG', help='output bag of the estimator to replay')
    p.add_argument('--input', metavar='BAG', help='also replay this bag (the raw inputs), merged in time')
    p.add_argument('--rate', type=float, default=1.0, metavar='R',
                   help='playback speed factor (2 = twice as fast; default 1)')
    p.add_argument('--loop', action='store_true', help='start again at the end, until interrupted')
    p.add_argument('--start', type=float, default=0.0, metavar='S',
                   help='skip the first S seconds of the bags (default 0)')
    p.add_argument('--wait-for', action='append', default=[], metavar='TOPIC', dest='wait_for',
                   help='first wait until TOPIC has a subscriber (repeatable), e.g. the node under test')
    p.add_argument('--delay', type=float, default=1.0, metavar='S',
                   help='then wait S seconds before the first message, for discovery to settle (default 1)')
    p.add_argument('--no-clock', dest='clock', action='store_false', help='do not publish /clock')


def _add_replay(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('replay', parents=[common], help=_REPLAY_HELP, description=_REPLAY_DESCRIPTION)
    _add_replay_args(p)
    p.set_defaults(func=cmd_replay)


def replay_parser() -> argparse.ArgumentParser:
    """The parser of the `replay` executable (the same arguments as `fse replay`)."""
    p = argparse.ArgumentParser(prog='replay', description=_REPLAY_DESCRIPTION)
    _add_replay_args(p)
    return p


# --------------------------------------------------------------------------------------------------
# Commands


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be an integer >= 1, got {text[:40]!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be an integer >= 1, got {text[:40]!r}')
    return value


def cmd_estimate(args: argparse.Namespace) -> int:
    """`fse estimate IN -o OUT -c CONFIG`; several IN, a glob, --workers, --scheduler, --from-list: fleet."""
    if (args.more_inputs or args.workers is not None or args.scheduler or args.from_list
            or _is_pattern(args.input)):
        return _estimate_fleet(args)
    from . import config, pipeline

    if args.input is None:
        from .errors import ConfigError

        raise ConfigError('give the input IN (a bag or log), or several, or --from-list FILE')
    overrides: dict[str, object] = {'input_bag': args.input}
    if args.output is not None:
        overrides['output_bag'] = args.output
    if args.storage is not None:
        overrides['output_storage'] = args.storage
    if args.overwrite:
        overrides['overwrite'] = True
    if args.report is not None:
        overrides['report'] = args.report
    generated = None
    if args.config is None:
        from . import autoconfig

        generated = autoconfig.for_input(args.input)
        import logging

        logging.getLogger('flight_state_estimator').info(
            'no -c: using the config generated from %s (see it: fse info %s --config-skeleton)', args.input,
            args.input)
    base = None if generated is None else ('generated config', generated.values())
    settings = config.load_settings(args.config, args.sets, overrides, base=base)
    if generated is not None:
        autoconfig.check_generated(settings, generated)
    result = pipeline.run(settings, args.progress, report_pdf=args.pdf)
    truth = pipeline.load_truth(settings.input_bag)
    if args.json:
        print(_json(result, truth, settings.input_bag))
    else:
        print(pipeline.parameter_table(result, truth))
    return _status(result, to_log=args.json)


def _is_pattern(name: str | None) -> bool:
    """A glob pattern or a URL rather than one local bag."""
    import os

    return bool(name) and ('://' in name or (any(c in name for c in '*?[') and not os.path.exists(name)))


def _estimate_fleet(args: argparse.Namespace) -> int:
    """`fse estimate IN... -o OUTDIR [-c CONFIG] [--workers N | --scheduler ADDRESS]`: a batch on Dask."""
    import logging

    from . import fleet
    from .errors import ConfigError
    from .fleet.cluster import require

    refused = [flag for flag, given in (('--report', args.report), ('--pdf', args.pdf), ('--json', args.json))
               if given]
    if refused:
        raise ConfigError(f'{", ".join(refused)}: only with a single input bag; run `fse report OUT '
                          '--input IN -o REPORT` for each estimate instead')
    if args.workers is not None and args.scheduler:
        raise ConfigError('--workers and --scheduler: give one (a running cluster brings its own workers)')
    for module in ('dask', 'distributed', 'pyarrow'):
        require(module)  # before anything else: one line saying how to install the fleet extra
    inputs = [name for name in (args.input, *args.more_inputs) if name]
    plan = fleet.plan(inputs, args.output, args.config, args.sets, storage=args.storage,
                      overwrite=args.overwrite, list_file=args.from_list, verbosity=args.verbose - args.quiet)
    if args.config is None:
        logging.getLogger('flight_state_estimator').info(
            'no -c: each flight uses the config generated from its input (see one: fse info IN '
            '--config-skeleton)')
    result = fleet.run(plan, scheduler=args.scheduler, workers=args.workers or _cpus(),
                       progress=args.progress)
    print(fleet.format_summary(result.rows))
    print(f'table: {", ".join(result.table)} ({result.table_rows} flights)')
    return fleet.exit_code(result.rows)


def _cpus() -> int:
    """The CPUs this process may use (the default number of local workers)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def cmd_fleet_report(args: argparse.Namespace) -> int:
    """`fse fleet report flights.parquet -o trends.html`."""
    from .report import trends

    paths = trends.write_trends(args.table, args.output, overwrite=args.overwrite, progress=args.progress)
    print('wrote ' + ', '.join(str(p) for p in paths))
    return 0


def _json(result: object, truth: dict[str, float] | None, input_bag: str) -> str:
    """The fit as JSON: ``core.results.fit_summary`` plus the files read and written."""
    import json

    from .core.results import fit_summary

    data = {'input_bag': input_bag, 'output_bag': result.output_bag or None, 'report': list(result.report)}
    data.update(fit_summary(result.outputs.parameters, result.outputs.summary, truth))
    data.update(status=result.status, converged=bool(result.converged), message=str(result.message))
    return json.dumps(data, indent=2, allow_nan=False)


def _status(result: object, to_log: bool = False) -> int:
    """The closing line (stdout, or the log when stdout carries JSON); the exit code."""
    import logging

    summary = getattr(result.outputs, 'summary', {}) or {}
    where = f'; wrote {result.output_bag}' if result.output_bag else '; no output bag (give -o OUT)'
    where += ''.join(f', {path}' for path in getattr(result, 'report', []))
    if getattr(result, 'diverged', False):
        text = f'{result.message}{where} (the last good estimate, flagged diverged)'
        print(_one_line(text, 'fse: error: '), file=sys.stderr)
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
        print(_one_line(f'flagged poor_fit{where}: its error bars do not hold', 'fse: warning: '),
              file=sys.stderr)
        print('fse: warning: ' + ' '.join(str(result.message).split()), file=sys.stderr)
    else:
        print(_one_line(f'not converged: {result.message}{where}', 'fse: warning: '), file=sys.stderr)
    return result.exit_code


def cmd_report(args: argparse.Namespace) -> int:
    """`fse report OUTPUT_BAG [--input IN] -o REPORT`."""
    from pathlib import Path

    from . import bagio, config, pipeline, report
    from .errors import BagError

    settings = config.load_settings(args.config, args.sets)  # topic names (defaults, or a config's)
    if args.input and not Path(args.input).exists():
        raise BagError(f'{args.input}: no such bag (--input: the input bag of the estimate)')
    inputs = [args.bag, *(pipeline.input_paths(args.input) if args.input else [])]
    report.check_target(args.output, overwrite=args.overwrite, pdf=args.pdf, inputs=inputs)
    task = args.progress.task(f'reading {args.bag}', 'messages')
    outputs = bagio.read_output(args.bag, settings.topics, progress=task.update,
                                max_bad_fraction=settings.estimator.repair.max_bad_fraction)
    task.close()
    record, truth = None, None
    from . import importers

    if args.input and importers.is_log(args.input):  # the log's own topics and sources, as the estimate had
        if not args.config:
            from . import autoconfig

            base = ('generated config', autoconfig.for_input(args.input).values())
            settings = config.load_settings(None, args.sets, {'input_bag': args.input}, base=base)
        record = pipeline.repair(pipeline.read_input(settings, args.progress), settings).record
    elif args.input:
        record = pipeline.read_record(args.input, settings.topics, args.progress, need_pose=False,
                                      need_air_data=False, settings=settings)
        record = pipeline.repair(record, settings).record
        truth = pipeline.load_truth_flight(args.input)
    sources = {'output bag': args.bag, 'input bag': args.input or '(none: estimates only)'}
    paths = pipeline.write_report(args.output, outputs, record, truth, args.progress, pdf=args.pdf,
                                  overwrite=args.overwrite, sources=sources, inputs=inputs)
    print('wrote ' + ', '.join(paths))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """`fse export OUTPUT_BAG --format csv|parquet -o FILE`."""
    from . import bagio, config, export

    settings = config.load_settings(args.config, args.sets)  # topic names (defaults, or a config's)
    export.check_targets(export.export_targets(args.output, args.format), overwrite=args.overwrite,
                         inputs=[args.bag])
    task = args.progress.task(f'reading {args.bag}', 'messages')
    outputs = bagio.read_output(args.bag, settings.topics, progress=task.update)
    task.close()
    paths = export.export(outputs, args.output, args.format, overwrite=args.overwrite)
    print('wrote ' + ', '.join(str(p) for p in paths))
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """`fse info IN`."""
    from . import autoconfig, bagio, importers
    from .errors import BagError

    flight = None
    if _exists(args.input):  # else describe_bag says so
        flight = importers.open_flight(args.input) or autoconfig.imported_bag(args.input)
    if args.config_skeleton:  # a bag read short is refused (autoconfig.for_bag)
        generated = autoconfig.for_log(flight) if flight is not None else autoconfig.for_bag(args.input)
        print(generated.text(), end='')
        return 0
    if flight is not None:
        print(importers.describe(flight))
        print(_GENERATED)
        print(autoconfig.for_log(flight).text(), end='')
        return 0
    info = bagio.describe_bag(args.input)
    print(bagio.format_bag_info(info))
    if info.refused:  # what could be read is shown above; the bag cannot be used as it is
        sys.stdout.flush()
        raise BagError(info.refused[0])
    generated = autoconfig.for_bag(args.input)
    if info.sources:
        print(bagio.format_sources(info))
    name, reason = bagio.suggest_config(info)
    if name:
        print(f'suggested config: {name} ({reason})')
        print(f'  fse estimate {args.input} -o OUT -c {name}')
    else:
        print(f'suggested config: none of the shipped configs fits: {reason}')
    print(_GENERATED)
    print(generated.text(), end='')
    return 0


_GENERATED = 'generated config (fse info IN --config-skeleton > my.yaml; fse estimate IN uses it without -c):'


def _exists(path: str) -> bool:
    from pathlib import Path

    return Path(path).exists()


def cmd_import(args: argparse.Namespace) -> int:
    """`fse import LOG -o BAG`."""
    from . import importers

    written = importers.import_log(args.input, args.output, storage=args.storage, overwrite=args.overwrite)
    print(f'wrote {args.output} ({written})')
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """`fse simulate --scenario S --seed N -o BAG`."""
    _simulate(args.scenario, args.seed, args.output, args.storage, args.overwrite, args.duration)
    print(f'wrote {args.output} ({args.scenario}, seed {args.seed}, {args.storage})')
    return 0


def _simulate(scenario: str, seed: int, output: str, storage: str, overwrite: bool,
              duration: float | None = None) -> None:
    from .sim import flight as simulate

    flight = simulate.simulate(scenario, seed, duration=duration)
    simulate.write_simulation(output, flight, storage=storage, overwrite=overwrite)


def cmd_demo(args: argparse.Namespace) -> int:
    """`fse demo [-o DIR]`: simulate XV-5 (seed 0), estimate with the shipped config, print the table."""
    import logging
    from pathlib import Path

    from . import config, pipeline
    from .errors import BagError

    root = Path(args.output)
    bag_in, bag_out = root / 'input', root / 'output'
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f'{root}: cannot create the demo folder: {err.strerror or err}') from err
    log = logging.getLogger('flight_state_estimator')
    log.info('simulating the XV-5 transition (seed 0) into %s', bag_in)
    _simulate('xv5_transition', 0, str(bag_in), 'mcap', overwrite=True)
    settings = config.load_settings('xv5_transition', overrides={
        'input_bag': str(bag_in), 'output_bag': str(bag_out), 'report': str(root / 'report.html'),
        'overwrite': True})
    log.info('estimating with the shipped config xv5_transition')
    result = pipeline.run(settings, args.progress)
    print(pipeline.parameter_table(result, pipeline.load_truth(bag_in)))
    return _status(result)


def cmd_config(args: argparse.Namespace) -> int:
    """`fse config [-c CONFIG] [--set K=V]... | --keys | --list`."""
    from . import config

    if args.keys:
        print(config.schema_markdown())
        return 0
    if args.list:
        for name, path in config.shipped_configs().items():
            print(f'{name}\t{path}')
        return 0
    layers = []
    if args.config:
        path = config.resolve_config(args.config)
        layers.append((str(path), config.read_params_file(path)))
    if args.sets:
        layers.append(('--set', config.parse_set(args.sets)))
    print(config.to_params_yaml(config.validate(layers)), end='')
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """`fse replay [OUTPUT_BAG] [--input BAG] [--rate R] [--loop] [--start S]`: imports rclpy now."""
    from . import replay

    return replay.run(args, args.ros_args)


# --------------------------------------------------------------------------------------------------
# Helpers


def _one_line(message: object, prefix: str = '') -> str:
    from .errors import one_line

    return one_line(message, prefix)


def _setup_logging(level: int) -> Progress:
    """INFO (default), DEBUG (-v) or WARNING (-q) of the package's loggers on stderr; returns the progress
    display of the command: a bar on a terminal, plain lines otherwise, off with -q."""
    import logging

    from .progress import LogHandler, Progress

    class _Formatter(logging.Formatter):
        def format(self, record: logging.LogRecord) -> str:
            if record.levelno < logging.WARNING:
                return f'fse: {record.getMessage()}'
            return _one_line(record.getMessage(), f'fse: {record.levelname.lower()}: ')

    progress = Progress.for_stream(sys.stderr, quiet=level < 0)
    handler = LogHandler(progress)
    handler.setFormatter(_Formatter())
    logger = logging.getLogger('flight_state_estimator')
    logger.handlers[:] = [handler]
    logger.setLevel(logging.DEBUG if level > 0 else logging.WARNING if level < 0 else logging.INFO)
    logger.propagate = False
    return progress
