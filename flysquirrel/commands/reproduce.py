"""`flysquirrel reproduce`: the paper's results into a run folder and a report.

Stages so far (later stages - demonstrations, pretraining, residual RL - extend this list):
  simulator   the three references flown with the wings folded (nominal), opened at B and always
              open, nominal coefficients and `episodes` randomized ones -> results/simulator.json,
              figures/fig6-T*.png
  report      report.md, built from the results files only
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

PRESETS = {"smoke": 16, "default": 256, "paper": 1024}  # randomized episodes per cell
WING_MODES = ("folded", "after-b", "open")


@dataclass(frozen=True)
class ReproduceArgs:
    """Reproduce the paper's tables and figures into a run folder."""

    preset: Literal["smoke", "default", "paper"] = "default"
    """Size of the run: smoke (CI), default (this CPU), paper (full scale)."""
    out: Path = Path("runs/reproduce")
    """Run folder."""
    seed: int = 0
    """Seed of the randomized episodes."""
    force: bool = False
    """Overwrite a run folder that holds results of another run."""


def run(args: ReproduceArgs) -> int:
    import json

    from rich.console import Console

    from flysquirrel.config import FlightConfig, to_dict
    from flysquirrel.io import refuse_existing, write_json

    out = Path(args.out)
    config = {"preset": args.preset, "seed": args.seed, "flight": to_dict(FlightConfig())}
    cfg_path = out / "config.json"
    if cfg_path.exists() and json.loads(cfg_path.read_text()) != config:
        refuse_existing(out, force=args.force, what="run folder (holding another run's config)")
    out.mkdir(parents=True, exist_ok=True)
    write_json(cfg_path, config)
    console = Console()
    results = simulator_stage(out, episodes=PRESETS[args.preset], seed=args.seed, console=console)
    report = write_report(out)
    print_summary(results, console)
    console.print(f"report: {report}")
    return 0


def simulator_stage(out: Path, *, episodes: int, seed: int, console) -> dict:
    """Fly T in {2.0, 2.3, 2.6} s with each wing mode; nominal and randomized coefficients."""
    import numpy as np

    from flysquirrel.calibrate import PAPER_DURATIONS_S, PAPER_NOMINAL_M_S, PAPER_RESIDUAL_M_S
    from flysquirrel.config import FlightConfig
    from flysquirrel.env import EnvConfig, FlySquirrelVecEnv
    from flysquirrel.io import write_json
    from flysquirrel.plots.flight import plot_flight
    from flysquirrel.rollout import fixed_wings, fly_episode

    flight = FlightConfig()
    results: dict = {
        "schema": "flysquirrel.results.simulator/1",
        "episodes": episodes,
        "seed": seed,
        "cells": {},
    }
    for i, duration in enumerate(PAPER_DURATIONS_S):
        cell: dict = {"paper_nominal": PAPER_NOMINAL_M_S[i], "paper_residual": PAPER_RESIDUAL_M_S[i]}
        for mode in WING_MODES:
            env = FlySquirrelVecEnv(
                EnvConfig(num_envs=1, durations_s=(duration,), randomize_coefs=False), flight
            )
            nominal, log = fly_episode(env, fixed_wings(mode, env), record=True)
            env_r = FlySquirrelVecEnv(
                EnvConfig(num_envs=episodes, durations_s=(duration,), randomize_coefs=True), flight, seed=seed
            )
            rand, _ = fly_episode(env_r, fixed_wings(mode, env_r), seed=seed, record=False)
            cell[mode] = {
                "nominal_coefs": {k: float(v[0]) for k, v in nominal.items()},
                "randomized": {
                    k: {"mean": float(np.mean(v)), "std": float(np.std(v))} for k, v in rand.items()
                },
            }
            if mode in ("folded", "after-b"):
                plot_flight(
                    log,
                    env.model.times[0],
                    out / "figures" / f"fig6-T{duration:.1f}-{mode}.png",
                    thrust_max_n=flight.vehicle.thrust_max_n,
                    title=f"T = {duration} s, wings {mode}: v_B - v_E = "
                    f"{nominal['decreased_velocity'][0]:.3f} m/s (paper nominal {PAPER_NOMINAL_M_S[i]})",
                )
            console.print(
                f"simulator: T = {duration} s, wings {mode:7s} v_B - v_E = {nominal['decreased_velocity'][0]:.4f} m/s"
            )
        results["cells"][f"{duration:.1f}"] = cell
    write_json(out / "results" / "simulator.json", results)
    return results


def write_report(out: Path) -> Path:
    """report.md from the results files alone (no simulation here)."""
    import json

    from flysquirrel.io import atomic_path

    sim = json.loads((out / "results" / "simulator.json").read_text())
    lines = [
        "# flysquirrel reproduction report",
        "",
        "## Table III, decreased velocity v_B - v_E [m/s], simulated",
        "",
        "Nominal flat-plate coefficients (k_L = k_D = 1); randomized: mean ± std over "
        f"{sim['episodes']} episodes with k ~ U(0.5, 1.5).",
        "",
        "| T [s] | paper nominal | sim folded | sim folded (rand.) | paper residual | sim open at B | "
        "sim open at B (rand.) | sim always open |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t, c in sim["cells"].items():
        f, b, o = c["folded"], c["after-b"], c["open"]
        fr, br = f["randomized"]["decreased_velocity"], b["randomized"]["decreased_velocity"]
        lines.append(
            f"| {t} | {c['paper_nominal']:.4f} | {f['nominal_coefs']['decreased_velocity']:.4f} | "
            f"{fr['mean']:.4f} ± {fr['std']:.4f} | "
            f"{c['paper_residual']:.4f} | {b['nominal_coefs']['decreased_velocity']:.4f} | "
            f"{br['mean']:.4f} ± {br['std']:.4f} | "
            f"{o['nominal_coefs']['decreased_velocity']:.4f} |"
        )
    lines += ["", "## Fig. 6: reference vs actual, wings folded", ""]
    for t in sim["cells"]:
        lines.append(f"![T = {t} s, folded](figures/fig6-T{t}-folded.png)")
    lines.append("")
    path = out / "report.md"
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path


def print_summary(results: dict, console) -> None:
    from rich.table import Table

    table = Table(title="Table III: v_B - v_E [m/s] (nominal coefficients)")
    for col in ("T [s]", "paper nominal", "folded", "paper residual", "open at B", "always open"):
        table.add_column(col, justify="right")
    for t, c in results["cells"].items():
        table.add_row(
            t,
            f"{c['paper_nominal']:.4f}",
            f"{c['folded']['nominal_coefs']['decreased_velocity']:.4f}",
            f"{c['paper_residual']:.4f}",
            f"{c['after-b']['nominal_coefs']['decreased_velocity']:.4f}",
            f"{c['open']['nominal_coefs']['decreased_velocity']:.4f}",
        )
    console.print(table)
