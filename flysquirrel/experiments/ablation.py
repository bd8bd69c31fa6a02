"""Residual-PPO ablation: which exploration and penalty settings let the residual improve on its base.

Each candidate is a set of TrainConfig overrides on a preset; every (candidate, duration, seed) is trained
(in a process pool), then every trained policy - its best validated snapshot (policy.pt) and its last
iterate (policy_last.pt) - flies the same test drones as the base, the oracle schedule and the folded drone
(one batch per duration). The table reports, per candidate and duration, the mean +- std over seeds of the
paired return difference to the base (R - R_base, same drones) and of v_B - v_E, and the share of the
oracle's gain over nominal that is reached.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing as mp
import re
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from flysquirrel.config import get_preset
from flysquirrel.eval.controllers import FOLDED, policy_factory, schedule_factory
from flysquirrel.eval.evaluate import fly_blocks
from flysquirrel.eval.oracle import search
from flysquirrel.io import write_json, write_text
from flysquirrel.learn.policy import load_wing_policy
from flysquirrel.learn.train import read_metrics, train
from flysquirrel.learn.vae import load_base_policy

CANDIDATES: dict[str, dict] = {
    "paper: std 0.3, white": {"init_std": 0.3},
    "std 0.05, white": {"init_std": 0.05},
    "std 0.05, AR(1) 0.1 s": {"init_std": 0.05, "exploration_noise": "ar1", "noise_correlation_steps": 24.0},
    "std 0.1, pink": {"init_std": 0.1, "exploration_noise": "pink"},
    "std 0.05, white, penalty on the mean": {"init_std": 0.05, "penalty_on": "mean"},
    "std 0.1, AR(1) 0.2 s, penalty on the mean": {"init_std": 0.1, "exploration_noise": "ar1",
                                                   "noise_correlation_steps": 48.0, "penalty_on": "mean"},
}


def slug(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def _train_one(base: str, out: str, preset: str, overrides: dict, duration_s: float, seed: int) -> str:
    import torch

    torch.set_num_threads(1)
    cfg = dataclasses.replace(get_preset(preset).train, mode="residual", duration_s=duration_s, seed=seed,
                              **overrides)
    if not (Path(out) / "policy.pt").exists():
        train(cfg, out=Path(out), base_path=Path(base), progress=False)
    return out


def run_ablation(base: Path, out: Path, *, candidates: dict[str, dict] = CANDIDATES,
                 durations_s: Sequence[float] = (2.0, 2.3, 2.6), seeds: int = 3, preset: str = "default",
                 episodes: int = 256, workers: int = 2, log: Callable[[str], None] = print) -> dict:
    """Train, evaluate and tabulate (module docstring); out/ablation.json and out/ablation.md."""
    out = Path(out)
    jobs = [(name, d, k) for name in candidates for d in durations_s for k in range(seeds)]

    def folder(name: str, d: float, k: int) -> Path:
        return out / slug(name) / f"T{d:.2f}-s{k}"

    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = {pool.submit(_train_one, str(base), str(folder(n, d, k)), preset, candidates[n], d, k): (n, d, k)
                   for n, d, k in jobs}
        for i, f in enumerate(concurrent.futures.as_completed(futures)):
            f.result()
            log(f"trained {i + 1}/{len(jobs)}: {futures[f]}")
    base_policy = load_base_policy(base)
    results: dict = {"preset": preset, "seeds": seeds, "episodes": episodes, "candidates": candidates, "cells": {}}
    for d in durations_s:
        oracle = search(d, episodes=64, seed=1000)
        factories = {"nominal": FOLDED, "base": policy_factory(base_policy),
                     "oracle": schedule_factory(np.asarray(oracle["schedule"]))}
        for n, dd, k in jobs:
            if dd == d:
                for snap in ("policy", "policy_last"):
                    factories[f"{n}|{snap}|{k}"] = policy_factory(load_wing_policy(folder(n, d, k) / f"{snap}.pt"))
        flown = fly_blocks(factories, duration_s=d, episodes=episodes, seed=0)
        ret = {name: m.episode_return for name, (m, _) in flown.items()}
        dv = {name: m.decreased_velocity for name, (m, _) in flown.items()}
        gain_r = float(np.mean(ret["oracle"] - ret["nominal"]))
        cell = {"base_vs_nominal_return": float(np.mean(ret["base"] - ret["nominal"])), "oracle_gain_return": gain_r,
                "oracle_open_rel_b_s": oracle["open_rel_b_s"], "candidates": {}}
        for n in candidates:
            entry = {}
            for snap in ("policy", "policy_last"):
                keys = [f"{n}|{snap}|{k}" for k in range(seeds)]
                d_ret = [float(np.mean(ret[key] - ret["base"])) for key in keys]
                d_dv = [float(np.mean(dv[key] - dv["base"])) for key in keys]
                share = [float(np.mean(ret[key] - ret["nominal"])) / gain_r for key in keys]
                entry[snap] = {"return_minus_base": d_ret, "dv_minus_base": d_dv, "oracle_share": share}
            cell["candidates"][n] = entry
        results["cells"][f"{d:.1f}"] = cell
        log(f"evaluated T = {d} s")
    write_json(out / "ablation.json", results)
    write_text(out / "ablation.md", markdown(results))
    return results


def _ms(values: list[float], digits: int = 3) -> str:
    v = np.asarray(values)
    return f"{v.mean():+.{digits}f} ± {v.std(ddof=1) if v.size > 1 else 0.0:.{digits}f}"


def markdown(results: dict) -> str:
    """The ablation table: per candidate and duration, best snapshot and last iterate."""
    durations = list(results["cells"])
    lines = [f"Residual PPO ablation, preset `{results['preset']}`, {results['seeds']} seed(s), "
             f"{results['episodes']} test drones per duration (paired with the base).", "",
             "| candidate | snapshot | " + " | ".join(f"T = {d} s: R − R_base / oracle share" for d in durations)
             + " |", "|---|---|" + "---|" * len(durations)]
    for n in results["candidates"]:
        for snap, label in (("policy", "best on validation"), ("policy_last", "last iterate")):
            cells = [f"{_ms(results['cells'][d]['candidates'][n][snap]['return_minus_base'])} / "
                     f"{100 * np.mean(results['cells'][d]['candidates'][n][snap]['oracle_share']):.0f} %"
                     for d in durations]
            lines.append(f"| {n} | {label} | " + " | ".join(cells) + " |")
    lines += ["", "| T | base R − nominal R | oracle R − nominal R | oracle opens at t_B + |", "|---|---|---|---|"]
    for d in durations:
        c = results["cells"][d]
        lines.append(f"| {d} s | {c['base_vs_nominal_return']:+.3f} | {c['oracle_gain_return']:+.3f} | "
                     f"{c['oracle_open_rel_b_s']:+.3f} s |")
    return "\n".join(lines) + "\n"


def validation_cell(folders: Sequence[Path]) -> str:
    """'best - base / last - base (best at iteration)' over training folders (one per seed): the deterministic
    return on the trainings' own validation drones (train.eval_episodes, seeds disjoint from training and
    test), minus iteration 0's (the base alone); mean +- std over seeds."""
    best, last, at = [], [], []
    for folder in folders:
        rows = read_metrics(folder / "metrics.csv", keys=("iteration", "best_val_return"))
        base = rows["best_val_return"][0]
        summary = json.loads((folder / "summary.json").read_text())
        final = (summary.get("final_validation") or {}).get("val_return")  # after the loop (newer runs)
        final = summary["last"]["val_return"] if final is None else final
        # the best over every validated snapshot, the last iterate included: summary["best"] (newer runs), the
        # chosen policy when it is the best snapshot, else the last loop row (which misses the final validation)
        chosen = summary.get("policy") or {}
        top = summary.get("best") or (chosen if chosen.get("snapshot") == "best" else None)
        if top is None:
            top = {"val_return": summary["last"]["best_val_return"], "iteration": summary["last"]["best_iteration"]}
        best.append(top["val_return"] - base)
        last.append(final - base)
        at.append(int(top["iteration"]))
    if not best:
        return "—"
    fmt = (lambda v: f"{v[0]:+.3f}") if len(best) == 1 else _ms
    return f"{fmt(best)} / {fmt(last)} ({', '.join(map(str, at))})"


def validation_markdown(out: Path, *, candidates: dict[str, dict] = CANDIDATES,
                        durations_s: Sequence[float] = (2.0, 2.3, 2.6), extra: dict[str, str] | None = None) -> str:
    """The table from the trainings' own validation (no test flights), per candidate and duration
    (`validation_cell`); `extra` adds rows {label: run folder of `reproduce`} of its residual trainings."""
    out = Path(out)
    lines = ["| candidate | " + " | ".join(f"T = {d:.1f} s" for d in durations_s) + " |",
             "|---|" + "---|" * len(durations_s)]
    rows = {name: [sorted((out / slug(name)).glob(f"T{d:.2f}-s*")) for d in durations_s] for name in candidates}
    for label, run in (extra or {}).items():
        rows[label] = [sorted((Path(run) / "train").glob(f"residual-T{d:.2f}-s*")) for d in durations_s]
    for name, per_duration in rows.items():
        lines.append(f"| {name} | " + " | ".join(validation_cell(f) for f in per_duration) + " |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # python -m flysquirrel.experiments.ablation BASE OUT [SEEDS] | --validation OUT
    import sys

    if sys.argv[1] == "--validation":  # --validation OUT [LABEL=REPRODUCE_RUN ...]
        extra_runs = dict(arg.split("=", 1) for arg in sys.argv[3:])
        print(validation_markdown(Path(sys.argv[2]), extra=extra_runs), end="")
        raise SystemExit(0)
    out_dir = Path(sys.argv[2])
    res = run_ablation(Path(sys.argv[1]), out_dir, seeds=int(sys.argv[3]) if len(sys.argv) > 3 else 1)
    print(json.dumps({k: v for k, v in res.items() if k != "cells"}))
