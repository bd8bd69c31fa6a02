"""`flysquirrel fly`: fly the reference with a wing controller, print the paper's metrics, draw Fig. 6."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flysquirrel.errors import DataError

WING_MODES = "folded, open, after-b, schedule:FILE, policy:PATH"


@dataclass(frozen=True)
class FlyArgs:
    """Fly the reference trajectory with the backstepping controller and a wing controller."""

    duration: float = 2.0
    """Reference duration T, s (paper: 2.0, 2.3, 2.6)."""
    wings: str = "folded"
    """Wing controller: folded | open | after-b | schedule:FILE (CSV with an `action` column or .npy,
    one value in [0, 1] per 240 Hz control step) | policy:PATH (a pretrained base policy, `model.pt`,
    flown closed loop)."""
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


def load_schedule(path: Path, num_steps: int) -> np.ndarray:
    """An open-loop wing schedule: one action in [0, 1] per control step, exactly num_steps values."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"schedule file {path} not found; pass schedule:PATH to an existing .csv or .npy")
    try:
        if path.suffix == ".npy":
            values = np.load(path).astype(np.float64).reshape(-1)
        else:
            rows = [r.strip() for r in path.read_text().splitlines() if r.strip()]
            header = [h.strip() for h in rows[0].split(",")]
            if "action" not in header:
                raise DataError(
                    f"schedule {path}: header has no 'action' column (got {header}); "
                    "write a CSV with a header row 'action' or 'time,action'"
                )
            col = header.index("action")
            values = np.array([float(r.split(",")[col]) for r in rows[1:]])
    except (ValueError, IndexError) as exc:
        raise DataError(
            f"schedule {path}: cannot parse ({exc}); one number per row in the 'action' column"
        ) from exc
    if values.shape[0] != num_steps:
        raise DataError(
            f"schedule {path} has {values.shape[0]} values but this reference has {num_steps} "
            f"control steps (240 Hz); give exactly one action per step"
        )
    if not np.all(np.isfinite(values)) or values.min() < 0 or values.max() > 1:
        bad = int(np.argmax(~np.isfinite(values) | (values < 0) | (values > 1)))
        raise DataError(
            f"schedule {path}: value {values[bad]!r} at step {bad} is outside [0, 1]; 0 = folded, 1 = open"
        )
    return values


def run(args: FlyArgs) -> int:
    from flysquirrel.config import FlightConfig, TrajectoryConfig
    from flysquirrel.env import EnvConfig, FlySquirrelVecEnv
    from flysquirrel.io import write_json
    from flysquirrel.rollout import fixed_wings, fly_episode, policy_wings, schedule_wings

    TrajectoryConfig(duration_s=args.duration)  # validates T > 0 before anything runs
    mode = args.wings
    if not (mode in ("folded", "open", "after-b") or mode.startswith(("schedule:", "policy:"))):
        raise DataError(f"unknown --wings {mode!r}; use one of {WING_MODES}")
    flight = FlightConfig()
    env = FlySquirrelVecEnv(
        EnvConfig(num_envs=args.num_envs, durations_s=(args.duration,), randomize_coefs=args.randomize),
        flight,
        seed=args.seed,
    )
    if mode.startswith("schedule:"):
        sched = load_schedule(Path(mode.split(":", 1)[1]), int(env.model.num_steps[0]))
        wings = schedule_wings(sched, env)
        label = "schedule"
    elif mode.startswith("policy:"):
        from flysquirrel.learn.vae import load_base_policy

        wings = policy_wings(load_base_policy(Path(mode.split(":", 1)[1])), env)
        label = "policy"
    else:
        wings = fixed_wings(mode, env)
        label = mode
    metrics, log = fly_episode(env, wings, seed=args.seed, record=args.plot)
    result = summarize(metrics, duration=args.duration, wings=mode)
    stem = f"fly-T{args.duration:.2f}-{label}"
    write_json(args.out / f"{stem}.json", result)
    if args.plot:
        from flysquirrel.plots.flight import plot_flight

        result["figure"] = str(
            plot_flight(
                log,
                env.model.times[0],
                args.out / f"{stem}.png",
                thrust_max_n=flight.vehicle.thrust_max_n,
                title=f"T = {args.duration} s, wings {mode}: v_B - v_E = {result['decreased_velocity']:.3f} m/s",
            )
        )
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print_table(result)
    return 0


def summarize(metrics: dict[str, np.ndarray], *, duration: float, wings: str) -> dict:
    """Means over envs, plus per-env lists when N > 1."""
    out: dict = {"duration_s": duration, "wings": wings, "num_envs": int(metrics["v_B"].shape[0])}
    keys = ("v_B", "v_E", "decreased_velocity", "t_B", "saturation_fraction", "pitch_rmse_deg",
            "mean_action_accel", "opening_time_rel_b_s")
    for k in keys:
        out[k] = float(np.mean(metrics[k]))  # NaN opening time: the wings never opened
    if out["num_envs"] > 1:
        out["std"] = {k: float(np.std(metrics[k])) for k in keys}
        out["per_env"] = {k: [float(x) for x in metrics[k]] for k in keys}
    return out


def print_table(result: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(
        title=f"T = {result['duration_s']} s, wings {result['wings']} ({result['num_envs']} drones)"
    )
    table.add_column("metric")
    table.add_column("value", justify="right")
    units = {
        "v_B": "m/s",
        "v_E": "m/s",
        "decreased_velocity": "m/s",
        "t_B": "s",
        "saturation_fraction": "",
        "pitch_rmse_deg": "deg",
        "mean_action_accel": "",
        "opening_time_rel_b_s": "s",
    }
    for k, u in units.items():
        table.add_row(f"{k} ({u})" if u else k, f"{result[k]:.4f}")
    if "figure" in result:
        table.caption = result["figure"]
    Console().print(table)
