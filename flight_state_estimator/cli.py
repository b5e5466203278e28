"""`fse`: the plain command line (no ROS environment needed, except for `fse replay`).

A thin layer: arguments -> ``config.load_settings`` -> ``pipeline.run`` -> printed table. It starts fast:
nothing heavy is imported at module level (never rclpy: `fse replay` imports ``replay`` when it runs;
numpy, scipy, rosbags only inside the command that needs them). The replay arguments are defined here
once, for `fse replay` and the `replay` executable alike. Every ``FseError`` becomes one line
``fse: error: <message>`` on stderr and its ``exit_code``; a non-converged estimate still writes its
output, warns, and exits with 6.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from . import __version__

__all__ = ['main', 'replay_parser', 'split_ros_args']

SCENARIOS = ('xv5_transition', 'wake_vortex', 'gnss_ahrs')
STORAGES = ('mcap', 'sqlite3')
DEMO_DIR = 'demo_output'


def main(argv: Sequence[str] | None = None) -> int:
    """Run `fse` with ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(own)
    if ros_args and args.command != 'replay':
        parser.error('--ros-args only applies to fse replay')
    args.ros_args = ros_args
    _setup_logging(args.verbose - args.quiet)
    from .errors import FseError

    try:
        return int(args.func(args))
    except FseError as err:
        print(f'fse: error: {_one_line(err)}', file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print('fse: interrupted', file=sys.stderr)
        return 130


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(
        prog='fse', description='Flight state estimation from recorded flights (quasi-linearization).')
    parser.add_argument('--version', action='version', version=f'%(prog)s {__version__}')
    parser.add_argument('-v', '--verbose', action='count', default=0, help='more log output (debug)')
    parser.add_argument('-q', '--quiet', action='count', default=0, help='only warnings and errors')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    _add_estimate(sub)
    _add_info(sub)
    _add_simulate(sub)
    _add_demo(sub)
    _add_config(sub)
    _add_replay(sub)
    return parser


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


def _add_estimate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('estimate', help='estimate states, biases and wind from a bag',
                       description='Estimate from IN, write the output bag, print the parameter table.')
    p.add_argument('input', metavar='IN', help='input bag (rosbag2 folder, .mcap, .db3, ROS 1 .bag)')
    p.add_argument('-o', '--output', metavar='OUT', help='output bag (default: the config\'s output_bag)')
    _add_config_args(p, required=True)
    p.add_argument('--storage', choices=STORAGES, help='output storage (default: mcap)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing output bag')
    p.set_defaults(func=cmd_estimate)


def _add_info(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('info', help='describe a bag and suggest a shipped config',
                       description='Topics, types, rates, durations, gaps, and the shipped config that fits.')
    p.add_argument('input', metavar='IN', help='bag to describe')
    p.set_defaults(func=cmd_info)


def _add_simulate(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('simulate', help='write a simulated flight bag (and its truth file)',
                       description='Simulate a flight with realistic sensors on the default topics.')
    p.add_argument('--scenario', choices=SCENARIOS, required=True)
    p.add_argument('--seed', type=int, default=0, help='random seed (default 0)')
    p.add_argument('-o', '--output', metavar='BAG', required=True, help='bag to write')
    p.add_argument('--storage', choices=STORAGES, default='mcap')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag')
    p.add_argument('--duration', type=float, metavar='S',
                   help='flight duration, s (default: the scenario\'s own)')
    p.set_defaults(func=cmd_simulate)


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('demo', help='simulate the XV-5 transition, estimate, print the table',
                       description=f'Writes DIR/input (simulated bag) and DIR/output (estimate); '
                                   f're-running replaces them. DIR defaults to ./{DEMO_DIR}.')
    p.add_argument('-o', '--output', metavar='DIR', default=DEMO_DIR, help=f'folder (default ./{DEMO_DIR})')
    p.set_defaults(func=cmd_demo)


def _add_config(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('config', help='validate a config and print the effective parameters',
                       description='Print the merged, validated configuration as a ROS 2 parameters file '
                                   '(readable by --params-file and -c), or the table of every key.')
    _add_config_args(p, required=False)
    p.add_argument('--keys', action='store_true', help='print every key (markdown table) and exit')
    p.add_argument('--list', action='store_true', help='list the shipped configs and exit')
    p.set_defaults(func=cmd_config)


_REPLAY_HELP = 'publish bags at their recorded timing, with /clock (needs ROS 2)'
_REPLAY_DESCRIPTION = (
    "Publish an output bag's smoothed odometry, wind, biases, parameters (and /tf where tf2_msgs is "
    'installed) at the recorded timing, and /clock for nodes on sim time; with --input also the raw input '
    'topics of a recorded flight, merged in time. Topics with a single message (biases, parameters) are '
    'latched (transient_local); the others reliable, volatile. Remap with --ros-args -r FROM:=TO.')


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


def _add_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser('replay', help=_REPLAY_HELP, description=_REPLAY_DESCRIPTION)
    _add_replay_args(p)
    p.set_defaults(func=cmd_replay)


def replay_parser() -> argparse.ArgumentParser:
    """The parser of the `replay` executable (the same arguments as `fse replay`)."""
    p = argparse.ArgumentParser(prog='replay', description=_REPLAY_DESCRIPTION)
    _add_replay_args(p)
    return p


# --------------------------------------------------------------------------------------------------
# Commands


def cmd_estimate(args: argparse.Namespace) -> int:
    """`fse estimate IN -o OUT -c CONFIG`."""
    from . import config, pipeline

    overrides: dict[str, object] = {'input_bag': args.input}
    if args.output is not None:
        overrides['output_bag'] = args.output
    if args.storage is not None:
        overrides['output_storage'] = args.storage
    if args.overwrite:
        overrides['overwrite'] = True
    settings = config.load_settings(args.config, args.sets, overrides)
    result = pipeline.run(settings)
    print(pipeline.parameter_table(result, pipeline.load_truth(settings.input_bag)))
    return _report(result)


def _report(result: object) -> int:
    from .pipeline import EXIT_NOT_CONVERGED

    summary = getattr(result.outputs, 'summary', {}) or {}
    where = f'; wrote {result.output_bag}' if result.output_bag else '; no output bag (give -o OUT)'
    if result.converged:
        iterations = summary.get('iterations')
        tail = f' after {iterations} iterations' if iterations is not None else ''
        print(f'converged{tail}{where}')
        return 0
    print(f'fse: warning: not converged: {_one_line(result.message)}{where}', file=sys.stderr)
    return EXIT_NOT_CONVERGED


def cmd_info(args: argparse.Namespace) -> int:
    """`fse info IN`."""
    from . import bagio

    info = bagio.describe_bag(args.input)
    print(bagio.format_bag_info(info))
    name, reason = bagio.suggest_config(info)
    if name:
        print(f'suggested config: {name} ({reason})')
        print(f'  fse estimate {args.input} -o OUT -c {name}')
    else:
        print(f'suggested config: none of the shipped configs fits: {reason}')
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """`fse simulate --scenario S --seed N -o BAG`."""
    _simulate(args.scenario, args.seed, args.output, args.storage, args.overwrite, args.duration)
    print(f'wrote {args.output} ({args.scenario}, seed {args.seed}, {args.storage})')
    return 0


def _simulate(scenario: str, seed: int, output: str, storage: str, overwrite: bool,
              duration: float | None = None) -> None:
    from . import simulate

    flight = simulate.simulate(scenario, seed, duration=duration)
    simulate.write_simulation(output, flight, storage=storage, overwrite=overwrite)


def cmd_demo(args: argparse.Namespace) -> int:
    """`fse demo [-o DIR]`: simulate XV-5 (seed 0), estimate with the shipped config, print the table."""
    import logging
    from pathlib import Path

    from . import config, pipeline

    root = Path(args.output)
    bag_in, bag_out = root / 'input', root / 'output'
    root.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger('flight_state_estimator')
    log.info('simulating the XV-5 transition (seed 0) into %s', bag_in)
    _simulate('xv5_transition', 0, str(bag_in), 'mcap', overwrite=True)
    settings = config.load_settings('xv5_transition', overrides={
        'input_bag': str(bag_in), 'output_bag': str(bag_out), 'overwrite': True})
    log.info('estimating with the shipped config xv5_transition')
    result = pipeline.run(settings)
    print(pipeline.parameter_table(result, pipeline.load_truth(bag_in)))
    return _report(result)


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


def _one_line(message: object) -> str:
    return ' '.join(str(message).split())


def _setup_logging(level: int) -> None:
    """INFO (default), DEBUG (-v) or WARNING (-q) of the package's loggers on stderr."""
    import logging

    class _Formatter(logging.Formatter):
        def format(self, record: logging.LogRecord) -> str:
            tag = '' if record.levelno < logging.WARNING else f'{record.levelname.lower()}: '
            return f'fse: {tag}{record.getMessage()}'

    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter())
    logger = logging.getLogger('flight_state_estimator')
    logger.handlers[:] = [handler]
    logger.setLevel(logging.DEBUG if level > 0 else logging.WARNING if level < 0 else logging.INFO)
    logger.propagate = False
