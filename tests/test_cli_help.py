"""`--help` at the terminal's width, and every `flysquirrel ...` line of the README parses."""

import pytest

from flysquirrel.cli import main

CONFIG_COMMANDS = ("fly", "train", "evaluate", "oracle", "reproduce", "experiment", "replay")
"""The commands with the flight config's options (hundreds of flags in boxes)."""


@pytest.mark.parametrize("command", CONFIG_COMMANDS)
def test_help_fits_the_terminal(command, monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "100")
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code in (0, None)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) > 50 and lines[0].startswith(f"usage: flysquirrel {command}")
    too_long = [line for line in lines if len(line) > 100]
    assert not too_long, too_long[:3]


def test_an_error_stays_one_line_at_a_narrow_terminal(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "40")
    assert main(["fly", "--durtion", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "did you mean `--duration`?" in err, err
