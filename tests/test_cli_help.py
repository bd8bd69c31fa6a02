"""`--help` at the terminal's width, and every `flysquirrel ...` line of the README parses."""

import re
import shlex
from pathlib import Path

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


def test_the_description_wraps_as_tyro_reads_it():
    from flysquirrel.cli import _fit

    # tyro joins a line starting with a letter to the previous one: the docstring's two lines are one paragraph,
    # wrapped at 16 with each continuation indented by a space (so tyro keeps the break); "- " starts its own line
    text = "Alpha beta gamma delta.\n    More words.\n\n    - a list item"
    assert _fit(text, 16) == "Alpha beta gamma\n delta. More\n words.\n\n- a list item"


def test_an_error_stays_one_line_at_a_narrow_terminal(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "40")
    assert main(["fly", "--durtion", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "did you mean `--duration`?" in err, err


ROOT = Path(__file__).resolve().parents[1]
PLACEHOLDERS = {"T": "2.3", "N": "4", "S": "0", "DIR": "runs/x", "RUN": "runs/x", "SPEC": "folded", "FILE": "f.csv",
                "NAME": "mine", "PY": "python3", "...": ""}
"""The README's placeholders, each replaced by a value of its flag's type (`...`: more of the same, dropped)."""


def _variants(span: str) -> list[str]:
    """A README command with its notation expanded: `[optional]` kept (every flag is parsed), `a\\|b` one command
    per alternative, placeholders replaced (PLACEHOLDERS)."""
    line = re.sub(r"[\[\]]", " ", span.replace("\n", " "))
    words = [PLACEHOLDERS.get(w.removesuffix("..."), w.removesuffix("...")) for w in line.split()]
    inside = r"(?<=[=:])(T|N|S|DIR|FILE|NAME|SPEC)\b|^(DIR|RUN)(?=/)"  # policy:FILE, DIR/config.json
    line = " ".join(re.sub(inside, lambda m: PLACEHOLDERS[m.group(0)], w) for w in words if w)
    # a run folder's config.json read by --config: examples/config.yaml stands in (same kind of file, one that exists)
    line = re.sub(r"--config runs/x/\S+", "--config examples/config.yaml", line)
    alternation = re.search(r"\S*\\\|\S*", line)
    if alternation is None:
        return [line]
    prefix = re.match(r"(.*?)([^\s=:]*)$", alternation.group(0).split("\\|")[0])
    stem = prefix.group(1) if prefix else ""
    first, *rest = alternation.group(0).split("\\|")
    choices = [first, *(stem + r for r in rest)]
    return [v for c in choices for v in _variants(line.replace(alternation.group(0), c, 1))]


def readme_commands() -> list[str]:
    """Every `flysquirrel ...` of the README (code spans and fenced blocks), expanded (_variants)."""
    text = (ROOT / "README.md").read_text()
    spans = re.findall(r"`(flysquirrel [^`]+)`", text)
    for block in re.findall(r"```(?:bash|sh|console)?\n(.*?)```", text, flags=re.S):
        spans += [line.split(" #")[0] for line in block.replace("\\\n", " ").splitlines()
                  if line.startswith("flysquirrel ")]
    # `flysquirrel ...`, `flysquirrel bench ...`: the command family, not a command line
    return [v for span in spans if not re.fullmatch(r"flysquirrel( \w+)? \.\.\.", span.strip())
            for v in _variants(span)]


def test_the_readme_notation_expands():
    assert _variants("flysquirrel fly --wings folded\\|open [--out DIR]") == [
        "flysquirrel fly --wings folded --out runs/x", "flysquirrel fly --wings open --out runs/x"]
    assert _variants("flysquirrel bench sim\\|gym") == ["flysquirrel bench sim", "flysquirrel bench gym"]


@pytest.mark.parametrize("line", readme_commands())
def test_every_readme_command_parses(line, monkeypatch):
    # the parse only (tyro builds the command's arguments; nothing runs): flags, values and their types
    from flysquirrel.cli import _find, _parse

    monkeypatch.chdir(ROOT)  # a --config FILE of the README is the repository's
    cmd, rest, error = _find(shlex.split(line)[1:])
    assert cmd is not None, error
    _parse(cmd, rest)
