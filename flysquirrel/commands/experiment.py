"""`flysquirrel experiment`: the experiments the paper could not run, for any wing controllers."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from flysquirrel.commands import FlightFlags
from flysquirrel.config import FlightConfig, get_preset
from flysquirrel.errors import DataError
from flysquirrel.io import refuse_existing, write_json


@dataclass(frozen=True)
class ExperimentArgs:
    """Run one beyond-the-paper experiment on a list of wing controllers and print its table."""

    which: Literal["unseen-durations", "reality-gap", "emergency-stop", "generalist"]
    """unseen-durations (T = 1.8, 2.45, 3.0 s) | reality-gap (T = 2.3 s, changed physics) | emergency-stop
    (brake from 5 m/s cruise) | generalist (the maneuver family: --policy against the fixed schedules, its base and
    the per-maneuver oracle; docs/generalist.md). The folded drone is always flown as the baseline."""
    wings: tuple[str, ...] = ("open", "after-b")
    """Wing controllers: folded | open | after-b | schedule:FILE | policy:FILE (model.pt, policy.pt or .onnx).
    generalist: folded, open and after-b are built-in rows; each policy:FILE (or NAME=policy:FILE, the row named
    NAME) adds a row."""
    policy: str | None = None
    """generalist only: the controller under test, policy:FILE (a policy.pt of `flysquirrel train --task
    generalist`); its base flies as the base row."""
    episodes: int | None = None
    """Episodes per duration / case / row; None: the default preset's (64; the emergency stop a quarter; the
    generalist 256 test maneuvers, Table III's number)."""
    seed: int = 0
    """Seed of the lift/drag randomization (the same episodes for every controller); generalist: the test
    maneuvers are drawn with seed + 20000 (disjoint from training, seed, and validation, seed + 10000)."""
    threads: int = 1
    """torch intra-op threads (as `flysquirrel evaluate`: one beats two on the shared 2-core CPU)."""
    json: bool = False
    """Print the table dict as JSON (else a table)."""
    out: Path | None = None
    """Also write the table dict to this JSON file (atomically). generalist: a folder (default
    runs/experiment/generalist) that gets results.json, table.md and generalist.png, all at once."""
    force: bool = False
    """Overwrite --out if it exists (else an existing, non-empty --out is refused)."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields; flags override it."""
    flight: FlightFlags = field(default_factory=FlightConfig)


def run(args: ExperimentArgs) -> int:
    from flysquirrel.commands import set_threads

    set_threads(args.threads)
    default = get_preset("default").experiment_episodes
    episodes = args.episodes if args.episodes is not None else (
        max(4, default // 4) if args.which == "emergency-stop" else
        get_preset("default").episodes if args.which == "generalist" else default)
    if episodes < 1:
        raise DataError(f"--episodes must be >= 1, got {episodes}")
    if args.which == "generalist":
        return _run_generalist(args, episodes)
    if args.out is not None:
        if args.out.is_dir():
            raise DataError(f"--out {args.out} is a folder; name a .json file")
        refuse_existing(args.out, force=args.force, what="--out")
    if args.policy is not None:
        raise DataError(f"--policy is the generalist experiment's; for {args.which} pass policies with --wings")
    table = _experiment(args, episodes)
    if args.out is not None:
        write_json(args.out, table)
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        print_table(table)
    return 0


GENERALIST_OUT = Path("runs/experiment/generalist")


def _run_generalist(args: ExperimentArgs, episodes: int) -> int:
    from flysquirrel.commands import say
    from flysquirrel.experiments.generalist import write_generalist

    out = args.out if args.out is not None else GENERALIST_OUT
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out} is a file; experiment generalist writes a folder (results.json, table.md, "
                        "generalist.png)")
    refuse_existing(out, force=args.force, what="--out")  # before the long run, as train's run folder
    table = _generalist(args, episodes)
    files = write_generalist(table, out)
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        print_table(table)
    say(f"experiment generalist: {table['data']['wall_s']:.0f} s -> {', '.join(files.values())}")
    return 0


def _generalist(args: ExperimentArgs, episodes: int) -> dict:
    from flysquirrel.commands import say
    from flysquirrel.eval.controllers import parse_controller
    from flysquirrel.experiments.generalist import run_generalist
    from flysquirrel.rollout import FIXED_MODES

    if args.policy is None:
        raise DataError("experiment generalist needs --policy policy:FILE (a policy.pt of `flysquirrel train "
                        "--task generalist`)")
    rows = {}  # row name -> spec
    for w in args.wings:
        if w in FIXED_MODES:  # folded, open, after-b: built-in rows
            continue
        name, sep, spec_w = w.partition("=policy:")
        name, spec_w = (name, f"policy:{spec_w}") if sep and name else (w, w)
        if not spec_w.startswith("policy:"):
            raise DataError(f"--wings {w!r}: the generalist table takes policy:FILE or NAME=policy:FILE rows only "
                            "(each maneuver has its own reference, so a schedule file does not fit; folded, open, "
                            "after-b are built in)")
        rows[name] = spec_w
    spec = args.policy if args.policy.startswith("policy:") else f"policy:{args.policy}"
    _, policy = parse_controller(spec)
    others = {name: parse_controller(w)[1] for name, w in rows.items()}
    return run_generalist(policy, others=others, episodes=episodes, seed=args.seed, flight=args.flight, log=say)


def _experiment(args: ExperimentArgs, episodes: int) -> dict:
    from flysquirrel.eval.controllers import parse_controllers
    from flysquirrel.experiments.emergency_stop import run_emergency_stop
    from flysquirrel.experiments.generalization import run_unseen_durations
    from flysquirrel.experiments.reality_gap import run_reality_gap

    specs = [s for s in args.wings if s != "folded"]  # the folded baseline is always flown
    if args.wings and not specs:
        raise DataError("--wings names only the folded baseline, which is always flown; add open, after-b or "
                        "policy:FILE")
    controllers = parse_controllers(specs)
    run_experiment = {"unseen-durations": run_unseen_durations, "reality-gap": run_reality_gap,
                      "emergency-stop": run_emergency_stop}[args.which]
    return run_experiment(controllers, episodes=episodes, seed=args.seed, flight=args.flight)


def print_table(table: dict) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    # escape: the units in brackets ("[m/s]") would otherwise be read as rich markup and vanish
    out = Table(title=escape(table["title"]), caption=escape(table["description"]), caption_justify="left")
    for i, name in enumerate(table["columns"]):
        out.add_column(escape(name), justify="left" if i == 0 else "right")
    for row in table["rows"]:
        out.add_row(*(escape(_fmt(c)) for c in row))
    Console().print(out)


def _fmt(x) -> str:
    if isinstance(x, float):
        return f"{x:.4f}" if math.isfinite(x) else "n/a"
    return str(x)
