"""The plan of a batch: which flights, where each goes, what OUTDIR already holds. Client side only.

Inputs are paths, glob patterns (``logs/**/*.mcap``, expanded here, also on fsspec URLs) and list
files (``--from-list FILE``: one input per line, ``#`` comments; a ``.csv`` list has a header with
``path`` and optionally ``vehicle``). A glob keeps what looks like a flight: rosbag2 folders (a file
inside one stands for its folder) and files ending in ``LOG_SUFFIXES``. Flight ``IN`` is written to
``OUTDIR/<stem of IN>_estimate``; the stem is the flight's key in the table.

What OUTDIR holds is laid out in ``layout`` (the table, the staging and journal folders; the table
is written when a batch ends). ``check_outputs`` holds every rule about the output paths, in
one place, on the rules of ``outputs`` (every output's path resolved; none on, inside or around an
input or another output; only our own replaced); ``targets`` are what the batch claims
(``outputs.Claim``: one lock per output, held by the client for the whole batch).
"""

from __future__ import annotations

import csv
import datetime
import glob
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import outputs as output_files
from .. import params
from ..errors import BagError, ConfigError
from ..pipeline import input_paths
from . import table
from .identity import is_url, settings_digest
from .layout import CSV_NAME, TABLE_NAME, staging_dir

__all__ = ['ESTIMATED', 'GENERATED', 'LOG_SUFFIXES', 'Batch', 'FleetPlan', 'FlightJob', 'check_outputs',
           'expand_inputs', 'output_for', 'plan', 'stem', 'targets']

#: The ``config`` column of a flight estimated with the config generated from its input (no -c).
GENERATED = '(generated)'
#: File endings a glob keeps (besides rosbag2 folders): bags, PX4 ULog, ArduPilot DataFlash.
LOG_SUFFIXES = ('.mcap', '.db3', '.bag', '.ulg', '.bin')
#: Statuses of a flight whose estimate was written (the rest: 'failed').
ESTIMATED = ('converged', 'not_converged', 'diverged', 'poor_fit')
_STEM_SUFFIXES = ('.mcap', '.db3', '.bag', '.ulg', '.bin', '.log')
_GLOB = re.compile(r'[*?[]')


@dataclass(frozen=True)
class FlightJob:
    """One flight: input (absolute path or URL), key (stem), output bag path, vehicle of a list file."""

    input: str
    flight: str
    output: str
    vehicle: str | None = None


@dataclass(frozen=True)
class Batch:
    """What every flight of a batch shares; sent to the workers with each flight.

    values: the validated flat configuration (the workers need no config file); settings_sha256: its
    digest (``identity.settings_digest``); batch: the batch id (its UTC start, ISO 8601, microseconds).
    generated: no -c: each flight uses the config generated from its input (``autoconfig``, on the
    worker) with ``sets`` and ``storage`` on top; ``values`` are then the defaults with them.
    """

    out_dir: str
    values: Mapping[str, Any]
    settings_sha256: str
    config: str
    batch: str
    verbosity: int = 0
    generated: bool = False
    sets: tuple[str, ...] = ()
    storage: str | None = None


@dataclass
class FleetPlan:
    """What to run, the rows OUTDIR already holds (table and journal) by flight, what the output rules
    need again under the claim: ``overwrite`` and the list file read (``inputs``)."""

    jobs: tuple[FlightJob, ...]
    batch: Batch
    previous: dict[str, dict] = field(default_factory=dict)
    overwrite: bool = False
    inputs: tuple[str, ...] = ()

    def done(self) -> dict[str, str]:
        """Input sha256 -> output bag of the flights already estimated with these settings."""
        return {row['input_sha256']: row['output'] for row in self.previous.values()
                if row.get('settings_sha256') == self.batch.settings_sha256 and row.get('status') in ESTIMATED
                and row.get('output') and row.get('input_sha256')}


def stem(name: str) -> str:
    """The stem of a bag file, log or rosbag2 folder (path or URL): ``logs/a.mcap`` -> ``a``."""
    base = name.rstrip('/\\').replace('\\', '/').rsplit('/', 1)[-1].split('?', 1)[0] or name
    for suffix in _STEM_SUFFIXES:
        if base.lower().endswith(suffix) and len(base) > len(suffix):
            return base[: -len(suffix)]
    return base


def output_for(input_name: str, out_dir: str | Path) -> Path:
    """``OUTDIR/<stem>_estimate``."""
    return Path(out_dir) / f'{stem(input_name)}_estimate'


def expand_inputs(names: Sequence[str], list_file: str | None = None) -> list[tuple[str, str | None]]:
    """(input, vehicle from the list file or None) for every path, glob and list-file line, in order.

    Local paths become absolute; duplicates are dropped. BagError for a glob that matches nothing,
    missing paths and an unreadable list file.
    """
    given: list[tuple[str, str | None]] = [(n, None) for n in names]
    if list_file:
        given += _read_list(list_file)
    out: dict[str, str | None] = {}
    missing = []
    for name, vehicle in given:
        matches = _glob(name) if _GLOB.search(name) and not Path(name).exists() else [name]
        if not matches:
            raise BagError(f'{name}: the pattern matches no log (rosbag2 folders, {", ".join(LOG_SUFFIXES)})')
        for match in matches:
            if not is_url(match):
                if not Path(match).exists():
                    missing.append(match)
                    continue
                match = os.path.abspath(match)
            if match not in out or vehicle:
                out[match] = vehicle
    if missing:
        raise BagError(f'{", ".join(missing[:5])}{" ..." if len(missing) > 5 else ""}: no such bag or log '
                       '(give rosbag2 folders, .mcap, .db3, ROS 1 .bag, PX4 .ulg, ArduPilot .bin / .log)')
    if not out:
        raise ConfigError('no input: give IN paths or patterns, or --from-list FILE')
    return list(out.items())


def _read_list(list_file: str) -> list[tuple[str, str | None]]:
    """The inputs of a list file; relative paths are relative to the list file's folder."""
    path = Path(list_file)
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as err:
        raise BagError(f'{list_file}: cannot read the list of inputs: {err}') from err

    def place(name: str) -> str:
        return name if is_url(name) or os.path.isabs(name) else str(path.parent / name)

    if path.suffix.lower() != '.csv':
        lines = (line.strip() for line in text.splitlines())
        return [(place(line), None) for line in lines if line and not line.startswith('#')]
    rows = list(csv.DictReader(line for line in text.splitlines() if not line.startswith('#')))
    if rows and 'path' not in rows[0]:
        raise ConfigError(f'{list_file}: a .csv list needs a header with a "path" column (and optionally '
                          f'"vehicle"), got {", ".join(rows[0])}')
    return [(place(r['path'].strip()), (r.get('vehicle') or '').strip() or None) for r in rows
            if (r.get('path') or '').strip()]


def _glob(pattern: str) -> list[str]:
    """Matches of a pattern that look like flights: rosbag2 folders and ``LOG_SUFFIXES`` files."""
    if is_url(pattern):
        import fsspec  # optional (the fleet extra): only URL inputs need it

        fs, root = fsspec.core.url_to_fs(pattern)
        return sorted(fs.unstrip_protocol(p) for p in fs.glob(root) if p.lower().endswith(LOG_SUFFIXES))
    found: dict[str, None] = {}
    for match in sorted(glob.glob(pattern, recursive=True)):
        path = Path(match)
        if path.is_file() and (path.parent / 'metadata.yaml').is_file():
            path = path.parent  # a file of a rosbag2 folder: the folder is the bag
        if (path / 'metadata.yaml').is_file() or (path.is_file() and path.suffix.lower() in LOG_SUFFIXES):
            found[str(path)] = None
    return list(found)


def plan(inputs: Sequence[str], out_dir: str | None, config_name: str | None, sets: Sequence[str], *,
         storage: str | None = None, overwrite: bool = False, list_file: str | None = None,
         verbosity: int = 0) -> FleetPlan:
    """Check the call and lay out the batch: ConfigError / BagError naming what is wrong, before any work.

    The settings are validated once here; OUTDIR is created; the rows it already holds are read. Without
    ``config_name`` each flight's config is generated from its input on its worker (``Batch.generated``).
    """
    if not out_dir:
        raise ConfigError('with several inputs (or --workers, --scheduler) give -o OUTDIR: the folder the '
                          'outputs and flights.parquet go to (OUTDIR/<input stem>_estimate)')
    if is_url(out_dir):
        raise ConfigError(f'{out_dir}: OUTDIR must be a path that the workers and this machine share (a '
                          'shared file system); URLs are read as inputs only')
    overrides: dict[str, object] = {'output_bag': ''}
    if storage is not None:
        overrides['output_storage'] = storage
    settings = params.load_settings(config_name, list(sets), overrides)  # a bad config fails here, once
    names = expand_inputs(inputs, list_file)
    generated = not config_name
    if not generated:
        params.check_runnable(settings, need_input_bag=False)  # a generated config is checked per flight
    jobs = tuple(FlightJob(name, stem(name), str(Path(os.path.abspath(out_dir)) / f'{stem(name)}_estimate'),
                           vehicle) for name, vehicle in names)
    root = Path(out_dir)
    if root.exists() and not root.is_dir():
        raise BagError(f'{root}: not a folder (-o OUTDIR with several inputs)')
    values = dict(settings.values, input_bag='', output_bag='', overwrite=False, report='')
    digest = settings_digest({**values, 'generated_config': True} if generated else values)
    previous = table.previous_rows(root)
    read = (list_file,) if list_file else ()
    check_outputs(jobs, root, previous, digest, overwrite=overwrite, inputs=read)
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise BagError(f'{root}: cannot create the output folder: {err.strerror or err}') from err
    started = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%dT%H:%M:%S.%fZ')
    batch = Batch(str(root.resolve()), values, digest, GENERATED if generated else str(config_name),
                  started, verbosity, generated, tuple(sets) if generated else (), storage)
    return FleetPlan(jobs, batch, previous, overwrite, read)


def targets(jobs: Sequence[FlightJob], out_dir: str | Path) -> list[output_files.Target]:
    """Every output of a batch as an ``outputs.Target``: each flight's bag, the table's two files."""
    root = Path(out_dir)
    return ([output_files.target(output_files.BAG, job.output) for job in jobs]
            + [output_files.target(output_files.TABLE, root / name) for name in (TABLE_NAME, CSV_NAME)])


def check_outputs(jobs: Sequence[FlightJob], out_dir: Path, previous: Mapping[str, Mapping[str, Any]],
                  settings_sha256: str, *, overwrite: bool, inputs: Sequence[str] = ()) -> None:
    """Every rule about where the outputs go (BagError / ConfigError naming the path), before any work.

    Stems are unique in a batch. ``outputs.check_relations`` over the resolved paths: no output (a
    flight's bag, the table) equal to, inside or containing any input of the batch (the truth file
    beside a simulated one, the list file ``inputs``) or another output. An existing output bag, or a
    row of OUTDIR's table under the same flight name, may be replaced only when it is this flight's own
    (same input, or an input that is no longer where the row says: moved; estimated with the same
    settings ``settings_sha256``), when a worker died writing it (its staging folder is left), or with
    ``overwrite``; and, in every case, only when this tool wrote it (``outputs.is_ours``). The table's
    files are replaced only when they are ours too.
    """
    seen: dict[str, FlightJob] = {}
    for job in jobs:
        if job.flight in seen:
            raise ConfigError(f'{seen[job.flight].input} and {job.input} would both be written to '
                              f'{job.output}: rename one or estimate them into different folders')
        seen[job.flight] = job
    read = [path for job in jobs if not is_url(job.input) for path in input_paths(job.input)]
    planned = targets(jobs, out_dir)
    output_files.check_relations([*read, *inputs], planned)
    for job, target in zip(jobs, planned, strict=False):
        _check_flight_output(job, target, out_dir, previous.get(job.flight), settings_sha256, overwrite)
    _check_table(planned[-2:], out_dir)


def _check_flight_output(job: FlightJob, target: output_files.Target, out_dir: Path,
                         row: Mapping[str, Any] | None, settings_sha256: str, overwrite: bool) -> None:
    """The rules of one flight's output bag (see ``check_outputs``)."""
    exists = target.path.exists() or target.path.is_symlink()
    if not overwrite:
        if row is not None and row.get('input') != job.input and _still_there(row.get('input')):
            raise BagError(f'{job.output}: OUTDIR already holds flight {job.flight} from {row.get("input")}; '
                           'estimate into another OUTDIR or pass --overwrite to replace it')
        other_settings = row is not None and row.get('settings_sha256') != settings_sha256
        if other_settings and row is not None and row.get('status') in ESTIMATED:
            raise BagError(f'{job.output}: holds the estimate of {job.input} with other settings; pass '
                           '--overwrite to replace it, or estimate into another OUTDIR to keep both')
    if not exists:
        return
    own = overwrite or row is not None or staging_dir(out_dir, job.flight).exists()
    # outputs' own rule: without leave to replace, "exists already"; with it, only when ours
    output_files.check_plan((), [target], overwrite=own)


def _check_table(files: Sequence[output_files.Target], out_dir: Path) -> None:
    """flights.parquet is ours when it reads as a table (``table.previous_rows`` read it); a flights.csv
    is replaced only beside it: alone, it is someone else's file."""
    parquet, csv_file = files
    if csv_file.path.exists() and not parquet.path.exists():
        raise BagError(f'{csv_file.given}: exists and is not the table of an fse batch (no {TABLE_NAME} '
                       'beside it); a batch writes both: remove it yourself or choose another OUTDIR')
    for t in files:
        if t.path.is_symlink() or (t.path.exists() and not t.path.is_file()):
            raise BagError(f'{t.given}: not a file fse wrote (a folder or a symbolic link); remove it '
                           'yourself or choose another OUTDIR')


def _still_there(name: str | None) -> bool:
    """An earlier input still at its place (a URL counts as there): not this flight, moved."""
    if not name:
        return False
    return is_url(name) or os.path.exists(name)
