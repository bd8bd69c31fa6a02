"""One entry point, `flysquirrel`; subcommands are the pipeline stages (tyro)."""

from __future__ import annotations

import sys
from typing import Annotated

import tyro

from flysquirrel.commands import bench, calibrate, fly, wing
from flysquirrel.errors import UserError

# name -> (args dataclass, runner); each runner imports its heavy modules itself.
COMMANDS = {
    "wing": (wing.WingArgs, wing.run),
    "fly": (fly.FlyArgs, fly.run),
    "calibrate": (calibrate.CalibrateArgs, calibrate.run),
    "bench": (bench.BenchArgs, bench.run),
}


def main(argv: list[str] | None = None) -> int:
    specs = {
        name: Annotated[args_type, tyro.conf.subcommand(name)] for name, (args_type, _) in COMMANDS.items()
    }
    args = tyro.extras.subcommand_cli_from_dict(
        {name: spec for name, spec in specs.items()},
        args=argv,
        prog="flysquirrel",
        description="Flying-squirrel drone with foldable wings (Kang, Lee, Han, IROS 2023), in simulation.",
    )
    runner = next(run for args_type, run in COMMANDS.values() if isinstance(args, args_type))
    try:
        return int(runner(args) or 0)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
