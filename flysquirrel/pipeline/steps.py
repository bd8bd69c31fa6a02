"""The stages of `flysquirrel reproduce`, each a function of files in the run folder to files in it.

    demos        pilot flights -> mocap CSVs -> import -> augmented demos/demos.h5
    pretrain     demos.h5 -> base/model.pt (Transformer-VAE)
    train        base/model.pt -> train/<mode>-T<T>/policy.pt, residual and naive, per duration
    simulator    fixed wings (folded, opened at B, always open) -> results/simulator.json, Fig. 6
    evaluate     policies -> results/eval-T<T>.json (Table III, closed and open loop) and
                 results/flights/T<T>-<name>.npz (nominal-drone flights for the figures)
    experiments  policies -> results/experiments.json (unseen durations, reality gap, emergency stop)
    figures      results files -> figures/ (Fig. 7, Fig. 8, learning curves, the GIF)
    report       results files -> results.json, report.html, report.md
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np

from flysquirrel.errors import ConfigError
from flysquirrel.io import atomic_path, write_json
from flysquirrel.pipeline.presets import DURATIONS_S, MODES, ReproducePreset

PILOT_FLIGHTS = 3


def tkey(duration_s: float) -> str:
    return f"{duration_s:.1f}"


def policy_path(run: Path, mode: str, duration_s: float) -> Path:
    return run / "train" / f"{mode}-T{duration_s:.2f}" / "policy.pt"


@contextlib.contextmanager
def logged(run: Path, stage: str):
    """Send a stage's own prints to logs/<stage>.log (the terminal shows one overall progress)."""
    path = run / "logs" / f"{stage}.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f, contextlib.redirect_stdout(f):
        yield


# ---------------------------------------------------------------------------------- learning


def demos_stage(run: Path, preset: ReproducePreset, seed: int) -> list[Path]:
    from flysquirrel.commands.demos import GenerateArgs, run_generate

    out = run / "demos"
    with logged(run, "demos"):
        run_generate(GenerateArgs(out=out, seed=seed, copies=preset.copies, force=True))
    return [out / "demos.h5", out / "manifest.json"]


def pretrain_stage(run: Path, preset: ReproducePreset, seed: int) -> list[Path]:
    from flysquirrel.learn.pretrain import PRESETS, pretrain

    cfg = dataclasses.replace(PRESETS[preset.pretrain], seed=seed)
    out, data = run / "base", run / "demos" / "demos.h5"
    with logged(run, "pretrain"):
        try:  # an interrupted pretraining continues from its checkpoint
            pretrain(data, out, cfg, resume=(out / "checkpoint.pt").exists(), progress=False)
        except ConfigError:  # started with other settings or data: start over
            pretrain(data, out, cfg, force=True, progress=False)
    return [out / "model.pt"]


def train_config(preset: ReproducePreset, mode: str, duration_s: float, seed: int, device: str):
    from flysquirrel.learn.train import preset_config

    return preset_config(
        preset.train, mode=mode, duration_s=duration_s, seed=seed, iterations=preset.train_iterations, device=device
    )


def train_stage(run: Path, preset: ReproducePreset, mode: str, duration_s: float, seed: int, device: str) -> list[Path]:
    from flysquirrel.errors import UserError
    from flysquirrel.learn.train import train

    cfg = train_config(preset, mode, duration_s, seed, device)
    out = policy_path(run, mode, duration_s).parent
    base = run / "base" / "model.pt" if mode == "residual" else None
    with logged(run, f"train-{mode}-{tkey(duration_s)}"):
        if (out / "checkpoint.pt").exists():
            try:  # an interrupted training resumes exactly where it stopped
                train(cfg, out=out, base_path=base, resume=True, progress=False)
                return [out / "policy.pt", out / "metrics.csv"]
            except UserError:  # a checkpoint of other settings (or a corrupt one): start over
                pass
        shutil.rmtree(out, ignore_errors=True)
        train(cfg, out=out, base_path=base, progress=False)
    return [out / "policy.pt", out / "metrics.csv"]


# ---------------------------------------------------------------------------------- evaluation


WING_MODES = ("folded", "after-b", "open")


def simulator_stage(out: Path, *, episodes: int, seed: int) -> list[Path]:
    """Fly T in {2.0, 2.3, 2.6} s with each fixed wing mode; nominal and randomized coefficients (the
    modes side by side in one batch, on the same draws)."""
    from flysquirrel.calibrate import PAPER_DURATIONS_S, PAPER_NOMINAL_M_S, PAPER_RESIDUAL_M_S
    from flysquirrel.config import FlightConfig, TrajectoryConfig
    from flysquirrel.evaluate import fixed_factory, fly_blocks, nominal_flights
    from flysquirrel.plots.flight import plot_flight
    from flysquirrel.sim.trajectory import reference_times

    flight = FlightConfig()
    results: dict = {"schema": "flysquirrel.results.simulator/1", "episodes": episodes, "seed": seed, "cells": {}}
    figures = []
    modes = {mode: fixed_factory(mode) for mode in WING_MODES}
    for i, duration in enumerate(PAPER_DURATIONS_S):
        cell: dict = {"paper_nominal": PAPER_NOMINAL_M_S[i], "paper_residual": PAPER_RESIDUAL_M_S[i]}
        nominal = nominal_flights(modes, duration_s=duration, flight=flight)
        randomized = fly_blocks(modes, duration_s=duration, episodes=episodes, seed=seed, flight=flight)
        for mode in WING_MODES:
            metrics, log, _ = nominal[mode]
            cell[mode] = {
                "nominal_coefs": metrics,
                "randomized": {k: {"mean": float(np.mean(v)), "std": float(np.std(v))}
                               for k, v in randomized[mode][0].items()},
            }
            if mode in ("folded", "after-b"):
                figures.append(plot_flight(
                    log,
                    reference_times(TrajectoryConfig(duration_s=duration)),
                    out / "figures" / f"fig6-T{duration:.1f}-{mode}.png",
                    thrust_max_n=flight.vehicle.thrust_max_n,
                    title=f"T = {duration} s, wings {mode}: v_B - v_E = "
                    f"{metrics['decreased_velocity']:.3f} m/s (paper nominal {PAPER_NOMINAL_M_S[i]})",
                ))
        results["cells"][f"{duration:.1f}"] = cell
    path = out / "results" / "simulator.json"
    write_json(path, results)
    return [path, *figures]


def pilot_factory(duration_s: float, seed: int):
    """The synthetic pilots of the demonstrations as a closed-loop controller (flight i % 3 per env)."""
    from flysquirrel.config import FlightConfig, TrajectoryConfig
    from flysquirrel.learn.pilot import PilotConfig, SyntheticPilot, draw_pilots

    cfg, flight = PilotConfig(seed=seed), FlightConfig()

    def make(env):
        draws = draw_pilots(cfg, PILOT_FLIGHTS, dt_s=env.model.dt_s)
        n = env.num_envs
        traj = TrajectoryConfig(**{**env.cfg.trajectory.__dict__, "duration_s": float(duration_s)})
        return SyntheticPilot(
            [draws[i % PILOT_FLIGHTS] for i in range(n)], [env.model.times[0]] * n, cfg=cfg,
            trajectories=[traj] * n, weight_n=flight.vehicle.weight_n, dt_s=env.model.dt_s,
            max_steps=int(env.model.num_steps.max()), device=env.device, dtype=env.dtype,
        )

    return make


def pilot_schedules(duration_s: float, seed: int) -> list[np.ndarray]:
    """The pilots' recorded wing actions for this duration (the demos' flights, re-flown from the same
    seed: the recordings of 2.6 s start at B, the drone's own action log covers the whole flight)."""
    from flysquirrel.learn.pilot import PilotConfig, fly_pilots

    flights = fly_pilots(DURATIONS_S, PILOT_FLIGHTS, PilotConfig(seed=seed), seed=seed)
    return [f.wing_cmd for f in flights if abs(f.duration_s - duration_s) < 1e-9]


def pooled(summaries: list[dict]) -> dict:
    """Pool equal-size groups' {metric: {mean, std, n}} into one (exact for population std)."""
    out = {}
    for metric in summaries[0]:
        cells = [s[metric] for s in summaries if s[metric]["mean"] is not None]
        if not cells:
            out[metric] = dict(summaries[0][metric])
            continue
        n = sum(c["n"] for c in cells)
        mean = sum(c["mean"] * c["n"] for c in cells) / n
        second = sum((c["std"] ** 2 + c["mean"] ** 2) * c["n"] for c in cells) / n
        out[metric] = {"mean": mean, "std": float(np.sqrt(max(second - mean**2, 0.0))), "n": n}
    return out


def evaluate_stage(run: Path, preset: ReproducePreset, duration_s: float, seed: int) -> list[Path]:
    from flysquirrel.evaluate import evaluate, fixed_factory, policy_factory
    from flysquirrel.learn.vae import load_base_policy
    from flysquirrel.learn.wing_policy import load_wing_policy

    policies = {m: load_wing_policy(policy_path(run, m, duration_s)) for m in MODES}
    base = load_base_policy(run / "base" / "model.pt")
    controllers = {
        "residual": policy_factory(policies["residual"]),
        "naive": policy_factory(policies["naive"]),
        "base": policy_factory(base),
        "pilot": pilot_factory(duration_s, seed),
        "open": fixed_factory("open"),
    }
    recorded = pilot_schedules(duration_s, seed)
    schedules = {f"pilot recording {i + 1}": s for i, s in enumerate(recorded)}
    logs: dict = {}
    with logged(run, f"evaluate-{tkey(duration_s)}"):
        result = evaluate(controllers, duration_s=duration_s, episodes=preset.episodes, seed=seed,
                          schedules=schedules, logs=logs)
    # Table III's "pilot" open loop: the three recordings replayed, pooled
    result["open_loop"]["pilot"] = pooled([result["open_loop"].pop(name) for name in schedules])
    flights = run / "results" / "flights"
    written = [save_npz(flights / f"T{tkey(duration_s)}-{name}.npz", **dataclasses.asdict(logs[name]))
               for name in ("nominal", "residual", "naive", "base")]
    pilots = np.stack(recorded)
    written.append(save_npz(flights / f"T{tkey(duration_s)}-pilot-actions.npz", actions=pilots))
    path = run / "results" / f"eval-T{tkey(duration_s)}.json"
    write_json(path, result)
    return [path, *written]


def save_npz(path: Path, **arrays: np.ndarray) -> Path:
    """Compressed .npz, atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return path


def load_log(path: Path):
    from flysquirrel.rollout import FlightLog

    with np.load(path) as z:
        return FlightLog(**{k: z[k] for k in z.files})


def experiments_stage(run: Path, preset: ReproducePreset, seed: int) -> list[Path]:
    from flysquirrel.evaluate import fixed_factory, policy_factory
    from flysquirrel.experiments.emergency_stop import run_emergency_stop
    from flysquirrel.experiments.generalization import run_unseen_durations
    from flysquirrel.experiments.opening_sweep import run_opening_sweep
    from flysquirrel.experiments.reality_gap import run_reality_gap
    from flysquirrel.learn.wing_policy import load_wing_policy

    residual = {d: load_wing_policy(policy_path(run, "residual", d)) for d in DURATIONS_S}
    n = preset.experiment_episodes
    with logged(run, "experiments"):
        unseen = run_unseen_durations(
            {f"residual ({tkey(d)} s policy)": policy_factory(p) for d, p in residual.items()},
            durations_s=preset.unseen_durations_s, episodes=n, seed=seed,
        )
        mid = residual[2.3]
        gap = run_reality_gap(
            {"residual (2.3 s policy)": policy_factory(mid), "opened at B": fixed_factory("after-b")},
            duration_s=2.3, episodes=n, seed=seed, randomize_coefs=True,
        )
        stop = run_emergency_stop({"residual (2.3 s policy)": policy_factory(mid)}, episodes=max(4, n // 4),
                                  seed=seed)
        sweep = run_opening_sweep(episodes=n, seed=seed)
    path = run / "results" / "experiments.json"
    write_json(path, {"opening_sweep": sweep, "unseen_durations": unseen, "reality_gap": gap,
                      "emergency_stop": stop})
    return [path]


# ---------------------------------------------------------------------------------- figures and report


def read_curve(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    keys = ("iteration", "return", "decreased_velocity", "v_B", "mean_action_accel")
    return {k: [float(r[k]) for r in rows] for k in keys if rows and k in rows[0]}


def figures_stage(run: Path, preset: ReproducePreset) -> list[Path]:
    from flysquirrel.config import TrajectoryConfig
    from flysquirrel.plots.actions import plot_wing_actions
    from flysquirrel.plots.animation import render_flight_gif
    from flysquirrel.plots.curves import plot_learning_curves
    from flysquirrel.plots.decel import plot_deceleration
    from flysquirrel.sim.trajectory import reference_times

    fig = run / "figures"
    flights = run / "results" / "flights"
    times = {tkey(d): reference_times(TrajectoryConfig(duration_s=d)) for d in DURATIONS_S}
    curves: dict[str, dict] = {"naive RL": {}, "pilots (mean of 3)": {}, "residual RL": {}, "base policy": {}}
    out = []
    for d in DURATIONS_S:
        t = tkey(d)
        logs = {name: load_log(flights / f"T{t}-{name}.npz") for name in ("nominal", "residual", "naive", "base")}
        time_s = logs["residual"].time_s[:-1]
        with np.load(flights / f"T{t}-pilot-actions.npz") as z:
            pilots = z["actions"]
        k = min(len(time_s), pilots.shape[1])
        curves["naive RL"][t] = (time_s, logs["naive"].wing_cmd[0])
        curves["pilots (mean of 3)"][t] = (time_s[:k], pilots[:, :k].mean(axis=0))
        curves["residual RL"][t] = (time_s, logs["residual"].wing_cmd[0])
        curves["base policy"][t] = (time_s, logs["base"].wing_cmd[0])
        out.append(plot_deceleration(
            {"residual": logs["residual"], "nominal (folded)": logs["nominal"]}, times[t].t_b,
            fig / f"fig8-T{t}.png", title=f"T = {t} s: deceleration, residual vs nominal"))
        if preset.gif and t == "2.3":
            out.append(render_flight_gif({"residual": logs["residual"], "nominal (folded)": logs["nominal"]},
                                         times[t], fig / "flight-T2.3.gif"))
    out.append(plot_wing_actions(curves, {t: tm.t_b for t, tm in times.items()}, fig / "fig7.png",
                                 title="Wing action a_t (nominal drone, closed loop)"))
    learning = {f"{m} T={tkey(d)}": read_curve(policy_path(run, m, d).parent / "metrics.csv")
                for m in MODES for d in DURATIONS_S}
    out.append(plot_learning_curves(learning, fig / "learning-curves.png"))
    return out


def figure_list(run: Path) -> list[dict]:
    fig = []
    for t in (tkey(d) for d in DURATIONS_S):
        fig.append({"section": "fig6", "path": f"figures/fig6-T{t}-folded.png",
                    "caption": f"T = {t} s, wings folded: reference vs actual"})
    fig.append({"section": "fig7", "path": "figures/fig7.png",
                "caption": "Wing action: naive RL, the pilots (mean of 3), residual RL and the base, nominal drone"})
    for t in (tkey(d) for d in DURATIONS_S):
        fig.append({"section": "fig8", "path": f"figures/fig8-T{t}.png",
                    "caption": f"T = {t} s: position and velocity during deceleration, residual vs nominal"})
    fig.append({"section": "training", "path": "figures/learning-curves.png",
                "caption": "PPO learning curves (per-iteration means over finished episodes)"})
    if (run / "figures" / "flight-T2.3.gif").exists():
        fig.append({"section": "animation", "path": "figures/flight-T2.3.gif",
                    "caption": "T = 2.3 s, side view: residual (top) and nominal (bottom); A-D marked"})
    return [f for f in fig if (run / f["path"]).exists()]


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())
