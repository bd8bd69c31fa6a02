"""The stages of `flysquirrel reproduce` beyond the paper's tables (pipeline.steps has the paper's):

    ensemble     Table III's closed loop on K parameter sets drawn from the calibration's posterior
                 -> results/ensemble.json (which conclusions hold for every member)
    variants     the same controllers on other physics (ideal servo, lag-compensated controller, no CoG shift)
                 -> results/variants.json and Fig. 7 with both servos
    experiments  policies -> results/experiments.json (unseen durations, reality gap, emergency stop,
                 opening-time sweep)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from flysquirrel import paper
from flysquirrel.config import FlightConfig, TrajectoryConfig, seeds
from flysquirrel.eval.controllers import FOLDED, fixed_factory, policy_factory, schedule_factory
from flysquirrel.eval.evaluate import NOMINAL, evaluate, nominal_flights
from flysquirrel.eval.oracle import search
from flysquirrel.experiments.emergency_stop import run_emergency_stop
from flysquirrel.experiments.generalization import run_unseen_durations
from flysquirrel.experiments.opening_sweep import run_opening_sweep
from flysquirrel.experiments.reality_gap import run_reality_gap
from flysquirrel.io import write_json
from flysquirrel.learn.policy import load_wing_policy
from flysquirrel.learn.vae import load_base_policy
from flysquirrel.pipeline.steps import (
    AFTER_B,
    BASE,
    MODES,
    OPEN,
    ORACLE,
    RESIDUAL,
    Log,
    RunSpec,
    oracle_path,
    policy_path,
    read_json,
    seeded,
    tkey,
)
from flysquirrel.plots.actions import plot_wing_actions
from flysquirrel.sim.trajectory import reference_times


def posterior_file() -> Path:
    """The calibration's committed posterior, which the ensemble's members are drawn from."""
    from flysquirrel.experiments.calibration.posterior import packaged_path

    return packaged_path()


def ensemble_stage(spec: RunSpec, log: Log) -> list[Path]:
    """Table III's closed loop (without the pilots) on K parameter sets drawn from the posterior: each
    controller's per-member means (trained seeds averaged per member) and which conclusions hold for all."""
    from flysquirrel.experiments.calibration.posterior import posterior_members
    from flysquirrel.experiments.ensemble import conclusions, fly_ensemble, summary

    run, preset, seed, flight = spec.out, spec.preset, spec.seed, spec.flight
    members = posterior_members(preset.ensemble_members, seed)
    base = policy_factory(load_base_policy(run / "base" / "model.pt"))
    results: dict = {"schema": "flysquirrel.results.ensemble/1", "members": members,
                     "episodes": preset.ensemble_episodes, "seed": seed, "cells": {}}
    for d in paper.DURATIONS_S:
        oracle = read_json(oracle_path(run, d))["randomized"]
        controllers = {seeded(m, k): policy_factory(load_wing_policy(policy_path(run, m, d, k)))
                       for m in MODES for k in range(preset.seeds)}
        controllers |= {NOMINAL: FOLDED, BASE: base, OPEN: fixed_factory("open"),
                        AFTER_B: fixed_factory("after-b"), ORACLE: schedule_factory(np.asarray(oracle["schedule"]))}
        flown = fly_ensemble(controllers, members, duration_s=d, episodes=preset.ensemble_episodes, seed=seed,
                             flight=flight)
        per_member = {}
        for name in (NOMINAL, *MODES, BASE, OPEN, AFTER_B, ORACLE):
            keys = [seeded(name, k) for k in range(preset.seeds)] if name in MODES else [name]
            per_member[name] = np.mean([flown[k]["decreased_velocity"] for k in keys], axis=0)
        results["cells"][tkey(d)] = {"decreased_velocity": {n: summary(v) for n, v in per_member.items()},
                                     "conclusions": conclusions(per_member)}
        log(f"T = {d} s, {len(members)} parameter sets: " + ", ".join(
            f"{n} {v.mean():.3f} ± {v.std(ddof=1) if v.size > 1 else 0.0:.3f}" for n, v in per_member.items()))
    path = run / "results" / "ensemble.json"
    write_json(path, results)
    return [path]


VARIANTS = {
    "ideal servo": "the wings take each command at once (servo.model = ideal), as the paper's simulator most "
                   "likely did",
    "tuned controller": "the paper's gains with the motor lag compensated to a 45 deg phase margin "
                        "(control.design = tuned): how much of the result is the pitch loop's ringing",
    "no CoG shift": "the membranes' mass does not move back as they open (vehicle.wing_cog_shift_m = 0): the "
                    "wing's aerodynamic gain alone",
}
"""Physics variants of the variants stage (results.json: variants[name][T]); the policies are the ones trained
on the default physics, flown as they are."""

ORACLE_VARIANTS = ("ideal servo", "tuned controller")
"""Variants whose nominal drone gets its own oracle search (the CoG-shift one only splits the wing gain)."""


def variant_flight(flight: FlightConfig, name: str) -> FlightConfig:
    if name == "ideal servo":
        return dataclasses.replace(flight, servo=dataclasses.replace(flight.servo, model="ideal"))
    if name == "tuned controller":
        return dataclasses.replace(flight, control=dataclasses.replace(flight.control, design="tuned"))
    if name == "no CoG shift":
        return dataclasses.replace(flight, vehicle=dataclasses.replace(flight.vehicle, wing_cog_shift_m=0.0))
    raise KeyError(name)


def variants_stage(spec: RunSpec, log: Log) -> list[Path]:
    """Table III's closed loop (without the pilots) on each physics variant, with the oracle searched again on
    the variant's nominal drone, and Fig. 7 with the ideal and the real servo (the oracle's schedules and the
    residual's actions, nominal drone)."""
    run, preset, seed = spec.out, spec.preset, spec.seed
    base = load_base_policy(run / "base" / "model.pt")
    results: dict = {"schema": "flysquirrel.results.variants/1", "episodes": preset.experiment_episodes, "seed": seed,
                     "variants": {}}
    curves: dict[str, dict] = {}
    for name, description in VARIANTS.items():
        flight = variant_flight(spec.flight, name)
        cells: dict = {}
        for d in preset.variant_durations_s:
            oracle = (search(d, episodes=1, randomize=False, seed=seeds.stream(seed, seeds.ORACLE),
                             coarse=preset.oracle_coarse, flight=flight) if name in ORACLE_VARIANTS else None)
            policies = {seeded(RESIDUAL, k): load_wing_policy(policy_path(run, RESIDUAL, d, k))
                        for k in range(preset.seeds)}  # the paper's method; naive RL is left to the main table
            controllers = {n: policy_factory(p) for n, p in policies.items()}
            controllers |= {BASE: policy_factory(base), OPEN: fixed_factory("open"), AFTER_B: fixed_factory("after-b")}
            if oracle is not None:
                controllers[ORACLE] = schedule_factory(np.asarray(oracle["schedule"]))
            result = evaluate(controllers, duration_s=d, episodes=preset.experiment_episodes, seed=seed, flight=flight,
                              open_loop=False)
            cl = result["closed_loop"]
            opens = oracle["open_rel_b_s"] if oracle is not None else None
            cells[tkey(d)] = {"closed_loop": cl, "oracle_open_rel_b_s": opens}
            log(f"{name}, T = {d} s: " + ", ".join(f"{n} {cl[n]['decreased_velocity']['mean']:.3f}"
                                                   for n in (NOMINAL, AFTER_B, OPEN, ORACLE, seeded(RESIDUAL, 0))
                                                   if n in cl)
                + (f"; the oracle opens at t_B {opens:+.3f} s" if opens is not None else ""))
            if name == "ideal servo":  # Fig. 7 with both servos: the oracle's schedule and the residual's actions
                for servo, fl, schedule in (("MG92B servo", spec.flight, read_json(oracle_path(run, d))["nominal"]),
                                            ("ideal servo", flight, oracle)):
                    flown = nominal_flights({"oracle": schedule_factory(np.asarray(schedule["schedule"])),
                                             "residual": controllers[seeded(RESIDUAL, 0)]}, duration_s=d, flight=fl)
                    for who, (_, flight_log, actions) in flown.items():
                        curves.setdefault(f"{who}, {servo}", {})[tkey(d)] = (flight_log.time_s[:-1], actions)
        results["variants"][name] = {"description": description, "cells": cells}
    path = run / "results" / "variants.json"
    write_json(path, results)
    times = {tkey(d): reference_times(TrajectoryConfig(duration_s=d)) for d in preset.variant_durations_s}
    fig = plot_wing_actions(curves, {t: tm.t_b for t, tm in times.items()}, run / "figures" / "fig7-servo.png",
                            title="Wing action with the real (MG92B) and the ideal servo: the best step schedule "
                                  "and the residual policy (nominal drone)")
    return [path, fig]


def experiments_stage(spec: RunSpec, log: Log) -> list[Path]:
    run, preset, seed, flight = spec.out, spec.preset, spec.seed, spec.flight
    residual = {d: load_wing_policy(policy_path(run, RESIDUAL, d, 0)) for d in paper.DURATIONS_S}
    n = preset.experiment_episodes
    log("unseen durations")
    unseen = run_unseen_durations(
        {f"residual ({tkey(d)} s policy)": policy_factory(p) for d, p in residual.items()},
        durations_s=preset.unseen_durations_s, episodes=n, seed=seed, flight=flight,
    )
    mid = residual[2.3]
    log("reality gap")
    gap = run_reality_gap(
        {"residual (2.3 s policy)": policy_factory(mid), "opened at B": fixed_factory("after-b")},
        duration_s=2.3, episodes=n, seed=seed, randomize_coefs=True, flight=flight,
    )
    log("emergency stop")
    stop = run_emergency_stop({"residual (2.3 s policy)": policy_factory(mid)}, episodes=max(4, n // 4), seed=seed,
                              flight=flight)
    log("opening-time sweep")
    sweep = run_opening_sweep(episodes=n, seed=seed, flight=flight)
    path = run / "results" / "experiments.json"
    write_json(path, {"opening_sweep": sweep, "unseen_durations": unseen, "reality_gap": gap,
                      "emergency_stop": stop})
    return [path]
