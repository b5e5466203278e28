"""`fse`'s arguments: the parser of every subcommand, each bound to its ``commands.cmd_*`` function."""

from __future__ import annotations

import argparse

from .. import __version__
from ..replay_args import REPLAY_DESCRIPTION, REPLAY_HELP, add_replay_args
from . import commands
from .commands import DEMO_DIR, SCENARIOS, STORAGES

__all__ = ['build_parser']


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
    p.set_defaults(func=commands.cmd_estimate)


def _add_output_bag_arg(p: argparse.ArgumentParser) -> None:
    """The positional OUTPUT_BAG of the commands that read what ``fse estimate`` wrote."""
    p.add_argument('bag', metavar='OUTPUT_BAG', help='an output bag of `fse estimate` (or of the node)')


def _add_report(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('report', parents=[common], help='write the flight-test report of an output bag',
                       description='The paper\'s figures (measured against estimated states, residuals, '
                                   'wind, ground track) and the parameter tables, as one self-contained HTML '
                                   'file (+ the PNGs beside it) or a PDF.')
    _add_output_bag_arg(p)
    p.add_argument('--input', metavar='IN', help='its input bag: the measured points and residuals (and the '
                                                 'true values of a simulated flight); without it the report '
                                                 'shows the estimates only')
    p.add_argument('-o', '--output', metavar='REPORT', required=True,
                   help='report.html (figures also in report_files/) or report.pdf')
    p.add_argument('--pdf', action='store_true', help='with an .html report: write its PDF beside it too')
    p.add_argument('--overwrite', action='store_true', help='replace an existing report')
    _add_config_args(p, required=False)
    p.set_defaults(func=commands.cmd_report)


def _add_export(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('export', parents=[common], help='an output bag as CSV or Parquet tables',
                       description='Write the smoothed states with standard deviations to FILE, the wind to '
                                   'FILE_wind and the parameter table to FILE_parameters (same suffix); '
                                   'columns and units: docs/usage.md. Parquet needs pyarrow (the parquet '
                                   'extra).')
    _add_output_bag_arg(p)
    p.add_argument('--format', choices=('csv', 'parquet'), default='csv', help='file format (default csv)')
    p.add_argument('-o', '--output', metavar='FILE', required=True, help='the states table, e.g. flight.csv')
    p.add_argument('--overwrite', action='store_true', help='replace existing files')
    _add_config_args(p, required=False)
    p.set_defaults(func=commands.cmd_export)


def _add_info(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('info', parents=[common], help='describe a bag or log and suggest a config',
                       description='Topics, types, rates, durations, gaps, the shipped config that fits, '
                                   'and a generated config (what `fse estimate IN` uses without -c).')
    p.add_argument('input', metavar='IN', help='bag or autopilot log to describe')
    p.add_argument('--config-skeleton', action='store_true',
                   help='print only the generated parameters file (noise estimated from the data)')
    p.set_defaults(func=commands.cmd_info)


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
    p.set_defaults(func=commands.cmd_import)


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
    p.set_defaults(func=commands.cmd_simulate)


def _add_demo(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('demo', parents=[common],
                       help='simulate the XV-5 transition, estimate, print the table, write the report',
                       description=f'Writes DIR/input (simulated bag), DIR/output (estimate) and '
                                   f'DIR/report.html (+ DIR/report_files/); re-running replaces them. DIR '
                                   f'defaults to ./{DEMO_DIR}.')
    p.add_argument('-o', '--output', metavar='DIR', default=DEMO_DIR, help=f'folder (default ./{DEMO_DIR})')
    p.set_defaults(func=commands.cmd_demo)


def _add_config(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('config', parents=[common],
                       help='validate a config and print the effective parameters',
                       description='Print the merged, validated configuration as a ROS 2 parameters file '
                                   '(readable by --params-file and -c), or the table of every key.')
    _add_config_args(p, required=False)
    p.add_argument('--keys', action='store_true', help='print every key (markdown table) and exit')
    p.add_argument('--list', action='store_true', help='list the shipped configs and exit')
    p.set_defaults(func=commands.cmd_config)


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
    r.set_defaults(func=commands.cmd_fleet_report)


def _add_replay(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser('replay', parents=[common], help=REPLAY_HELP, description=REPLAY_DESCRIPTION)
    add_replay_args(p)
    p.set_defaults(func=commands.cmd_replay)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'must be an integer >= 1, got {text[:40]!r}') from None
    if value < 1:
        raise argparse.ArgumentTypeError(f'must be an integer >= 1, got {text[:40]!r}')
    return value
