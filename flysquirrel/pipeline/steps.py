"""The stages of `flysquirrel reproduce`, each a function of files in the run folder to files in it.

    demos        pilot flights -> mocap CSVs -> import -> augmented demos/demos.h5
    pretrain     demos.h5 -> base/model.pt (Transformer-VAE)
    train        base/model.pt -> train/<mode>-T<T>/policy.pt, residual and naive, per duration
    simulator    fixed wings (folded, opened at B, always open) -> results/simulator.json, Fig. 6
    evaluate     policies -> results/eval-T<T>.json (Table III, closed and open loop) and
                 results/flights/T<T>-<name>.npz (nominal-drone flights for the figures)
    oracle       fixed schedules -> results/oracle-T<T>.json (the best step schedule, nominal and randomized)
    ensemble, variants, experiments: the stages beyond the paper's tables, in pipeline.beyond
    figures      results files -> figures/ (Fig. 7, Fig. 8, learning curves, the GIF)

Each stage writes its own progress lines through `log` (the plan puts them in logs/<stage>.log and
echoes them on the console). `pipeline.results` assembles results.json from these files.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flysquirrel import paper
from flysquirrel.config import (
    AugmentConfig,
    FlightConfig,
    PilotConfig,
    Preset,
    RewardConfig,
    TrainConfig,
    TrajectoryConfig,
    get_preset,
    seeds,
)
from flysquirrel.demos.generate import generate_demos
from flysquirrel.demos.importer import flight_name
from flysquirrel.demos.mocap import read_action_csv
from flysquirrel.demos.pilot import SyntheticPilot, draw_pilots, fly_pilots
from flysquirrel.eval.controllers import fixed_factory, policy_factory, schedule_factory
from flysquirrel.eval.evaluate import NOMINAL, evaluate, fly_blocks, nominal_flights
from flysquirrel.eval.oracle import fly_schedules, search
from flysquirrel.io import save_npz, write_json
from flysquirrel.learn.policy import load_wing_policy
from flysquirrel.learn.pretrain import can_resume, pretrain
from flysquirrel.learn.train import checkpoint_resumable, read_metrics, train
from flysquirrel.learn.vae import load_base_policy
from flysquirrel.plots.actions import plot_wing_actions
from flysquirrel.plots.animation import render_flight_gif
from flysquirrel.plots.curves import CSV_KEYS, plot_learning_curves, plot_validation_curves
from flysquirrel.plots.decel import plot_deceleration
from flysquirrel.plots.flight import plot_flight
from flysquirrel.rollout import FlightLog, pooled_stats
from flysquirrel.sim.trajectory import reference_times

Log = Callable[[str], None]

MODES = ("residual", "naive")
RESIDUAL, NAIVE, BASE, PILOT, OPEN, AFTER_B, ORACLE = "residual", "naive", "base", "pilot", "open", "after-b", "oracle"
TABLE_CONTROLLERS = (RESIDUAL, NOMINAL, NAIVE, BASE, PILOT, OPEN, AFTER_B, ORACLE)
"""The controllers of Table III (results.json: table3[T][loop][name]); nominal = wings always folded; residual
and naive pool their training seeds (their per-seed values under "seeds")."""
LOGGED_FLIGHTS = (NOMINAL, RESIDUAL, NAIVE, BASE, ORACLE)
"""Controllers whose nominal-drone flight is kept as results/flights/T<T>-<name>.npz (the figures)."""
WING_MODES = ("folded", "after-b", "open")
PILOT_FLIGHTS = paper.DEMO_FLIGHTS_PER_DURATION


@dataclass(frozen=True)
class RunSpec:
    """What decides a run's numbers: the run folder, the preset, the seed, the device and the flight config."""

    out: Path
    preset_name: str
    seed: int = 0
    device: str = "cpu"
    flight: FlightConfig = field(default_factory=FlightConfig)

    @property
    def preset(self) -> Preset:
        return get_preset(self.preset_name)


def tkey(duration_s: float) -> str:
    return f"{duration_s:.1f}"


def policy_path(run: Path, mode: str, duration_s: float, seed_index: int = 0) -> Path:
    return run / "train" / f"{mode}-T{duration_s:.2f}-s{seed_index}" / "policy.pt"


def seeded(name: str, seed_index: int) -> str:
    """The evaluation's name of one training seed's policy: residual -> residual-s1."""
    return f"{name}-s{seed_index}"


def flight_path(run: Path, duration_s: float, name: str) -> Path:
    return run / "results" / "flights" / f"T{tkey(duration_s)}-{name}.npz"


def read_json(path: Path) -> dict:
    return json.loads(Path(path).read_text())


# ---------------------------------------------------------------------------------- learning


def demos_settings(spec: RunSpec) -> dict:
    """Everything the demos stage reads besides the flight config (its configs whole, the pilots' and the
    augmentation's defaults included): the stage runs from it and its cache key is derived from it, so a
    changed default reruns the demonstrations."""
    return {"seed": spec.seed, "pilot": PilotConfig(seed=spec.seed),
            "augment": AugmentConfig(copies=spec.preset.copies, seed=spec.seed),
            "durations_s": paper.DURATIONS_S, "flights_per_duration": paper.DEMO_FLIGHTS_PER_DURATION}


def demos_stage(spec: RunSpec, log: Log) -> list[Path]:
    out = spec.out / "demos"
    summary = generate_demos(out, **demos_settings(spec), flight=spec.flight, force=True)
    log(f"{summary['num_trajectories']} trajectories ({summary['num_flights']} flights) in "
        f"{summary['wall_s']['total_s']:.1f} s -> {summary['path']}")
    return [out / "demos.h5", out / "manifest.json"]


def pretrain_stage(spec: RunSpec, log: Log) -> list[Path]:
    cfg = dataclasses.replace(spec.preset.pretrain, seed=spec.seed)
    out, data = spec.out / "base", spec.out / "demos" / "demos.h5"
    resume = can_resume(out, cfg, data)  # an interrupted pretraining of these settings continues
    log("resuming from base/checkpoint.pt" if resume else "starting")
    pretrain(data, out, cfg, resume=resume, force=not resume, progress=False, log=log)
    return [out / "model.pt"]


def train_config(preset: Preset, mode: str, duration_s: float, seed: int, device: str) -> TrainConfig:
    return dataclasses.replace(preset.train, mode=mode, duration_s=duration_s, seed=seed, device=device)


def train_stage(spec: RunSpec, mode: str, duration_s: float, seed_index: int, log: Log) -> list[Path]:
    """One policy: training seed = run seed + seed_index."""
    cfg = train_config(spec.preset, mode, duration_s, spec.seed + seed_index, spec.device)
    out = policy_path(spec.out, mode, duration_s, seed_index).parent
    base = spec.out / "base" / "model.pt" if mode == RESIDUAL else None
    resume = checkpoint_resumable(out / "checkpoint.pt", cfg)  # an interrupted run resumes exactly
    if not resume:
        shutil.rmtree(out, ignore_errors=True)
    log("resuming from its checkpoint" if resume else "starting")
    train(cfg, out=out, base_path=base, resume=resume, progress=False, log=log, flight=spec.flight)
    return [out / "policy.pt", out / "metrics.csv"]


# ---------------------------------------------------------------------------------- evaluation


def simulator_stage(spec: RunSpec, log: Log) -> list[Path]:
    """Fly T in {2.0, 2.3, 2.6} s with each fixed wing mode; nominal and randomized coefficients (the
    modes side by side in one batch, on the same draws)."""
    out, flight, episodes, seed = spec.out, spec.flight, spec.preset.episodes, spec.seed
    results: dict = {"schema": "flysquirrel.results.simulator/1", "episodes": episodes, "seed": seed, "cells": {}}
    figures = []
    modes = {mode: fixed_factory(mode) for mode in WING_MODES}
    for duration in paper.DURATIONS_S:
        nominal_dv, residual_dv = paper.table3(duration)
        cell: dict = {"paper_nominal": nominal_dv, "paper_residual": residual_dv}
        nominal = nominal_flights(modes, duration_s=duration, flight=flight)
        randomized = fly_blocks(modes, duration_s=duration, episodes=episodes, seed=seed, flight=flight)
        for mode in WING_MODES:
            metrics, flight_log, _ = nominal[mode]
            cell[mode] = {
                "nominal_coefs": metrics,
                "randomized": randomized[mode][0].summary(),
            }
            if mode in ("folded", "after-b"):
                figures.append(plot_flight(
                    flight_log,
                    reference_times(TrajectoryConfig(duration_s=duration)),
                    out / "figures" / f"fig6-T{duration:.1f}-{mode}.png",
                    thrust_max_n=flight.vehicle.thrust_max_n,
                    title=f"T = {duration} s, wings {mode}: v_B - v_E = "
                    f"{metrics['decreased_velocity']:.3f} m/s (paper nominal {nominal_dv})",
                ))
        log(f"T = {duration} s: folded {cell['folded']['nominal_coefs']['decreased_velocity']:.4f}, "
            f"opened at B {cell['after-b']['nominal_coefs']['decreased_velocity']:.4f} m/s (nominal coefficients)")
        results["cells"][tkey(duration)] = cell
    path = out / "results" / "simulator.json"
    write_json(path, results)
    return [path, *figures]


def pilot_factory(duration_s: float, seed: int, flight: FlightConfig):
    """The synthetic pilots of the demonstrations as a closed-loop controller (flight i % 3 per env)."""
    cfg = PilotConfig(seed=seed)

    def make(env):
        draws = draw_pilots(cfg, PILOT_FLIGHTS, dt_s=env.model.dt_s)
        n = env.num_envs
        traj = dataclasses.replace(env.cfg.trajectory, duration_s=float(duration_s))
        return SyntheticPilot(
            [draws[i % PILOT_FLIGHTS] for i in range(n)], [env.model.times[0]] * n, cfg=cfg,
            trajectories=[traj] * n, weight_n=flight.vehicle.weight_n, dt_s=env.model.dt_s,
            max_steps=int(env.model.num_steps.max()), device=env.device, dtype=env.dtype,
        )

    return make


def pilot_schedules(duration_s: float, seed: int, flight: FlightConfig, *, mocap: Path | None = None
                    ) -> list[np.ndarray]:
    """The pilots' recorded wing actions for this duration: the drone logs `<T>_f<k>_actions.csv` the demos stage
    wrote into `mocap` (whole flights, also for the 2.6 s takes that start at B; written at full precision, so
    the replay is the flight's own), or, without that folder, the demos' flights re-flown from the same seed."""
    if mocap is not None and Path(mocap).is_dir():
        return [read_action_csv(Path(mocap) / f"{flight_name(duration_s, k)}_actions.csv")[1]
                for k in range(1, PILOT_FLIGHTS + 1)]
    flights = fly_pilots(paper.DURATIONS_S, PILOT_FLIGHTS, PilotConfig(seed=seed), seed=seed, flight=flight)
    return [f.wing_cmd for f in flights if abs(f.duration_s - duration_s) < 1e-9]


def oracle_path(run: Path, duration_s: float) -> Path:
    return run / "results" / f"oracle-T{tkey(duration_s)}.json"


def oracle_stage(spec: RunSpec, duration_s: float, log: Log) -> list[Path]:
    """The best step schedule for the nominal drone and for randomized drones (validation draws, seed + 1000:
    the test draws of the evaluation are others), `eval.oracle.search`."""
    preset, seed, flight = spec.preset, spec.seed, spec.flight
    nominal = search(duration_s, episodes=1, randomize=False, seed=seeds.stream(seed, seeds.ORACLE),
                     coarse=preset.oracle_coarse, flight=flight)
    log(f"nominal drone: open at t_B {nominal['open_rel_b_s']:+.4f} s, R {nominal['return']['mean']:.3f}")
    randomized = search(duration_s, episodes=preset.oracle_episodes, seed=seeds.stream(seed, seeds.ORACLE),
                        coarse=preset.oracle_coarse, flight=flight)
    log(f"randomized ({preset.oracle_episodes} drones): open at t_B {randomized['open_rel_b_s']:+.4f} s, "
        f"R {randomized['return']['mean']:.3f}")
    # the oracle's return on each training seed's validation draws: the dashed line of the learning curves
    validation = {}
    for k in range(preset.seeds):
        val_seed = seeds.stream(seed + k, seeds.VALIDATION)
        returns = fly_schedules(np.asarray([randomized["schedule"]]), duration_s=duration_s,
                                episodes=preset.train.eval_episodes, seed=val_seed, flight=flight,
                                randomize=True, reward=RewardConfig())
        validation[str(k)] = float(returns.mean())
    path = oracle_path(spec.out, duration_s)
    write_json(path, {"nominal": nominal, "randomized": randomized, "validation_return": validation})
    return [path]


def evaluate_stage(spec: RunSpec, duration_s: float, log: Log) -> list[Path]:
    run, preset, seed, flight = spec.out, spec.preset, spec.seed, spec.flight
    controllers = {}
    for mode in MODES:
        for k in range(preset.seeds):
            controllers[seeded(mode, k)] = policy_factory(load_wing_policy(policy_path(run, mode, duration_s, k)))
    oracle = read_json(oracle_path(run, duration_s))["randomized"]
    controllers |= {
        BASE: policy_factory(load_base_policy(run / "base" / "model.pt")),
        PILOT: pilot_factory(duration_s, seed, flight),
        OPEN: fixed_factory("open"),
        AFTER_B: fixed_factory("after-b"),
        ORACLE: schedule_factory(np.asarray(oracle["schedule"])),
    }
    recorded = pilot_schedules(duration_s, seed, flight, mocap=spec.out / "demos" / "mocap")
    schedules = {f"pilot recording {i + 1}": s for i, s in enumerate(recorded)}
    logs: dict = {}
    result = evaluate(controllers, duration_s=duration_s, episodes=preset.episodes, seed=seed, schedules=schedules,
                      flight=flight, logs=logs, progress=log, per_episode=("episode_return", "decreased_velocity"))
    # Table III's "pilot" open loop: the three recordings replayed, pooled
    recordings = [result["open_loop"].pop(name) for name in schedules]
    result["open_loop"][PILOT] = {m: pooled_stats([r[m] for r in recordings]) for m in recordings[0]}
    logs[RESIDUAL], logs[NAIVE] = logs[seeded(RESIDUAL, 0)], logs[seeded(NAIVE, 0)]  # the figures' seed
    written = [logs[name].save(flight_path(run, duration_s, name)) for name in LOGGED_FLIGHTS]
    written.append(save_npz(flight_path(run, duration_s, "pilot-actions"), actions=np.stack(recorded)))
    path = run / "results" / f"eval-T{tkey(duration_s)}.json"
    write_json(path, result)
    cl = result["closed_loop"]
    log("v_B - v_E closed loop: " + ", ".join(f"{n} {cl[n]['decreased_velocity']['mean']:.3f}" for n in cl))
    return [path, *written]


# ---------------------------------------------------------------------------------- figures


def figures_stage(spec: RunSpec, log: Log) -> list[Path]:
    run, preset = spec.out, spec.preset
    fig = run / "figures"
    times = {tkey(d): reference_times(TrajectoryConfig(duration_s=d)) for d in paper.DURATIONS_S}
    curves: dict[str, dict] = {"naive RL": {}, "pilots (mean of 3)": {}, "residual RL": {}, "base policy": {}}
    out = []
    for d in paper.DURATIONS_S:
        t = tkey(d)
        logs = {name: FlightLog.load(flight_path(run, d, name)) for name in LOGGED_FLIGHTS}
        time_s = logs[RESIDUAL].time_s[:-1]
        with np.load(flight_path(run, d, "pilot-actions")) as z:
            pilots = z["actions"]
        k = min(len(time_s), pilots.shape[1])
        curves["naive RL"][t] = (time_s, logs[NAIVE].wing_cmd[0])
        curves["pilots (mean of 3)"][t] = (time_s[:k], pilots[:, :k].mean(axis=0))
        curves["residual RL"][t] = (time_s, logs[RESIDUAL].wing_cmd[0])
        curves["base policy"][t] = (time_s, logs[BASE].wing_cmd[0])
        out.append(plot_deceleration(
            {"residual": logs[RESIDUAL], "nominal (folded)": logs[NOMINAL]}, times[t].t_b,
            fig / f"fig8-T{t}.png", title=f"T = {t} s: deceleration, residual vs nominal"))
        if preset.gif and t == "2.3":
            log("side-view animation")
            out.append(render_flight_gif({"residual": logs[RESIDUAL], "nominal (folded)": logs[NOMINAL]},
                                         times[t], fig / "flight-T2.3.gif"))
    out.append(plot_wing_actions(curves, {t: tm.t_b for t, tm in times.items()}, fig / "fig7.png",
                                 title="Wing action a_t (nominal drone, closed loop)"))
    learning = {f"{m} T={tkey(d)}": read_metrics(policy_path(run, m, d, 0).parent / "metrics.csv", keys=CSV_KEYS)
                for m in MODES for d in paper.DURATIONS_S}
    out.append(plot_learning_curves(learning, fig / "learning-curves.png"))
    validation, lines = {}, {}
    for d in paper.DURATIONS_S:  # seed 0 of each mode, on its validation draws, beside the oracle and the base
        runs = {m: read_metrics(policy_path(run, m, d, 0).parent / "metrics.csv", keys=("iteration", "val_return"))
                for m in MODES}
        validation[tkey(d)] = runs
        base_r = next((r for r in runs[RESIDUAL].get("val_return", []) if r == r), None)  # iteration 0 = base
        lines[tkey(d)] = {"oracle": read_json(oracle_path(run, d))["validation_return"]["0"]}
        if base_r is not None:
            lines[tkey(d)]["base"] = base_r
    out.append(plot_validation_curves(validation, lines, fig / "validation-curves.png"))
    return out


def artifacts_stage(spec: RunSpec, log: Log) -> list[Path]:
    """What a user takes away besides the report: the ONNX export of every trained policy (exports/), the wing
    mechanism (wing.png), the pilots' wing actions beside the base policy, the side-by-side MP4."""
    from flysquirrel.demos.dataset import read_originals
    from flysquirrel.eval.demos import fly_policy_curves
    from flysquirrel.learn.export import export_onnx
    from flysquirrel.plots.demos import plot_demos
    from flysquirrel.plots.video import render_flight_mp4
    from flysquirrel.plots.wing import plot_wing, wing_rows
    from flysquirrel.sim.wing import switch_opening

    run, preset = spec.out, spec.preset
    out = []
    for mode in MODES:
        for d in paper.DURATIONS_S:
            for k in range(preset.seeds):
                src = policy_path(run, mode, d, k)
                dst = run / "exports" / f"{src.parent.name}.onnx"
                export_onnx(load_wing_policy(src), dst, force=True, exporter="torchscript", source=str(src))
                out.append(dst)
    log(f"{len(out)} policies exported to ONNX (checked against torch)")
    geom = spec.flight.wing
    out.append(plot_wing(geom, wing_rows(geom, 6), switch_opening(geom), run / "figures" / "wing.png"))
    groups = read_originals(run / "demos" / "demos.h5")
    curves, _ = fly_policy_curves(run / "base" / "model.pt", tuple(groups), label="base")
    out.append(plot_demos(groups, run / "figures" / "demos-actions.png", policies=curves))
    if preset.video_fps:
        log(f"side-by-side MP4 at {preset.video_fps} fps")
        logs = {"residual": FlightLog.load(flight_path(run, 2.3, RESIDUAL)),
                "nominal (folded)": FlightLog.load(flight_path(run, 2.3, NOMINAL))}
        out.append(render_flight_mp4(logs, reference_times(TrajectoryConfig(duration_s=2.3)),
                                     run / "figures" / "flight-T2.3.mp4", fps=preset.video_fps))
    return out


def figure_list(run: Path) -> list[dict]:
    fig = []
    for t in (tkey(d) for d in paper.DURATIONS_S):
        fig.append({"section": "fig6", "path": f"figures/fig6-T{t}-folded.png",
                    "caption": f"T = {t} s, wings folded: reference vs actual"})
    fig.append({"section": "fig7", "path": "figures/fig7.png",
                "caption": "Wing action: naive RL, the pilots (mean of 3), residual RL and the base, nominal drone"})
    fig.append({"section": "fig7", "path": "figures/fig7-servo.png",
                "caption": "Wing action with the real (MG92B) and an ideal servo: the best step schedule and the "
                           "residual policy, nominal drone"})
    for t in (tkey(d) for d in paper.DURATIONS_S):
        fig.append({"section": "fig8", "path": f"figures/fig8-T{t}.png",
                    "caption": f"T = {t} s: position and velocity during deceleration, residual vs nominal"})
    fig.append({"section": "training", "path": "figures/learning-curves.png",
                "caption": "PPO learning curves (per-iteration means over finished episodes)"})
    fig.append({"section": "training", "path": "figures/validation-curves.png",
                "caption": "Deterministic return on the validation draws during training (seed 0); dashed: the "
                           "oracle schedule, dotted: the base policy (iteration 0)"})
    fig.append({"section": "wing", "path": "figures/wing.png",
                "caption": "The wing mechanism: linkage and membrane at several openings, area and centroid"})
    fig.append({"section": "wing", "path": "figures/demos-actions.png",
                "caption": "The pilots' wing actions (thin, mean black) and the base policy flown closed loop"})
    if (run / "figures" / "flight-T2.3.gif").exists():
        fig.append({"section": "animation", "path": "figures/flight-T2.3.gif",
                    "caption": "T = 2.3 s, side view: residual (top) and nominal (bottom); A-D marked"})
    return [f for f in fig if (run / f["path"]).exists()]
