"""results.json (schema flysquirrel.results/1) assembled from the stage files of a run folder.

Every number in it was measured in that run; the paper's values sit beside them, labelled paper_*.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import time
from importlib import metadata
from pathlib import Path

import numpy as np

from flysquirrel import paper
from flysquirrel.config import FlightConfig
from flysquirrel.config.files import replace_from_dict
from flysquirrel.eval.evaluate import NOMINAL
from flysquirrel.io import code_version
from flysquirrel.pipeline.steps import (
    AFTER_B,
    BASE,
    NAIVE,
    OPEN,
    ORACLE,
    PILOT,
    RESIDUAL,
    TABLE_CONTROLLERS,
    figure_list,
    read_json,
    tkey,
)
from flysquirrel.rollout import paired_stats, pooled_stats
from flysquirrel.sim.margins import lag_compensation, loop_margins

SCHEMA = "flysquirrel.results/1"
DURATIONS_S = paper.DURATIONS_S


def versions() -> dict:
    out = {"python": platform.python_version()}
    for name, dist in (("flysquirrel", "flysquirrel"), ("torch", "torch"), ("numpy", "numpy"),
                       ("rsl_rl", "rsl-rl-lib"), ("gymnasium", "gymnasium"), ("mujoco", "mujoco")):
        try:
            out[name] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


SEEDED = (RESIDUAL, NAIVE)
"""Controllers trained per seed: their cells pool the seeds and list each seed's value."""
PAIRS = ((RESIDUAL, BASE), (RESIDUAL, PILOT), (RESIDUAL, NOMINAL), (RESIDUAL, ORACLE), (NAIVE, NOMINAL),
         (BASE, NOMINAL), (ORACLE, NOMINAL))
"""Paired differences a - b on the same test drones (closed loop): what the report compares."""
PAIR_METRICS = {"episode_return": "R", "decreased_velocity": "v_B − v_E"}


def _names(loop: dict, name: str) -> list[str]:
    """The evaluation names of a controller: its seeds for a trained one (residual-s0, ...), else itself."""
    seeds = sorted((k for k in loop if k.startswith(name + "-s") and k[len(name) + 2:].isdigit()),
                   key=lambda k: int(k.rsplit("-s", 1)[1]))
    return seeds if name in SEEDED else [name] if name in loop else []


def cell(loop: dict, name: str, metric: str) -> dict | None:
    """{mean, std, n} of one controller's metric; a trained one pools its seeds (exact: they fly the same
    number of drones) and adds "seeds" (each seed's mean) and "seed_std" (their sample std)."""
    names = _names(loop, name)
    if not names:
        return None
    if name not in SEEDED:
        return dict(loop[name][metric])
    per_seed = [loop[n][metric] for n in names]
    out = pooled_stats(per_seed)
    means = [s["mean"] for s in per_seed if s["mean"] is not None]
    out["seeds"] = means
    out["seed_std"] = float(np.std(means, ddof=1)) if len(means) > 1 else None
    return out


def paired(per_episode: dict, a: str, b: str, metric: str) -> dict | None:
    """paired_stats of a - b over the same drones; a trained `a` pairs each seed with `b` (all seeds' pairs
    pooled) and lists each seed's mean difference; None if either is missing."""
    names_a, names_b = _names(per_episode, a), _names(per_episode, b)
    if not names_a or not names_b:
        return None
    partner = np.concatenate([per_episode[names_b[0]][metric]] * len(names_a)) if len(names_b) == 1 else \
        np.concatenate([per_episode[n][metric] for n in names_b])
    mine = np.concatenate([per_episode[n][metric] for n in names_a])
    out = paired_stats(mine, partner)
    if len(names_a) > 1:
        b_values = np.asarray(per_episode[names_b[0]][metric])
        out["seeds"] = [float(np.mean(np.asarray(per_episode[n][metric]) - b_values)) for n in names_a]
    return out


def oracle_share(table_cell: dict, metric_cells: dict) -> dict:
    """Each controller's share of the oracle's gain over nominal, (c - nominal) / (oracle - nominal), on the
    return R and on v_B - v_E (closed loop, test drones)."""
    out = {}
    for metric, cells in metric_cells.items():
        nominal, oracle = cells.get(NOMINAL), cells.get(ORACLE)
        if not nominal or not oracle or abs(oracle["mean"] - nominal["mean"]) < 1e-12:
            continue
        for name, c in cells.items():
            if c is not None and name != NOMINAL:
                out.setdefault(name, {})[metric] = (c["mean"] - nominal["mean"]) / (oracle["mean"] - nominal["mean"])
    return out


def table3(run: Path) -> tuple[dict, dict]:
    table, metrics = {}, {}
    for d in DURATIONS_S:
        ev = read_json(run / "results" / f"eval-T{tkey(d)}.json")
        paper_nominal, paper_residual = paper.table3(d)
        entry = {"paper_residual": paper_residual, "paper_nominal": paper_nominal}
        for loop in ("closed_loop", "open_loop"):
            cells = {n: cell(ev[loop], n, "decreased_velocity") for n in TABLE_CONTROLLERS}
            entry[loop] = {n: c for n, c in cells.items() if c is not None}
        returns = {n: cell(ev["closed_loop"], n, "episode_return") for n in TABLE_CONTROLLERS}
        entry["return"] = {n: c for n, c in returns.items() if c is not None}
        per_episode = ev.get("per_episode", {})
        entry["paired"] = {f"{a} − {b}: {label}": paired(per_episode, a, b, m) for m, label in PAIR_METRICS.items()
                           for a, b in PAIRS if _names(per_episode, a) and _names(per_episode, b)}
        entry["oracle_share"] = oracle_share(entry, {"episode_return": entry["return"],
                                                     "decreased_velocity": entry["closed_loop"]})
        table[tkey(d)] = entry
        metrics[tkey(d)] = {
            n: {k: cell(ev["closed_loop"], n, k) for k in ("v_B", "v_E", "mean_action_accel", "opening_time_rel_b_s")}
            for n in TABLE_CONTROLLERS if _names(ev["closed_loop"], n)
        }
    return table, metrics


def training(run: Path) -> dict:
    out = {}
    for folder in sorted((run / "train").iterdir()):
        s = read_json(folder / "summary.json")
        out[folder.name] = {
            "wall_s": s["wall_s"],
            "iterations": s["iterations"],
            "iteration_s": s["wall_s"] / max(s["iterations"], 1),
            "num_envs": s["config"]["num_envs"],
            "seed": s["config"]["seed"],
            "final_decreased_velocity": s["last"].get("decreased_velocity"),
            "final_mean_action_accel": s["last"].get("mean_action_accel"),
            "policy_snapshot": s.get("policy", {}).get("snapshot"),
            "policy_iteration": s.get("policy", {}).get("iteration"),
            "policy_val_return": s.get("policy", {}).get("val_return"),
        }
    return out


def fixed_wings_table(run: Path) -> dict:
    sim = read_json(run / "results" / "simulator.json")
    rows = []
    for t, c in sim["cells"].items():
        row = [t, c["paper_nominal"]]
        for mode in ("folded", "after-b", "open"):
            row.append(round(c[mode]["nominal_coefs"]["decreased_velocity"], 4))
        rows.append(row)
    return {
        "title": "Fixed wing schedules (nominal coefficients)",
        "description": "v_B - v_E in m/s with the wings always folded (the calibrated nominal drone), opened "
        "at B (a = 1 from the first step at or after t_B) and always open, k_L = k_D = 1.",
        "columns": ["T [s]", "paper nominal", "folded", "opened at B", "always open"],
        "rows": rows,
    }


def discussion(table: dict, metrics: dict) -> list[str]:
    """Short paragraphs computed from this run's numbers (no canned claims)."""
    paras = []
    parts = []
    for t, c in table.items():
        cl = c["closed_loop"]
        if "residual" in cl and "nominal" in cl:
            gain = cl["residual"]["mean"] - cl["nominal"]["mean"]
            paper_gain = c["paper_residual"] - c["paper_nominal"]
            parts.append(f"{t} s: {gain:+.3f} m/s (paper {paper_gain:+.3f})")
    if parts:
        paras.append("Gain of the residual policy over the nominal drone in decreased velocity, closed loop, "
                     "randomized coefficients: " + "; ".join(parts) + ".")
    timing = []
    for t, m in metrics.items():  # one short line per duration: who opens when, and how much before B
        cells = []
        for name in ("residual", "base", "pilot", "naive"):
            if name in m:
                o, a = m[name]["opening_time_rel_b_s"]["mean"], m[name]["mean_action_accel"]["mean"]
                never = o is None or (isinstance(o, float) and math.isnan(o))
                cells.append(f"{name} {'never opens' if never else f'opens at t_B {o:+.3f} s'} (a {a:.3f}).")
        timing.append(f"T = {t} s: " + " ".join(cells))
    if timing:
        paras.append("When the wings open: the first a >= 0.5, relative to t_B (negative: before the end of "
                     "acceleration). In brackets: the mean a during acceleration. Policy metrics has the spread.")
        paras += timing
    return paras


def timing_discussion(table: dict, sweep: dict) -> list[str]:
    """Where the simulation disagrees with the paper's premise, from the opening-time sweep."""
    best = {t: v["best_offset_s"] for t, v in sweep.get("data", {}).items()}
    if not best:
        return []
    cmp, diffs = [], []
    for t, c in table.items():
        cl = c["closed_loop"]
        if "residual" in cl and "base" in cl:
            diffs.append(cl["base"]["mean"] - cl["residual"]["mean"])
            cmp.append(f"{t} s: {diffs[-1]:+.3f} m/s")
    verdict = ("brakes more than" if diffs and min(diffs) > 0 else
               "brakes less than" if diffs and max(diffs) < 0 else "compares with")
    text = (
        "The paper's premise is that opening the wings before B costs speed. In this simulator the step schedule "
        "that maximizes the paper's reward opens at t_B " + ", ".join(f"{o:+.2f} s (T = {t})" for t, o in best.items())
        + ": near B the drone is level, so the flat plate is edge-on and early opening costs almost no v_B, "
        "while the servo needs ~0.19 s to unfold. The base policy, which opens before B, " + verdict
        + " the residual policy here (base minus residual v_B - v_E, " + "; ".join(cmp) + ")."
    )
    return [text]


SPLIT_CONTROLLERS = (AFTER_B, OPEN, ORACLE, RESIDUAL)
"""Controllers whose wing gain over nominal is split into its aerodynamic and CoG-shift parts."""


def variants(run: Path, table: dict) -> tuple[dict, dict]:
    """(variants[name] = {description, table3: {T: {controller: cell}}, oracle_open_rel_b_s: {T: s}},
    wing_gain_split[T][controller] = {total, aero, cog_shift}: the gain over nominal in v_B - v_E with the
    default physics, without the CoG shift (aero) and their difference (what the shift adds))."""
    path = run / "results" / "variants.json"
    if not path.exists():
        return {}, {}
    raw = read_json(path)["variants"]
    out = {}
    for name, v in raw.items():
        cells = {t: {n: c for n in TABLE_CONTROLLERS if n != PILOT
                     and (c := cell(vc["closed_loop"], n, "decreased_velocity")) is not None}
                 for t, vc in v["cells"].items()}
        out[name] = {"description": v["description"], "table3": cells,
                     "oracle_open_rel_b_s": {t: vc["oracle_open_rel_b_s"] for t, vc in v["cells"].items()
                                                        if vc.get("oracle_open_rel_b_s") is not None}}
    split = {}
    if "no CoG shift" in out:
        for t, shifted in table.items():
            if t not in out["no CoG shift"]["table3"]:
                continue  # the variants flew other durations (preset.variant_durations_s)
            plain = out["no CoG shift"]["table3"][t]
            cl = shifted["closed_loop"]
            split[t] = {}
            for n in SPLIT_CONTROLLERS:
                if n in cl and n in plain and NOMINAL in cl and NOMINAL in plain:
                    total = cl[n]["mean"] - cl[NOMINAL]["mean"]
                    aero = plain[n]["mean"] - plain[NOMINAL]["mean"]
                    split[t][n] = {"total": total, "aero": aero, "cog_shift": total - aero}
    return out, split


def controller_margins(config: dict) -> dict:
    """The pitch loop's phase margin and damping with the run's motor lag: the paper's gains as they are, and
    with the 'tuned' design's lag compensation (sim/margins.py; linear loop, below saturation)."""
    flight = replace_from_dict(FlightConfig(), config.get("flight", {}), where="config.json")
    tau, dt = flight.vehicle.motor_tau_s, flight.sim.control_dt_s
    paper_m = loop_margins(tuple(flight.control.pitch_gains), tau_s=tau, dt_s=dt)
    comp = lag_compensation(dataclasses.replace(flight.control, design="tuned"), tau_s=tau, dt_s=dt)

    def row(m) -> dict:
        return {"phase_margin_deg": m.phase_margin_deg, "damping": m.damping, "crossover_rad_s": m.crossover_rad_s}

    return {"motor_tau_s": tau, "gains": list(flight.control.pitch_gains), "flown": flight.control.design,
            "paper": row(paper_m),
            "tuned": {**row(comp.margins), "tau_eff_s": comp.tau_eff_s, "lag_gain": comp.gain}}


def ensemble(run: Path, table: dict) -> dict:
    """Adds table3[T]["ensemble"][controller] = {mean, std, members} from results/ensemble.json (if the run has
    one) and returns the conclusions checked on every member: {T: [{claim, holds_for, members, all, ...}]}."""
    path = run / "results" / "ensemble.json"
    if not path.exists():
        return {}
    raw = read_json(path)
    out = {}
    for t, c in raw["cells"].items():
        if t in table:
            table[t]["ensemble"] = c["decreased_velocity"]
            out[t] = c["conclusions"]
    return {"members": raw["members"], "episodes_per_member": raw["episodes"], "conclusions": out}


def assemble(run: Path, *, preset: str, seed: int, config: dict, stage_timings: dict, extra_discussion=()) -> dict:
    table, metrics = table3(run)
    ens = ensemble(run, table)
    exps = read_json(run / "results" / "experiments.json")
    extra_discussion = [*timing_discussion(table, exps.get("opening_sweep", {})), *extra_discussion]
    experiments = {"fixed_wings": fixed_wings_table(run)}
    variant_tables, split = variants(run, table)
    for name, tab in exps.items():
        experiments[name] = {k: tab[k] for k in ("title", "description", "columns", "rows")}
    return {
        "schema": SCHEMA,
        "preset": preset,
        "seed": seed,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "versions": versions(),
        "code": code_version(),
        "config": config,
        "stage_timings_s": stage_timings,
        "table3": table,
        "ensemble": ens,
        "policy_metrics": metrics,
        "training": training(run),
        "experiments": experiments,
        "variants": variant_tables,
        "wing_gain_split": split,
        "controller_margins": controller_margins(config),
        "figures": figure_list(run),
        "discussion": [*discussion(table, metrics), *extra_discussion],
    }
