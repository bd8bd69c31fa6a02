"""Env-steps/s of the faces outside clients step (`flysquirrel bench gym`): measured, never asserted.

    one-drone   `gymnasium.make("FlySquirrel-v0")` (FlySquirrelEnv: numpy in and out, one drone per step), what a
                `DummyVecEnv` or gymnasium's sync / async vector envs step once per drone
    torch       `FlySquirrelVecEnv` at N drones, torch tensors in and out (what `flysquirrel train` steps)
    sb3         `flysquirrel.sb3.SB3VecEnv` over the same N drones: numpy actions in, numpy observations,
                rewards and dones out, plus SB3's list of N info dicts

Each row flies random wing commands (the cost does not depend on them) for `seconds` after `warmup` untimed
steps; finished episodes restart as the env does (autoreset, or `reset()` for the one drone). Wall time on a
shared machine measures the neighbours too: cpu_us_per_step (process CPU time) is what a step costs.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch


def _measure(step: Callable[[], int], *, seconds: float, warmup: int) -> dict[str, float]:
    """Call `step` (returns the env-steps it made) for `seconds`; env-steps per wall second and CPU us per step."""
    for _ in range(warmup):
        step()
    steps, calls = 0, 0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        steps += step()
        calls += 1
    wall_s, cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
    return {"env_steps_per_s": steps / wall_s, "cpu_us_per_env_step": 1e6 * cpu_s / steps,
            "calls": calls, "wall_s": wall_s}


def bench_one_drone(*, seconds: float, warmup: int = 20, seed: int = 0) -> dict:
    import gymnasium as gym

    import flysquirrel  # noqa: F401  (registers FlySquirrel-v0)

    env = gym.make("FlySquirrel-v0")
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).random((4096, 1), dtype=np.float32)
    k = 0

    def step() -> int:
        nonlocal k
        _, _, terminated, truncated, _ = env.step(actions[k % len(actions)])
        k += 1
        if terminated or truncated:
            env.reset()
        return 1

    return {"client": "one-drone", "num_envs": 1, **_measure(step, seconds=seconds, warmup=warmup)}


def bench_batched(num_envs: int, *, seconds: float, warmup: int = 20, seed: int = 0) -> list[dict]:
    """The torch env and the SB3 adapter over it, each at `num_envs` drones."""
    from flysquirrel.config import EnvConfig
    from flysquirrel.env import FlySquirrelVecEnv
    from flysquirrel.sb3 import make_sb3_vec_env

    rng = np.random.default_rng(seed)
    actions_np = rng.random((8, num_envs, 1), dtype=np.float32)
    actions_t = torch.from_numpy(actions_np[..., 0].copy())
    env = FlySquirrelVecEnv(EnvConfig(num_envs=num_envs), seed=seed)
    env.reset(seed=seed)
    venv = make_sb3_vec_env(num_envs, seed=seed)
    venv.reset()
    k = [0, 0]

    def torch_step() -> int:
        env.step(actions_t[k[0] % 8])
        k[0] += 1
        return num_envs

    def sb3_step() -> int:
        venv.step(actions_np[k[1] % 8])
        k[1] += 1
        return num_envs

    return [{"client": "torch", "num_envs": num_envs, **_measure(torch_step, seconds=seconds, warmup=warmup)},
            {"client": "sb3", "num_envs": num_envs, **_measure(sb3_step, seconds=seconds, warmup=warmup)}]


def bench_clients(*, num_envs: int, seconds: float, threads: int = 1, seed: int = 0) -> list[dict]:
    torch.set_num_threads(threads)
    return [bench_one_drone(seconds=seconds, seed=seed), *bench_batched(num_envs, seconds=seconds, seed=seed)]
