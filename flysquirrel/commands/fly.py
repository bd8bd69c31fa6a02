"""`flysquirrel fly`: fly the reference with a wing controller, print the paper's metrics, draw Fig. 6."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from flysquirrel.commands import FlightFlags
from flysquirrel.config import EnvConfig, FlightConfig, TrajectoryConfig
from flysquirrel.errors import ConfigError
from flysquirrel.io import write_json


@dataclass(frozen=True)
class FlyArgs:
    """Fly a reference with a wing controller: the paper's metrics and a Fig. 6-style plot."""

    duration: float = 2.0
    """Reference duration T, s (paper: 2.0, 2.3, 2.6)."""
    wings: str = "folded"
    """Wing controller: folded | open | after-b | schedule:FILE (CSV with an `action` column or .npy, one value
    in [0, 1] per 240 Hz control step) | policy:FILE (model.pt, policy.pt or .onnx, flown closed loop)."""
    num_envs: int = 1
    """Number of drones flown in parallel."""
    seed: int = 0
    """Seed of the lift/drag randomization."""
    randomize: bool = False
    """Randomize the lift and drag coefficients per drone (k ~ U(0.5, 1.5)); off: nominal flat plate."""
    out: Path = Path("runs/fly")
    """Folder for the figure and the JSON (files named after duration and wing mode)."""
    json: bool = False
    """Print the metrics as JSON (else a table)."""
    plot: bool = True
    """Write the figure (Fig. 6 style) of drone 0."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields (e.g. {"sim": {"substeps": 16}});
    flags override it."""
    flight: FlightFlags = field(default_factory=FlightConfig)


def run(args: FlyArgs) -> int:
    from flysquirrel.env import FlySquirrelVecEnv
    from flysquirrel.eval.controllers import parse_controller
    from flysquirrel.plots.flight import plot_flight
    from flysquirrel.rollout import METRIC_LABELS, fly_episode

    TrajectoryConfig(duration_s=args.duration)  # validates T > 0 before anything runs
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out} is a file; fly writes a folder (a JSON and a figure), pick another --out")
    factory, _ = parse_controller(args.wings)
    env = FlySquirrelVecEnv(
        EnvConfig(num_envs=args.num_envs, durations_s=(args.duration,), randomize_coefs=args.randomize),
        args.flight,
        seed=args.seed,
    )
    metrics, log = fly_episode(env, factory(env), seed=args.seed, record=args.plot)
    result = {"duration_s": args.duration, "wings": args.wings, "num_envs": args.num_envs}
    summary = metrics.summary()
    result.update({k: s["mean"] for k, s in summary.items()})
    if args.num_envs > 1:
        result["std"] = {k: s["std"] for k, s in summary.items()}
        result["per_env"] = {k: [float(x) for x in v] for k, v in metrics.as_dict().items()}
    label = args.wings.split(":", 1)[0]
    stem = f"fly-T{args.duration:.2f}-{label}"
    if args.plot:
        title = f"T = {args.duration} s, wings {args.wings}: v_B - v_E = {result['decreased_velocity']:.3f} m/s"
        result["figure"] = str(plot_flight(log, env.model.times[0], args.out / f"{stem}.png",
                                           thrust_max_n=args.flight.vehicle.thrust_max_n, title=title))
    write_json(args.out / f"{stem}.json", result)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"T = {args.duration} s, wings {args.wings} ({args.num_envs} drones)",
                  caption=result.get("figure"))
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k, label in METRIC_LABELS.items():
        table.add_row(label.replace("[", "(").replace("]", ")"), "n/a" if result[k] is None else f"{result[k]:.4f}")
    Console().print(table)
    return 0
