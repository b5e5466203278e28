"""The docs state facts the code owns: every command and option of `fse` and `replay` is in
docs/usage.md, and every exit code the commands return is in the table of docs/bad-input.md with its
meaning. (The config keys are checked by test_packaging: the key table is generated.)"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from flight_state_estimator import errors, pipeline
from flight_state_estimator.cli.parser import build_parser
from flight_state_estimator.replay_args import replay_parser

DOCS = Path(__file__).resolve().parents[2] / 'docs'
#: Codes of the process itself, not of an error class: interrupted, stdout closed, terminated.
SIGNAL_CODES = (130, 141, 143)


def _options(parser: argparse.ArgumentParser, command: str) -> Iterator[tuple[str, list[str]]]:
    """(command, the option strings of one option) for every option of ``parser`` and its subcommands."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _options(sub, f'{command} {name}')
        elif action.option_strings and '--help' not in action.option_strings:
            yield command, list(action.option_strings)


def _commands(parser: argparse.ArgumentParser, command: str) -> Iterator[str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f'{command} {name}'
                yield from _commands(sub, f'{command} {name}')


def _documented(option: str, text: str) -> bool:
    return re.search(rf'(?<![\w-]){re.escape(option)}(?![\w-])', text) is not None


USAGE = (DOCS / 'usage.md').read_text()


@pytest.mark.parametrize('command', sorted(set(_commands(build_parser(), 'fse'))))
def test_every_command_is_in_the_usage_doc(command):
    assert command in USAGE, f'docs/usage.md does not show `{command}`'


OPTIONS = [*_options(build_parser(), 'fse'), *_options(replay_parser(), 'replay')]


@pytest.mark.parametrize('command, strings', OPTIONS, ids=lambda x: x if isinstance(x, str) else '/'.join(x))
def test_every_option_is_in_the_usage_doc(command, strings):
    assert any(_documented(s, USAGE) for s in strings), f'docs/usage.md does not document {command} {strings}'


def _code_table() -> dict[int, str]:
    text = (DOCS / 'bad-input.md').read_text()
    return {int(code): meaning for code, meaning in re.findall(r'^\| (\d+) \| (.+) \|$', text, re.M)}


def test_every_exit_code_is_in_the_table_with_a_meaning():
    table = _code_table()
    error_codes = {cls.exit_code for cls in vars(errors).values()
                   if isinstance(cls, type) and issubclass(cls, errors.FseError)}
    codes = error_codes | set(pipeline.EXIT_CODES.values()) | set(SIGNAL_CODES)
    missing = sorted(codes - set(table))
    assert not missing, f'docs/bad-input.md lacks exit codes {missing}'
    assert all(table[c].strip(' -') for c in codes)


def test_the_status_codes_say_their_status():
    table = _code_table()
    words = {'converged': 'success', 'not_converged': 'did not converge', 'diverged': 'divergence',
             'poor_fit': 'poor fit'}
    for status, code in pipeline.EXIT_CODES.items():
        assert words[status] in table[code], f'docs/bad-input.md: exit {code} does not say {status}'
