"""What each `fse` subcommand does: settings from the arguments, then pipeline, bagio, report, fleet...

A thin layer: arguments -> ``params.load_settings`` -> ``pipeline.run`` -> printed table (or JSON with
``--json``, ``output``). Each command imports what it needs when it runs (numpy, scipy, rosbags,
matplotlib, and rclpy for `fse replay` only), so that `fse --help` does not. A non-converged estimate
still writes its output, warns, and exits with 6.
"""

from __future__ import annotations

import argparse
import sys

from ..errors import BagError, ConfigError
from .output import fit_json, status_line

__all__ = ['DEMO_DIR', 'SCENARIOS', 'STORAGES', 'cmd_config', 'cmd_demo', 'cmd_estimate', 'cmd_export',
           'cmd_fleet_report', 'cmd_import', 'cmd_info', 'cmd_replay', 'cmd_report', 'cmd_simulate']

# The simulator's SCENARIOS, copied so that `fse --help` does not import numpy (a test checks they agree).
SCENARIOS = ('xv5_transition', 'wake_vortex', 'gnss_ahrs', 'multi_source', 'calibration', 'platform',
             'long_flight')
STORAGES = ('mcap', 'sqlite3')
DEMO_DIR = 'demo_output'


def cmd_estimate(args: argparse.Namespace) -> int:
    """`fse estimate IN -o OUT -c CONFIG`; several IN, a glob, --workers, --scheduler, --from-list: fleet."""
    if (args.more_inputs or args.workers is not None or args.scheduler or args.from_list
            or _is_pattern(args.input)):
        return _estimate_fleet(args)
    from .. import params, pipeline

    if args.input is None:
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
        from .. import autoconfig

        generated = autoconfig.for_input(args.input)
        import logging

        logging.getLogger('flight_state_estimator').info(
            'no -c: using the config generated from %s (see it: fse info %s --config-skeleton)', args.input,
            args.input)
    base = None if generated is None else ('generated config', generated.values())
    settings = params.load_settings(args.config, args.sets, overrides, base=base)
    if generated is not None:
        autoconfig.check_generated(settings, generated)
    result = pipeline.run(settings, args.progress, report_pdf=args.pdf)
    truth = pipeline.load_truth(settings.input_bag)
    if args.json:
        print(fit_json(result, truth, settings.input_bag))
    else:
        print(pipeline.parameter_table(result, truth))
    return status_line(result, to_log=args.json)


def _is_pattern(name: str | None) -> bool:
    """A glob pattern or a URL rather than one local bag."""
    import os

    if not name:
        return False
    return '://' in name or (any(c in name for c in '*?[') and not os.path.exists(name))


def _estimate_fleet(args: argparse.Namespace) -> int:
    """`fse estimate IN... -o OUTDIR [-c CONFIG] [--workers N | --scheduler ADDRESS]`: a batch on Dask."""
    import logging

    from .. import fleet
    from ..fleet.cluster import require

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
    from ..report import trends

    paths = trends.write_trends(args.table, args.output, overwrite=args.overwrite, progress=args.progress)
    print('wrote ' + ', '.join(str(p) for p in paths))
    return 0



def cmd_report(args: argparse.Namespace) -> int:
    """`fse report OUTPUT_BAG [--input IN] -o REPORT`."""
    from pathlib import Path

    from .. import bagio, params, pipeline, report

    settings = params.load_settings(args.config, args.sets)  # topic names (defaults, or a config's)
    if args.input and not Path(args.input).exists():
        raise BagError(f'{args.input}: no such bag (--input: the input bag of the estimate)')
    inputs = [args.bag, *(pipeline.input_paths(args.input) if args.input else [])]
    report.check_target(args.output, overwrite=args.overwrite, pdf=args.pdf, inputs=inputs)
    task = args.progress.task(f'reading {args.bag}', 'messages')
    outputs = bagio.read_output(args.bag, settings.topics, progress=task.update,
                                max_bad_fraction=settings.estimator.repair.max_bad_fraction)
    task.close()
    record, truth = None, None
    from .. import importers

    if args.input and importers.is_log(args.input):  # the log's own topics and sources, as the estimate had
        if not args.config:
            from .. import autoconfig

            base = ('generated config', autoconfig.for_input(args.input).values())
            settings = params.load_settings(None, args.sets, {'input_bag': args.input}, base=base)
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
    from .. import bagio, export, params

    settings = params.load_settings(args.config, args.sets)  # topic names (defaults, or a config's)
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
    from .. import autoconfig, bagio, config_suggestion, importers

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
    name, reason = config_suggestion.suggest_config(info)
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
    from .. import importers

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
    from ..sim import flight as simulate

    flight = simulate.simulate(scenario, seed, duration=duration)
    simulate.write_simulation(output, flight, storage=storage, overwrite=overwrite)


def cmd_demo(args: argparse.Namespace) -> int:
    """`fse demo [-o DIR]`: simulate XV-5 (seed 0), estimate with the shipped config, print the table."""
    import logging
    from pathlib import Path

    from .. import params, pipeline

    root = Path(args.output)
    bag_in, bag_out = root / 'input', root / 'output'
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f'{root}: cannot create the demo folder: {err.strerror or err}') from err
    log = logging.getLogger('flight_state_estimator')
    log.info('simulating the XV-5 transition (seed 0) into %s', bag_in)
    _simulate('xv5_transition', 0, str(bag_in), 'mcap', overwrite=True)
    settings = params.load_settings('xv5_transition', overrides={
        'input_bag': str(bag_in), 'output_bag': str(bag_out), 'report': str(root / 'report.html'),
        'overwrite': True})
    log.info('estimating with the shipped config xv5_transition')
    result = pipeline.run(settings, args.progress)
    print(pipeline.parameter_table(result, pipeline.load_truth(bag_in)))
    return status_line(result)


def cmd_config(args: argparse.Namespace) -> int:
    """`fse config [-c CONFIG] [--set K=V]... | --keys | --list`."""
    from .. import params

    if args.keys:
        print(params.schema_markdown())
        return 0
    if args.list:
        for name, path in params.shipped_configs().items():
            print(f'{name}\t{path}')
        return 0
    layers = []
    if args.config:
        path = params.resolve_config(args.config)
        layers.append((str(path), params.read_params_file(path)))
    if args.sets:
        layers.append(('--set', params.parse_set(args.sets)))
    print(params.to_params_yaml(params.validate(layers)), end='')
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """`fse replay [OUTPUT_BAG] [--input BAG] [--rate R] [--loop] [--start S]`: imports rclpy now."""
    from .. import replay

    return replay.run(args, args.ros_args)

