"""The command line frame: help for every command, errors, exit codes."""

from __future__ import annotations

import os

import pytest

from sparsemocap.cli import build_parser, main


def _subcommands() -> dict:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return dict(action.choices)


def test_expected_commands_exist() -> None:
    assert {"simulate", "build-db", "info"} <= set(_subcommands())


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_every_option_has_help(name: str) -> None:
    sub = _subcommands()[name]
    assert sub.description, f"{name} has no description"
    for action in sub._actions:
        if action.dest != "help":
            assert action.help, f"{name}: option {action.option_strings or action.dest} has no help"


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 2
    assert "commands" in capsys.readouterr().out


def test_info_on_missing_database(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path / "absent")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_info_on_a_file_says_what_it_is(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 13, item 9: ``info`` on an existing file said "does not exist"."""
    notes = tmp_path / "notes.txt"
    notes.write_text("x")
    assert main(["info", str(notes)]) == 1
    err = capsys.readouterr().err
    assert err == f"sparsemocap info: error: {notes}: is a regular file, not a database directory\n"
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    assert main(["info", str(fifo)]) == 1
    assert "is a FIFO (named pipe), not a database directory" in capsys.readouterr().err
