"""One entry point, `flysquirrel`; its subcommands are the pipeline stages.

Each command is a frozen dataclass of arguments in `flysquirrel/commands/<stage>.py` (its docstring's
first line is the description in `flysquirrel --help`, its fields' docstrings the `--help` of the command)
and a runner; tyro turns the dataclass into flags. Two flags set the defaults the others override:
`--preset NAME` (pretrain, train: the preset's config) and `--config FILE` (the flight config).

Every error a user can fix - an unknown command or flag, a bad value, a bad file, an output path that cannot
be written - is one line on stderr and exit code 2, tyro's own parse errors included (rendered from its
message, with its "did you mean"). A simulation that reaches a non-finite state is one line and exit code 3.
`--debug` (anywhere) or FLYSQUIRREL_DEBUG=1 shows the traceback instead.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import io
import os
import re
import shutil
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import tyro

from flysquirrel.commands import (
    bench,
    calibrate,
    demos,
    evaluate,
    experiment,
    export,
    fly,
    media,
    oracle,
    pretrain,
    reproduce,
    train,
    wing,
)
from flysquirrel.config import PRESETS
from flysquirrel.config.files import flight_config_from_file
from flysquirrel.config.limits import check_command
from flysquirrel.errors import SimulationError, UserError
from flysquirrel.io import is_disk_full

PROG = "flysquirrel"


@dataclass(frozen=True)
class Command:
    path: tuple[str, ...]
    args: type
    run: Callable[[object], int | None]

    @property
    def name(self) -> str:
        return " ".join(self.path)

    @property
    def description(self) -> str:
        return (self.args.__doc__ or "").strip().splitlines()[0]


COMMANDS = (
    Command(("wing",), wing.WingArgs, wing.run),
    Command(("fly",), fly.FlyArgs, fly.run),
    Command(("calibrate",), calibrate.CalibrateArgs, calibrate.run),
    Command(("demos", "generate"), demos.GenerateArgs, demos.run_generate),
    Command(("demos", "import"), demos.ImportArgs, demos.run_import),
    Command(("demos", "augment"), demos.AugmentArgs, demos.run_augment),
    Command(("demos", "show"), demos.ShowArgs, demos.run_show),
    Command(("demos", "export"), demos.ExportArgs, demos.run_export),
    Command(("pretrain",), pretrain.PretrainArgs, pretrain.run),
    Command(("train",), train.TrainArgs, train.run),
    Command(("evaluate",), evaluate.EvaluateArgs, evaluate.run),
    Command(("export",), export.ExportArgs, export.run),
    Command(("oracle",), oracle.OracleArgs, oracle.run),
    Command(("experiment",), experiment.ExperimentArgs, experiment.run),
    Command(("reproduce",), reproduce.ReproduceArgs, reproduce.run),
    Command(("report",), reproduce.ReportArgs, reproduce.run_report),
    Command(("animate",), media.AnimateArgs, media.run_animate),
    Command(("replay",), media.ReplayArgs, media.run_replay),
    Command(("bench", "sim"), bench.BenchSimArgs, bench.run_sim),
    Command(("bench", "accuracy"), bench.BenchAccuracyArgs, bench.run_accuracy),
    Command(("bench", "compare"), bench.BenchCompareArgs, bench.run_compare),
    Command(("bench", "rollout"), bench.BenchRolloutArgs, bench.run_rollout),
    Command(("bench", "train"), bench.BenchTrainArgs, bench.run_train),
    Command(("bench", "pretrain"), bench.BenchPretrainArgs, bench.run_pretrain),
    Command(("bench", "policy"), bench.BenchPolicyArgs, bench.run_policy),
    Command(("bench", "gym"), bench.BenchGymArgs, bench.run_gym),
)
GROUPS = {"demos": "The demonstration dataset: generate, import, augment, show, export.",
          "bench": "Benchmarks: sim, accuracy, compare, rollout, train, pretrain, policy, gym."}


def version() -> str:
    try:
        return metadata.version("flysquirrel")
    except metadata.PackageNotFoundError:
        return "unknown"


def usage(prefix: tuple[str, ...] = ()) -> str:
    """The command list (of a group, with prefix) with one-line descriptions."""
    rows, seen = [], set()
    for c in COMMANDS:
        if c.path[: len(prefix)] != prefix:
            continue
        head = c.path[len(prefix)]
        if len(c.path) > len(prefix) + 1:
            if head not in seen:
                seen.add(head)
                rows.append((head, GROUPS[head]))
        else:
            rows.append((head, c.description))
    width = max(len(r[0]) for r in rows)
    name = " ".join((PROG, *prefix))
    lines = [f"usage: {name} COMMAND [FLAGS]   (`{name} COMMAND --help` for its flags)", "", "commands:"]
    lines += [f"  {head:<{width}}  {text}" for head, text in rows]
    if not prefix:
        lines += ["", "Flying-squirrel drone with foldable wings (Kang, Lee, Han, IROS 2023), in simulation.",
                  f"{PROG} {version()}",
                  "Errors are one line (exit 2: bad input, 3: a diverged simulation); --debug or FLYSQUIRREL_DEBUG=1 "
                  "shows the traceback."]
    return "\n".join(lines)


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _find(argv: list[str]) -> tuple[Command | None, list[str], str | None]:
    """(command, its flags, None) or (None, [], error message / '' for a help request that was printed)."""
    head = argv[0]
    groups = {c.path[0] for c in COMMANDS if len(c.path) > 1}
    names = sorted({c.path[0] for c in COMMANDS})
    if head in groups:
        subs = [c.path[1] for c in COMMANDS if c.path[0] == head]
        if len(argv) < 2:
            return None, [], f"missing {head} command ({', '.join(subs)}); see `{PROG} {head} --help`"
        if argv[1] in ("-h", "--help"):
            print(usage((head,)))
            return None, [], ""
        match = next((c for c in COMMANDS if c.path == (head, argv[1])), None)
        if match is None:
            return None, [], _unknown(f"{head} command", argv[1], subs, f"{PROG} {head} --help")
        return match, argv[2:], None
    match = next((c for c in COMMANDS if c.path == (head,)), None)
    if match is None:
        return None, [], _unknown("command", head, names, f"{PROG} --help")
    rest = argv[1:]
    flag = POSITIONAL_FLAG.get(match.path)
    if flag and rest and not rest[0].startswith("-"):  # `experiment generalist` = `experiment --which generalist`
        rest = [flag, *rest]
    return match, rest, None


POSITIONAL_FLAG = {("experiment",): "--which"}
"""Commands whose first bare word is the value of a flag."""


def _unknown(what: str, given: str, choices: list[str], helpcmd: str) -> str:
    close = difflib.get_close_matches(given, choices, n=1)
    hint = f" (did you mean `{close[0]}`?)" if close else f" (one of {', '.join(choices)})"
    return f"unknown {what} {given!r}{hint}; see `{helpcmd}`"


def _flag_value(argv: list[str], flag: str) -> str | None:
    """The value of `--flag VALUE` / `--flag=VALUE` in argv (the last one wins, as in the parser), or None."""
    value = None
    for i, a in enumerate(argv):
        if a == flag and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith(flag + "="):
            value = a.split("=", 1)[1]
    return value


def _defaults(cmd: Command, argv: list[str]):
    """The default instance the flags are parsed over: the preset's settings and the --config file's."""
    fields = {f.name for f in dataclasses.fields(cmd.args)}
    config = _flag_value(argv, "--config") if "config" in fields else None
    preset = _flag_value(argv, "--preset") if "preset" in fields else None
    if preset is not None and preset not in PRESETS:
        raise UserError(f"unknown --preset {preset!r} (one of {', '.join(PRESETS)}); see `{PROG} {cmd.name} --help`")
    if hasattr(cmd.args, "defaults"):
        return cmd.args.defaults(preset or "default", Path(config) if config else None)
    if config is None:
        return None
    required = {f.name: tyro.MISSING for f in dataclasses.fields(cmd.args)
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    return cmd.args(**required, flight=flight_config_from_file(Path(config)))


def _parse(cmd: Command, argv: list[str]):
    """tyro's parse of the command's flags; its error box is turned into one line (UserError)."""
    default = _defaults(cmd, argv)
    captured, columns = io.StringIO(), os.environ.get("COLUMNS")
    if not _wants_help(argv):  # help at the terminal's width; an error box as one message per line
        os.environ["COLUMNS"] = "1000"  # tyro wraps at the terminal width
    try:
        with contextlib.redirect_stderr(captured):
            return tyro.cli(cmd.args, args=argv, prog=f"{PROG} {cmd.name}", default=default,
                            description=_fit(cmd.args.__doc__ or "", shutil.get_terminal_size().columns))
    except SystemExit as exc:
        if exc.code in (0, None):
            raise
        raise UserError(_one_line(captured.getvalue(), cmd)) from None
    finally:
        os.environ.pop("COLUMNS") if columns is None else os.environ.__setitem__("COLUMNS", columns)


def _fit(text: str, width: int) -> str:
    """The command's description wrapped at `width` (tyro wraps its boxes, not the description above them). tyro
    joins a line to the one before unless it starts with a non-letter, so each wrapped line after the first is
    indented by one space: tyro keeps it, and the terminal shows a hanging indent."""
    lines: list[str] = []  # tyro's logical lines: a blank line or a non-letter start begins a new one
    for raw in textwrap.dedent(text).strip().splitlines():
        row = raw.strip()
        if not row or not lines or not lines[-1] or not row[0].isalpha():
            lines.append(row)
        else:
            lines[-1] += " " + row
    return "\n".join(textwrap.fill(line, width, subsequent_indent=" ") if line else "" for line in lines)


def _wants_help(argv: list[str]) -> bool:
    """Whether the flags ask for help (tyro prints it and exits 0): `-h` / `--help` before any `--`."""
    flags = argv[: argv.index("--")] if "--" in argv else argv
    return "-h" in flags or "--help" in flags


def _one_line(box: str, cmd: Command) -> str:
    """tyro's error box (unicode on a terminal, ASCII otherwise) -> 'message (did you mean `--flag`?); see
    `flysquirrel CMD --help`'."""
    rows = []
    for line in box.splitlines():
        if re.fullmatch(r"[\s│|╭╮╰╯─+\-]*", line):
            continue  # a separator
        row = re.sub(r"^\s*[╭+][─\-]+\s*|\s*[─\-]+[╮+]\s*$", "", line)  # the top border holds the title
        row = re.sub(r"^\s*[│|]\s?|\s?[│|]\s*$", "", row).strip()
        if row and not row.startswith(("For full helptext", "Argument helptext")) and not row.endswith("--help"):
            rows.append(row)
    title, message = (rows + ["", ""])[:2]
    hint = ""
    if title.startswith("Required options"):
        flags = [r.split()[0] for r in rows[2:] if r.startswith("-")]
        message = f"missing required {' '.join(flags) or 'arguments'}"
    elif not message or message.startswith("Perhaps you meant"):
        message = title
    if "Perhaps you meant:" in rows:
        after = rows[rows.index("Perhaps you meant:") + 1:]
        if after and after[0].startswith("-"):
            hint = f" (did you mean `{after[0].split()[0]}`?)"
    return f"{message.rstrip('.') or 'invalid arguments'}{hint}; see `{PROG} {cmd.name} --help`"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv or os.environ.get("FLYSQUIRREL_DEBUG", "") not in ("", "0")
    argv = [a for a in argv if a != "--debug"]  # a flag of every command, anywhere on the line
    if not argv:
        names = ", ".join(sorted({c.path[0] for c in COMMANDS}))
        return _fail(f"missing command ({names}); see `{PROG} --help`")
    if argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(f"{PROG} {version()}")
        return 0
    cmd, rest, error = _find(argv)
    if cmd is None:
        return 0 if error == "" else _fail(error)
    try:
        args = _parse(cmd, rest)
        check_command(args)  # devices, sizes, durations: before anything is built
        return int(cmd.run(args) or 0)
    except UserError as exc:
        if debug:
            raise
        return _fail(_first_line(exc))
    except SimulationError as exc:  # the config is valid but the flight diverged: exit 3, not bad usage
        if debug:
            raise
        print(f"error: {_first_line(exc)} (FLYSQUIRREL_DEBUG=1 or --debug for the traceback)", file=sys.stderr)
        return SIMULATION_EXIT
    except OSError as exc:  # an output path that is a file, a read-only folder, a full disk
        if debug:
            raise
        where = getattr(exc, "filename", None) or "a file"
        if is_disk_full(exc):
            return _fail(f"{where}: no space left on device; free some space and rerun")
        return _fail(f"{where}: {exc.strerror or type(exc).__name__}; pick another --out or fix its permissions")
    except Exception as exc:  # a write outside io.atomic_path (a log line, TensorBoard) on a full disk
        if not is_disk_full(exc):
            raise
        where = getattr(exc, "filename", None) or "a file"
        return _fail(f"{where}: no space left on device; free some space and rerun")


SIMULATION_EXIT = 3
"""Exit code of a simulation that reached a non-finite state (2: bad input, 1: a bug)."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0][:2000] if text else type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
