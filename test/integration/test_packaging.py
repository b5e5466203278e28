"""Packaging: package.xml / setup.py / setup.cfg as ament_python wants them, rosdep keys that resolve,
the launch files, a real colcon build, a wheel installed into a fresh venv (also with the lowest
versions setup.py allows: Ubuntu Noble's), and the README agreeing with .ci/run and the config schema.

The colcon and venv tests are slow (builds, a pip install from the package index) but part of the
default run, so CI checks them on every change.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import venv
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from flight_state_estimator import __version__
from flight_state_estimator import params as config
from flight_state_estimator.core.options import PARAMETER_UNITS

ROOT = Path(__file__).resolve().parents[2]
PKG = 'flight_state_estimator'
EXECUTABLES = ('estimator', 'fse', 'replay')
LAUNCH_FILES = {'estimator.launch.py', 'estimator_live.launch.py'}
_IGNORE = shutil.ignore_patterns('.git', '.venv', 'build', 'install', 'log', '__pycache__', '*.egg-info',
                                 '.pytest_cache', '.ruff_cache', '.mypy_cache', 'demo_output', 'dist')


def readme_block(title: str) -> str:
    """The single command line in the README's fenced block that follows the line ``title``."""
    text = (ROOT / 'README.md').read_text()
    match = re.search(re.escape(title) + r'\s*\n```(?:bash|sh)?\n(.+?)\n```', text, re.S)
    assert match, f'README has no code block after {title!r}'
    return match.group(1).strip()


@pytest.fixture(scope='module')
def source_copy(tmp_path_factory) -> Path:
    """A copy of the package source (builds must not litter the checkout, nor crawl .venv)."""
    dest = tmp_path_factory.mktemp('src') / PKG
    shutil.copytree(ROOT, dest, ignore=_IGNORE)
    return dest


def source_modules() -> set[str]:
    paths = (ROOT / PKG).rglob('*.py')
    return {p.relative_to(ROOT).as_posix() for p in paths if '__pycache__' not in p.parts}


# ------------------------------------------------------------------------------------------ fast checks


def test_ci_runs_exactly_the_readme_test_command():
    command = readme_block('Run the tests:')
    ci = (ROOT / '.ci' / 'run').read_text()
    assert f"TEST_COMMAND='{command}'" in ci
    assert 'set -euo pipefail' in ci and 'bash -euo pipefail -c "$TEST_COMMAND"' in ci


def test_readme_demo_command_installs_and_runs_the_demo():
    assert readme_block('Install and run the demo:') == (
        'python3 -m venv .venv && . .venv/bin/activate && pip install -U pip && pip install . && fse demo')


def test_docs_document_every_config_key_parameter_name_and_exit_code():
    text = (ROOT / 'docs' / 'configuration.md').read_text()
    table = re.search(r'<!-- keys:begin[^>]*-->\n(.*?)\n<!-- keys:end -->', text, re.S)
    assert table and table.group(1) == config.schema_markdown(), (
        'docs/configuration.md key table differs from the schema: paste the output of `fse config --keys`')
    for name in PARAMETER_UNITS:
        assert f'`{name}`' in text, f'docs/configuration.md lacks parameter {name}'
    codes = (ROOT / 'docs' / 'bad-input.md').read_text()
    for code in ('| 0 |', '| 2 |', '| 3 |', '| 4 |', '| 5 |', '| 6 |'):
        assert code in codes


def test_readme_is_short_and_links_every_doc():
    text = (ROOT / 'README.md').read_text()
    assert len(text.encode()) < 15_000, 'README over 15 KB: reference material belongs in docs/'
    for doc in sorted((ROOT / 'docs').glob('*.md')):
        assert f'](docs/{doc.name})' in text, f'README does not link docs/{doc.name}'


def test_readme_figures_are_committed_and_small():
    text = (ROOT / 'README.md').read_text()
    images = re.findall(r'!\[[^\]]*\]\(([^)]+)\)', text)
    assert 'docs/xv5_attitude.png' in images  # a figure of the demo flight's report
    for image in images:
        data = (ROOT / image).read_bytes()
        assert data.startswith(b'\x89PNG') and 10_000 < len(data) < 200_000, image


#: rosdep keys that resolve for ROS 2 Jazzy on Ubuntu Noble, as checked in ros/rosdistro (commit 8468e88,
#: 2026-08): ROS packages released in jazzy/distribution.yaml; system keys with an 'ubuntu' entry for
#: noble in rosdep/python.yaml (python3-rosbags-pip: a pip key). python3-lz4 has no key at all.
ROSDEP_KEYS = {
    'rclpy', 'rcl_interfaces', 'launch', 'launch_ros', 'ros2launch', 'sensor_msgs', 'geometry_msgs',
    'nav_msgs', 'diagnostic_msgs', 'std_msgs', 'tf2_msgs', 'std_srvs', 'rosgraph_msgs', 'python3-numpy',
    'python3-scipy', 'python3-yaml', 'python3-matplotlib', 'python3-ruamel.yaml', 'python3-pymap3d',
    'python3-rosbags-pip', 'python3-pymavlink-pip', 'python3-pytest',
}


def test_package_xml_is_format_3_ament_python_with_keys_rosdep_resolves():
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3' and root.findtext('name') == PKG
    assert root.findtext('version') == __version__ and root.findtext('license') == 'Apache-2.0'
    exec_depends = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'rcl_interfaces', 'launch', 'launch_ros', 'sensor_msgs', 'geometry_msgs', 'nav_msgs',
            'diagnostic_msgs', 'std_msgs', 'tf2_msgs', 'std_srvs', 'rosgraph_msgs', 'python3-numpy',
            'python3-scipy', 'python3-yaml', 'python3-matplotlib', 'python3-pymap3d',
            'python3-rosbags-pip'} <= exec_depends
    tags = ('depend', 'build_depend', 'exec_depend', 'test_depend')
    keys = {e.text for tag in tags for e in root.findall(tag)}
    assert keys <= ROSDEP_KEYS, f'no rosdep key for {sorted(keys - ROSDEP_KEYS)} (check ros/rosdistro)'
    assert [e.text for e in root.findall('test_depend')] == ['python3-pytest']
    assert root.find('export').findtext('build_type') == 'ament_python'


def test_the_ros_packages_imported_are_declared():
    """Every ROS package the sources import (and the launch files use) is an exec_depend."""
    declared = {e.text for e in ET.parse(ROOT / 'package.xml').getroot().findall('exec_depend')}
    imported = set()
    for path in [*(ROOT / PKG).rglob('*.py'), *(ROOT / 'launch').glob('*.py')]:
        pattern = r'^\s*(?:from|import) (rclpy|launch_ros|launch|\w+_(?:msgs|srvs|interfaces))\b'
        imported |= set(re.findall(pattern, path.read_text(), re.M))
    imported |= {'tf2_msgs', 'nav_msgs', 'sensor_msgs', 'geometry_msgs'}  # imported by name (bagio types)
    assert imported <= declared, f'not in package.xml: {sorted(imported - declared)}'


def test_license_file_is_the_apache_2_0_text():
    text = (ROOT / 'LICENSE').read_text()
    assert 'Apache License' in text and 'Version 2.0, January 2004' in text
    assert 'END OF TERMS AND CONDITIONS' in text
    assert "license_files=['LICENSE']" in (ROOT / 'setup.py').read_text()


def _setup_requirements() -> dict[str, str]:
    """install_requires of setup.py: distribution name -> specifier."""
    block = re.search(r'install_requires=\[(.*?)\],', (ROOT / 'setup.py').read_text(), re.S).group(1)
    block = re.sub(r'#.*', '', block)  # comments may hold quotes (PX4's)
    out = {}
    for spec in re.findall(r"'([^']+)'", block):
        match = re.match(r'([A-Za-z0-9_.\-]+)(\[[^\]]*\])?\s*([^;]*)', spec)
        out[match.group(1).lower()] = match.group(3).strip()
    return out


def test_install_requires_are_ranges_whose_lower_bounds_are_the_tested_lowest_versions():
    """Every runtime requirement is a range (no exact pin) whose lower bound is in requirements-lowest.txt
    (the versions the lowest-versions venv test installs: Ubuntu Noble's)."""
    lowest = {}
    for line in (ROOT / 'requirements-lowest.txt').read_text().splitlines():
        line = line.split('#')[0].split(';')[0].strip()
        if line:
            name, version = line.split('==')
            lowest[name.lower()] = version
    for name, spec in _setup_requirements().items():
        if name == 'setuptools':
            continue
        assert '==' not in spec and '<' in spec, f'{name}{spec}: give a range'
        low = re.search(r'>=([0-9.]+)', spec).group(1)
        assert lowest[name] == low, f'{name}: lower bound {low}, tested {lowest[name]} (requirements-lowest)'
    noble = {'numpy': '1.26.4', 'scipy': '1.11.4', 'matplotlib': '3.6.3', 'pyyaml': '6.0.1',
             'pymap3d': '3.1.0', 'ruamel.yaml': '0.17.21'}  # packages.ubuntu.com, noble
    assert {name: lowest[name] for name in noble} == noble


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    text = (ROOT / 'setup.cfg').read_text()
    assert '[develop]\nscript_dir=$base/lib/flight_state_estimator' in text
    assert '[install]\ninstall_scripts=$base/lib/flight_state_estimator' in text
    assert (ROOT / 'resource' / PKG).is_file()


def test_setup_py_version_and_entry_points():
    text = (ROOT / 'setup.py').read_text()
    assert f"version='{__version__}'" in text
    assert "'estimator = flight_state_estimator.node:main'" in text
    assert "'fse = flight_state_estimator.cli:main'" in text
    assert "'replay = flight_state_estimator.replay:main'" in text


# ------------------------------------------------------------------------------------------ colcon


@pytest.mark.slow
def test_colcon_build_places_the_executables_for_ros2_run(source_copy, tmp_path):
    env = {**os.environ, 'AMENT_PREFIX_PATH': sys.prefix}
    colcon = shutil.which('colcon') or str(Path(sys.executable).with_name('colcon'))
    install = tmp_path / 'install'
    subprocess.run([colcon, '--log-base', str(tmp_path / 'log'), 'build',
                    '--base-paths', str(source_copy.parent),
                    '--build-base', str(tmp_path / 'build'), '--install-base', str(install)],
                   cwd=tmp_path, env=env, check=True, capture_output=True, text=True, timeout=300)
    prefix = install / PKG
    for exe in EXECUTABLES:
        path = prefix / 'lib' / PKG / exe
        assert path.is_file() and os.access(path, os.X_OK), f'{path} missing'
    share = prefix / 'share' / PKG
    shipped = {p.name for p in (ROOT / 'config').glob('*.yaml')}
    assert {p.name for p in (share / 'config').glob('*.yaml')} == shipped
    assert {p.name for p in (share / 'launch').iterdir()} == LAUNCH_FILES
    assert (share / 'package.xml').is_file()
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PKG).is_file()
    site = next(prefix.glob('lib/python3*/site-packages'))
    installed = {p.relative_to(site).as_posix() for p in (site / PKG).rglob('*.py')}
    assert source_modules() <= installed, 'a subpackage lacks __init__.py?'
    assert (site / PKG / 'py.typed').is_file()
    # the installed executable runs in the colcon layout (setup.bash adds its site-packages)
    script = (f'source {install}/setup.bash && {prefix}/lib/{PKG}/estimator --ros-args -p gravity:=-1; '
              f'echo "rc=$?"; {prefix}/lib/{PKG}/fse config --list')
    proc = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True, timeout=120,
                          cwd='/')
    assert 'rc=2' in proc.stdout and "'gravity' must be a number > 0, got -1" in proc.stdout + proc.stderr
    assert f'xv5_transition\t{share}/config/xv5_transition.yaml' in proc.stdout


# ------------------------------------------------------------------------------------------ pip


@pytest.fixture(scope='module')
def wheel(source_copy, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp('wheel')
    subprocess.run([sys.executable, '-m', 'pip', 'wheel', '--no-deps', '-w', str(out), str(source_copy)],
                   check=True, capture_output=True, text=True, timeout=600)
    return next(out.glob(f'{PKG}-{__version__}-*.whl'))


@pytest.mark.slow
def test_wheel_carries_scripts_configs_and_the_ament_marker(wheel):
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        entry_points = zf.read(f'{PKG}-{__version__}.dist-info/entry_points.txt').decode()
        requires = [line for line in zf.read(f'{PKG}-{__version__}.dist-info/METADATA').decode().splitlines()
                    if line.startswith('Requires-Dist:')]
    data = f'{PKG}-{__version__}.data/data/share'
    assert {f'{data}/{PKG}/config/{n}.yaml' for n in ('xv5_transition', 'wake_vortex', 'gnss_ahrs')} <= names
    assert {f'{data}/{PKG}/package.xml', f'{data}/ament_index/resource_index/packages/{PKG}'} <= names
    assert {f'{data}/{PKG}/launch/{name}' for name in LAUNCH_FILES} <= names
    assert any(n.startswith(f'{PKG}-{__version__}.dist-info/') and n.endswith('LICENSE') for n in names)
    assert 'estimator = flight_state_estimator.node:main' in entry_points
    assert 'fse = flight_state_estimator.cli:main' in entry_points
    assert 'replay = flight_state_estimator.replay:main' in entry_points
    pins = ' '.join(requires)
    assert 'ros-jazzy-rclpy[fastrtps]<8,>=7.1.6' in pins and 'rosbags<0.12,>=0.11.9' in pins
    assert 'ros-jazzy-common-interfaces<6,>=5.3.6' in pins and 'numpy<3,>=1.26.4' in pins
    assert 'matplotlib<4,>=3.6.3' in pins and 'pyarrow<27,>=14.0.2; extra == "parquet"' in pins
    assert source_modules() <= {n for n in names if n.endswith('.py')}
    assert f'{PKG}/py.typed' in names  # PEP 561 marker: mypy reads the installed package's hints


@pytest.mark.slow
def test_fresh_venv_install_puts_both_commands_on_path(wheel, tmp_path):
    env_dir = tmp_path / 'venv'
    venv.create(env_dir, with_pip=True)
    bin_dir = env_dir / 'bin'
    pip = [str(bin_dir / 'python'), '-m', 'pip', 'install', '--quiet', str(wheel),
           '-c', str(ROOT / 'requirements-test.txt')]
    subprocess.run(pip, check=True, capture_output=True, text=True, timeout=900)
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV', 'AMENT_PREFIX_PATH')}
    env['PATH'] = f'{bin_dir}{os.pathsep}{env["PATH"]}'
    for exe in EXECUTABLES:
        assert shutil.which(exe, path=env['PATH']) == str(bin_dir / exe)
    run = {'env': env, 'capture_output': True, 'text': True, 'timeout': 120, 'cwd': tmp_path}
    assert subprocess.run(['fse', '--help'], **run).returncode == 0
    listed = subprocess.run(['fse', 'config', '--list'], **run).stdout
    assert f'xv5_transition\t{env_dir}/share/{PKG}/config/xv5_transition.yaml' in listed
    node = subprocess.run(['estimator', '--ros-args', '-p', 'gravity:=-1'], **run)
    assert node.returncode == 2 and "'gravity' must be a number > 0" in node.stdout + node.stderr
    batch = subprocess.run(['fse', 'estimate', 'a.mcap', 'b.mcap', '-o', 'out', '-c', 'xv5_transition'],
                           **run)
    assert batch.returncode == 1 and batch.stderr.count('\n') == 1  # without the fleet extra: how to get it
    assert 'pip install ".[fleet]"' in batch.stderr


@pytest.mark.slow
def test_the_lowest_versions_run_the_demo_a_ten_minute_gnss_flight_and_multi_source(wheel, tmp_path):
    """Ubuntu Noble's versions (requirements-lowest.txt, the lower bounds of setup.py) in a fresh venv:
    the demo (estimate and report), a 10-minute GNSS + AHRS flight, the multi-source flight and a Parquet
    export all run and converge."""
    env_dir = tmp_path / 'venv'
    venv.create(env_dir, with_pip=True)
    python = str(env_dir / 'bin' / 'python')
    subprocess.run([python, '-m', 'pip', 'install', '--quiet', f'{wheel}[parquet]', '-c',
                    str(ROOT / 'requirements-lowest.txt')], check=True, capture_output=True, text=True,
                   timeout=900)
    probe = ('import importlib.metadata as m; print(" ".join(f"{n}=={m.version(n)}" for n in ("numpy", '
             '"scipy", "matplotlib", "PyYAML", "pymap3d", "ruamel.yaml", "lz4", "rosbags", "pyarrow")))')
    installed = subprocess.run([python, '-c', probe], check=True, capture_output=True, text=True).stdout
    lines = (ROOT / 'requirements-lowest.txt').read_text().splitlines()
    lowest = [line.split(';')[0].strip() for line in lines if line.strip() and not line.startswith('#')]
    installed = installed.split()
    assert set(installed) <= set(lowest), installed
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV', 'AMENT_PREFIX_PATH')}
    env['PATH'] = f'{env_dir / "bin"}{os.pathsep}{env["PATH"]}'

    def fse(*args: str) -> str:
        proc = subprocess.run(['fse', *args, '-q'], env=env, cwd=tmp_path, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, f'fse {" ".join(args)}: {proc.stderr[-2000:]}'
        return proc.stdout

    assert 'converged' in fse('demo', '-o', 'demo')
    fse('simulate', '--scenario', 'long_flight', '--duration', '600', '-o', 'long.mcap')
    assert 'converged' in fse('estimate', 'long.mcap', '-o', 'long_out.mcap', '-c', 'gnss_ahrs')
    fse('simulate', '--scenario', 'multi_source', '-o', 'multi.mcap')
    assert 'converged' in fse('estimate', 'multi.mcap', '-o', 'multi_out.mcap', '-c', 'multi_source')
    fse('export', 'multi_out.mcap', '--format', 'parquet', '-o', 'multi.parquet')
    assert (tmp_path / 'demo' / 'report.html').stat().st_size > 100_000  # the demo's, by matplotlib 3.6
    assert (tmp_path / 'multi_wind.parquet').is_file()
