"""`flysquirrel experiment`: the experiments the paper could not run, for any wing controllers."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from flysquirrel.errors import DataError

FIXED_MODES = ("folded", "open", "after-b")
WING_SPECS = "folded, open, after-b, policy:PATH"
DEFAULT_EPISODES = {"unseen-durations": 64, "reality-gap": 64, "emergency-stop": 16}


@dataclass(frozen=True)
class ExperimentArgs:
    """Run one experiment on a list of wing controllers and print its table."""

    which: Literal["unseen-durations", "reality-gap", "emergency-stop"]
    """unseen-durations (T = 1.8, 2.45, 3.0 s) | reality-gap (T = 2.3 s, changed physics) | emergency-stop
    (brake from 5 m/s cruise). The folded drone is always flown as the baseline."""
    policy: list[str] = field(default_factory=lambda: ["open", "after-b"])
    """Wing controllers: folded | open | after-b | policy:PATH (a policy file flown closed loop)."""
    episodes: int | None = None
    """Episodes per duration / case / row; None: 64, 64, 16."""
    seed: int = 0
    """Seed of the lift/drag randomization (the same episodes for every controller)."""
    json: bool = False
    """Print the table dict as JSON (else a table)."""
    out: Path | None = None
    """Also write the table dict to this JSON file (atomically)."""
    force: bool = False
    """Overwrite --out if it exists."""


def load_policy(path: Path):
    """A policy object with .act((N, 3, 12)) -> (N,): a trained policy.pt or a base model.pt (by kind)."""
    from flysquirrel.learn.wing_policy import load_any_policy

    return load_any_policy(path)


def build_controllers(specs: list[str]) -> dict:
    """{spec: factory} for wing specs; policies are loaded once, here (fail fast on a bad file)."""
    from flysquirrel.rollout import fixed_wings, policy_wings

    if not specs:
        raise DataError(f"pass at least one --policy ({WING_SPECS})")
    if len(set(specs)) != len(specs):
        raise DataError(f"--policy lists a controller twice: {specs}")
    controllers = {}
    for spec in specs:
        if spec == "folded":
            continue  # the folded baseline is always flown
        if spec in FIXED_MODES:
            controllers[spec] = lambda env, mode=spec: fixed_wings(mode, env)
        elif spec.startswith("policy:") and spec != "policy:":
            policy = load_policy(Path(spec.split(":", 1)[1]))
            controllers[spec] = lambda env, p=policy: policy_wings(p, env)
        else:
            raise DataError(f"unknown --policy {spec!r}; use one of {WING_SPECS}")
    return controllers


def run(args: ExperimentArgs) -> int:
    from flysquirrel.io import refuse_existing, write_json

    episodes = DEFAULT_EPISODES[args.which] if args.episodes is None else args.episodes
    if episodes < 1:
        raise DataError(f"--episodes must be >= 1, got {episodes}")
    if args.out is not None:
        if args.out.is_dir():
            raise DataError(f"--out {args.out} is a folder; name a .json file")
        refuse_existing(args.out, force=args.force, what="--out")
    controllers = build_controllers(args.policy)
    if not controllers:
        raise DataError(
            "--policy names only the folded baseline, which is always flown; add open, after-b or policy:PATH"
        )
    if args.which == "unseen-durations":
        from flysquirrel.experiments.generalization import run_unseen_durations

        table = run_unseen_durations(controllers, episodes=episodes, seed=args.seed)
    elif args.which == "reality-gap":
        from flysquirrel.experiments.reality_gap import run_reality_gap

        table = run_reality_gap(controllers, episodes=episodes, seed=args.seed)
    else:
        from flysquirrel.experiments.emergency_stop import run_emergency_stop

        table = run_emergency_stop(controllers, episodes=episodes, seed=args.seed)
    if args.out is not None:
        write_json(args.out, table)
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        print_table(table)
    return 0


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
