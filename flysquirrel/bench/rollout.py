"""`flysquirrel bench rollout`: whole rollouts one step per call against many steps per call, in one run.

Two workloads, each timed both ways in the same process, interleaved (A B A B ... for `rounds` rounds) so
that the shared machine's noise hits both; the speed-up is the ratio of the median wall times:

calibration  the calibration's cell model (`experiments.calibration.model.CellModel`, compiled, the sampler's
             batch of walkers / 2 = 64 members x 6 drones) simulating `batches` batches: `build_step_fn` one
             step per call (steps_per_call=1, the code before) against `sim.multistep.build_speed_fn` (K
             steps per compiled call). Compilation is timed apart (first batch of each).
oracle       `eval.oracle.search` (T = 2.0 s, `episodes` randomized drones per candidate), eager: env.step
             one step per call (fast=False) against `rollout.fly_episode`'s open-loop path (fast=True,
             DEFAULT_CHUNK steps per call, no observation, reset or host sync per step).

gym          the one-drone gymnasium env (`env.FlySquirrelEnv`): CPU time per step, eager against compile=True.

All report whether the two ways gave the same numbers (calibration: max |difference| of the cells, m/s,
compiled K-step against compiled one-step; oracle: the same schedule and returns, bit for bit).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np


def bench_calibration(*, members: int = 64, batches: int = 4, steps_per_call: int = 8, rounds: int = 3,
                      progress: Callable[[str], None] | None = None) -> dict:
    """Seconds per `batches` batches of `members` members, compiled, K = 1 against K = steps_per_call."""
    from flysquirrel.config import FlightConfig
    from flysquirrel.experiments.calibration.model import PARAMS, CellModel, theta_of

    say = progress or (lambda msg: None)
    flight = FlightConfig()
    rng = np.random.default_rng(0)
    theta = theta_of(flight) * (1.0 + 0.05 * rng.standard_normal((members * batches, len(PARAMS))))
    models = {k: CellModel(flight, batch_members=members, compile=True, steps_per_call=k) for k in (1, steps_per_call)}
    compile_s, cells = {}, {}
    for k, model in models.items():
        t0 = time.perf_counter()
        model.simulate(theta[:members])  # compiles
        compile_s[k] = time.perf_counter() - t0
        say(f"calibration: K={k} compiled and flew one batch in {compile_s[k]:.0f} s")
    times: dict[int, list[float]] = {k: [] for k in models}
    for r in range(rounds):
        for k, model in models.items():
            t0 = time.perf_counter()
            cells[k] = model.simulate(theta)["cells"]
            times[k].append(time.perf_counter() - t0)
        say(f"calibration round {r + 1}/{rounds}: " + ", ".join(f"K={k} {t[-1]:.2f} s" for k, t in times.items()))
    one, many = (statistics.median(times[k]) for k in (1, steps_per_call))
    return {
        "members_per_batch": members,
        "drones_per_batch": members * 6,
        "batches": batches,
        "steps_per_call": steps_per_call,
        "one_step_s": one,
        "multistep_s": many,
        "speedup": one / many,
        "compile_s": {str(k): v for k, v in compile_s.items()},
        "rounds_s": {str(k): v for k, v in times.items()},
        "max_abs_diff_cells_m_s": float(np.max(np.abs(cells[1] - cells[steps_per_call]))),
    }


def bench_oracle(*, episodes: int = 64, rounds: int = 3, progress: Callable[[str], None] | None = None) -> dict:
    """Seconds of one `oracle.search` (T = 2.0 s), eager, env.step per step against the open-loop fast path."""
    from flysquirrel.eval.oracle import search

    say = progress or (lambda msg: None)
    times: dict[bool, list[float]] = {False: [], True: []}
    results = {}
    for r in range(rounds):
        for fast in (False, True):
            t0 = time.perf_counter()
            results[fast] = search(2.0, episodes=episodes, fast=fast)
            times[fast].append(time.perf_counter() - t0)
        say(f"oracle round {r + 1}/{rounds}: one step per call {times[False][-1]:.1f} s, "
            f"fast {times[True][-1]:.1f} s")
    one, many = statistics.median(times[False]), statistics.median(times[True])
    same = results[False] == results[True]
    return {
        "duration_s": 2.0,
        "episodes": episodes,
        "candidates": len(results[True]["candidates"]),
        "one_step_s": one,
        "multistep_s": many,
        "speedup": one / many,
        "rounds_s": {"one_step": times[False], "multistep": times[True]},
        "identical": bool(same),
    }


def bench_gym(*, steps: int = 2000, rounds: int = 3, progress: Callable[[str], None] | None = None) -> dict:
    """CPU ms per step of the one-drone gymnasium env (`env.FlySquirrelEnv`), eager against compile=True."""
    import torch

    from flysquirrel.env import FlySquirrelEnv

    say = progress or (lambda msg: None)
    envs, compile_s = {}, {}
    for compile in (False, True):
        t0 = time.perf_counter()
        envs[compile] = FlySquirrelEnv(compile=compile)
        envs[compile].reset(seed=0)
        envs[compile].step(np.zeros(1, dtype=np.float32))  # compiles
        compile_s[compile] = time.perf_counter() - t0
    action = np.zeros(1, dtype=np.float32)
    cpu_ms: dict[bool, list[float]] = {False: [], True: []}
    obs = {}
    for r in range(rounds):
        for compile, env in envs.items():
            env.reset(seed=r)
            c0 = time.process_time()
            for _ in range(steps):
                o, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    env.reset()
            cpu_ms[compile].append((time.process_time() - c0) / steps * 1e3)
            obs[compile] = o
        say(f"gym round {r + 1}/{rounds}: eager {cpu_ms[False][-1]:.2f}, compiled {cpu_ms[True][-1]:.2f} CPU ms/step")
    one, fast = statistics.median(cpu_ms[False]), statistics.median(cpu_ms[True])
    return {
        "steps": steps,
        "eager_cpu_ms_per_step": one,
        "compiled_cpu_ms_per_step": fast,
        "speedup": one / fast,
        "one_step_s": one,  # the common keys of the workloads: per step here
        "multistep_s": fast,
        "compile_s": compile_s[True],
        "torch_threads": torch.get_num_threads(),
        "max_abs_diff_obs": float(np.max(np.abs(obs[False] - obs[True]))),
    }


def bench_rollout(*, workloads: tuple[str, ...] = ("calibration", "oracle"), rounds: int = 3,
                  steps_per_call: int = 8, progress: Callable[[str], None] | None = None) -> dict:
    out: dict = {"rounds": rounds}
    if "gym" in workloads:
        out["gym"] = bench_gym(rounds=rounds, progress=progress)
    if "calibration" in workloads:
        out["calibration"] = bench_calibration(steps_per_call=steps_per_call, rounds=rounds, progress=progress)
    if "oracle" in workloads:
        out["oracle"] = bench_oracle(rounds=rounds, progress=progress)
    return out
