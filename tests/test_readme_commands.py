"""The README's command table and the commands' ``--help`` agree: every command it lists exists, and every option it
shows for a command is one that command accepts."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from easnet_search.cli import search as search_cli
from easnet_search.cli.core import COMMANDS, build_parser

README = Path(__file__).resolve().parents[1] / "README.md"
OPTION = re.compile(r"(?<![\w-])(--?[a-zA-Z][\w-]*)")


def _rows() -> list[str]:
    """The command column of each row of the README's command table."""
    rows = []
    for line in README.read_text(encoding="utf-8").splitlines():
        if line.startswith("| `easnet"):
            cells = re.findall(r"`(easnet(?:-search)? [^`]*)`", line.split(" | ")[0])
            rows += [cell.replace("\\|", "|") for cell in cells]
    return rows


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for action in parser._actions for s in action.option_strings}


def _subparser(parser: argparse.ArgumentParser, words: list[str]) -> argparse.ArgumentParser:
    """The (sub-)sub-parser ``words`` name, e.g. ``accuracy-predictor fit``."""
    for word in words:
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not actions or word not in actions[0].choices:
            break
        parser = actions[0].choices[word]
    return parser


def test_the_table_is_read() -> None:
    rows = _rows()
    assert len(rows) >= 10 and any(r.startswith("easnet-search ") for r in rows)
    assert OPTION.findall("easnet latency --arch S [--device DEVICE] -o x") == ["--arch", "--device", "-o"]


@pytest.mark.parametrize("row", _rows())
def test_each_row_names_a_command_and_its_own_options(row: str) -> None:
    words = row.split()
    if words[0] == "easnet-search":
        parser = search_cli.build_search_parser()
    else:
        assert words[1] in COMMANDS, f"README lists `easnet {words[1]}`, which is not a command: {sorted(COMMANDS)}"
        parser = _subparser(build_parser(), words[1:3])
    unknown = [o for o in OPTION.findall(row) if o not in _options(parser)]
    assert not unknown, f"README's `{row}` shows options its command does not accept: {unknown}"


def test_every_command_is_in_the_table() -> None:
    listed = {r.split()[1] for r in _rows() if r.startswith("easnet ")}
    missing = sorted(set(COMMANDS) - listed)
    assert not missing, f"commands missing from README's command table: {missing}"
