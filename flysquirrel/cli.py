"""One entry point, `flysquirrel`; subcommands are the pipeline stages (tyro).

Each stage lives in `flysquirrel/commands/<stage>.py` as a frozen dataclass of arguments (its
docstrings are the --help text) and a runner; runners import their heavy modules themselves so
that `--help` stays fast. A `UserError` (bad config, flag or file) prints one line, exit code 2.
"""

from __future__ import annotations

import sys
from typing import Annotated, Union

import tyro

from flysquirrel.commands import (
    bench,
    calibrate,
    demos,
    demos_import,
    evaluate,
    experiment,
    export,
    fly,
    pretrain,
    reproduce,
    train,
    wing,
)
from flysquirrel.errors import UserError

# (command path, args dataclass, runner); a two-word path is a nested subcommand.
COMMANDS = [
    (("wing",), wing.WingArgs, wing.run),
    (("fly",), fly.FlyArgs, fly.run),
    (("calibrate",), calibrate.CalibrateArgs, calibrate.run),
    (("bench",), bench.BenchArgs, bench.run),
    (("demos", "generate"), demos.GenerateArgs, demos.run_generate),
    (("demos", "import"), demos_import.ImportArgs, demos_import.run),
    (("demos", "augment"), demos.AugmentArgs, demos.run_augment),
    (("demos", "show"), demos.ShowArgs, demos.run_show),
    (("pretrain",), pretrain.PretrainArgs, pretrain.run),
    (("train",), train.TrainArgs, train.run),
    (("evaluate",), evaluate.EvaluateArgs, evaluate.run),
    (("export",), export.ExportArgs, export.run),
    (("experiment",), experiment.ExperimentArgs, experiment.run),
    (("reproduce",), reproduce.ReproduceArgs, reproduce.run),
    (("report",), reproduce.ReportArgs, reproduce.run_report),
]


def _tree() -> dict:
    """{name: args type} with nested groups as a Union of annotated subcommands."""
    groups: dict[str, list] = {}
    tree: dict = {}
    for path, args_type, _ in COMMANDS:
        if len(path) == 1:
            tree[path[0]] = args_type
        else:
            groups.setdefault(path[0], []).append(Annotated[args_type, tyro.conf.subcommand(path[1])])
    for name, members in groups.items():
        tree[name] = Union[tuple(members)] if len(members) > 1 else members[0]  # noqa: UP007
    return tree


def main(argv: list[str] | None = None) -> int:
    args = tyro.extras.subcommand_cli_from_dict(
        _tree(),
        args=argv,
        prog="flysquirrel",
        description="Flying-squirrel drone with foldable wings (Kang, Lee, Han, IROS 2023), in simulation.",
    )
    runner = next(run for _, args_type, run in COMMANDS if type(args) is args_type)
    try:
        return int(runner(args) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
