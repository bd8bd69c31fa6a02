"""`flysquirrel evaluate`: a wing controller closed loop and open loop on randomized drones, beside the
nominal drone (wings folded) - the paper's Table III protocol (flysquirrel.eval.evaluate)."""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

from flysquirrel.commands import FlightFlags
from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.io import write_json


@dataclass(frozen=True)
class EvaluateArgs:
    """Evaluate wing controllers on randomized drones, closed loop and open loop (paper §IV, Table III)."""

    wings: tuple[str, ...] = ()
    """Required: the wing controllers, each folded | open | after-b | policy:FILE (model.pt, policy.pt or .onnx) |
    schedule:FILE (replayed open loop only, e.g. a pilot's recorded actions); e.g. --wings policy:policy.pt."""
    duration: float = 2.0
    """Reference duration T, s (paper: 2.0, 2.3, 2.6)."""
    episodes: int = 256
    """Randomized drones (k_L, k_D ~ U(0.5, 1.5)); every controller sees the same draws."""
    seed: int = 0
    """Seed of the lift/drag randomization."""
    open_loop: bool = True
    """Also replay, open loop, the actions each controller commands on the nominal drone (the paper's
    real-flight protocol)."""
    threads: int = 1
    """torch intra-op threads. The rollouts are bound by per-op overhead at these sizes: on the 2-core
    CPU one thread beat two (256 drones, T = 2.3 s: 9.8 s vs 12.0 s), by far for batch-1 policies."""
    out: Path | None = None
    """Also write the result JSON here."""
    json: bool = False
    """Print the result as JSON (else a table)."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields; flags override it."""
    flight: FlightFlags = field(default_factory=FlightConfig)


def run(args: EvaluateArgs) -> int:
    from rich.console import Console

    from flysquirrel.commands import set_threads
    from flysquirrel.eval.controllers import load_schedule, parse_controller
    from flysquirrel.eval.evaluate import NOMINAL, check_duration, evaluate

    check_duration(args.duration)
    if args.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    set_threads(args.threads)
    if not args.wings:
        raise ConfigError("no controller to evaluate: pass --wings with one or more of folded, open, after-b, "
                          "policy:FILE, schedule:FILE (e.g. --wings policy:runs/train/policy.pt after-b)")
    if len(set(args.wings)) != len(args.wings) or NOMINAL in args.wings:
        raise ConfigError(f"--wings needs distinct controllers (not {NOMINAL!r}, always flown), got {list(args.wings)}")
    console = Console(stderr=True)
    controllers, schedules = {}, {}
    for spec in args.wings:
        if spec.startswith("schedule:"):
            schedules[spec] = load_schedule(Path(spec.split(":", 1)[1]))
            continue
        controllers[spec], policy = parse_controller(spec)
        trained = getattr(policy, "duration_s", None)  # one policy per duration (paper)
        if trained is not None and abs(float(trained) - args.duration) > 1e-9:
            console.print(f"note: {spec} was trained for T = {trained} s, evaluated at T = {args.duration} s")
    result = evaluate(
        controllers,
        duration_s=args.duration,
        episodes=args.episodes,
        seed=args.seed,
        flight=args.flight,
        open_loop=args.open_loop,
        schedules=schedules,
        progress=None if args.json else (lambda msg: console.print(f"[dim]{msg}")),
    )
    if args.out is not None:

        write_json(args.out, result)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result)
    return 0


def _cell(stats: dict, episodes: int) -> str:
    if stats["mean"] is None:
        return "-"
    text = f"{stats['mean']:.4f}±{stats['std']:.4f}"
    return text if stats["n"] == episodes else f"{text} n={stats['n']}"


def _label(name: str) -> str:
    """A column label: a fixed mode as is, a policy file as its last two path parts."""
    parts = Path(name).parts
    return name if len(parts) <= 2 else str(Path(*parts[-2:]))


def print_table(result: dict) -> None:
    """Rows: metrics; columns: the nominal drone, then each controller closed loop and open loop."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from flysquirrel.eval.evaluate import NOMINAL
    from flysquirrel.rollout import METRIC_LABELS

    episodes = result["episodes"]
    columns = [("closed_loop", NOMINAL, NOMINAL)]
    names = [n for n in result["closed_loop"] if n != NOMINAL]
    names += [n for n in result["open_loop"] if n != NOMINAL and n not in names]  # schedules
    for name in names:
        for protocol, label in (("closed_loop", "closed"), ("open_loop", "open")):
            if name in result[protocol]:
                columns.append((protocol, name, f"{_label(name)}\n{label} loop"))
    table = Table(
        title=f"T = {result['duration_s']} s, {episodes} randomized drones (seed {result['seed']}), mean ± std"
    )
    table.add_column("metric", no_wrap=True)
    for _, _, label in columns:
        table.add_column(label, justify="right")
    for metric, label in METRIC_LABELS.items():
        if metric in result["closed_loop"][NOMINAL]:
            table.add_row(escape(label), *(_cell(result[p][n][metric], episodes) for p, n, _ in columns))
    nominal = result.get("nominal_drone", {})
    if nominal:
        dv = ", ".join(
            f"{n} {m['decreased_velocity']:.4f}" for n, m in nominal.items() if m["decreased_velocity"] is not None
        )
        table.caption = f"nominal drone (k_L = k_D = 1), v_B - v_E (m/s): {dv}; wall {result['wall_s']:.1f} s"
    Console(file=sys.stdout).print(table)
