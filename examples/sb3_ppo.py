"""stable-baselines3's PPO on a thousand drones at once, evaluated beside the folded drone and the oracle.

    pip install 'flysquirrel[sb3]'
    python examples/sb3_ppo.py [--num-envs 1024] [--timesteps 2000000] [--duration 2.3] [--episodes 64]

1. `flysquirrel.sb3.make_sb3_vec_env`: the batched env as an SB3 `VecEnv` (numpy in and out, one batched step for
   all drones); `VecMonitor` logs SB3's episode statistics and the paper's metrics (`info["flysquirrel"]`)
2. PPO with SB3's defaults but for the rollout length, a plain MLP on the 36-dim observation (no base policy:
   this is the paper's "naive" PPO, with SB3's Gaussian policy clipped to [0, 1] by the env)
3. the oracle: the best open-loop step schedule on 16 randomized drones (`flysquirrel oracle`, eval/oracle.py)
4. `flysquirrel.evaluate`: PPO and the folded drone closed loop, the oracle's schedule open loop, all on the same
   randomized drones

This shows the plumbing, not a tuned learner. At the defaults (one run, seed 0, `OMP_NUM_THREADS=1 /usr/bin/time
python examples/sb3_ppo.py`): 2,031,616 env-steps, 92 s of CPU time in all (428 s wall on the shared 2-core machine
while a test suite ran beside it); SB3's PPO with its default Gaussian policy did not beat the folded drone (return
R 66.21 vs 66.53 over 64 drones; the oracle's schedule 67.33). The env's steps account for about 6 s of the CPU time
(2.9 us per drone-step through the adapter, README Speed, x 2.03 M); the rest is SB3's PPO (its policy forward per
step, 10 epochs of minibatch updates), the oracle's search and the evaluation. The paper's method, residual PPO on
the pretrained base, is `flysquirrel train`.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

import flysquirrel as fs
from flysquirrel.eval.oracle import search
from flysquirrel.sb3 import make_sb3_vec_env


def sb3_controller(model: PPO):
    """A Factory for `fs.evaluate`: every env gets the PPO policy's mean action, a_t = mu(obs) (clipped by the env)."""

    def controller(obs: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        action, _ = model.predict(obs.cpu().numpy(), deterministic=True)  # (N, 1) numpy
        return torch.as_tensor(action, device=obs.device, dtype=obs.dtype).reshape(len(obs))

    return lambda env: controller


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, default=1024, help="drones stepped together")
    parser.add_argument("--timesteps", type=int, default=2_000_000, help="PPO env-steps in all")
    parser.add_argument("--n-steps", type=int, default=64, help="PPO rollout length per drone")
    parser.add_argument("--duration", type=float, default=2.3, help="reference duration T, s")
    parser.add_argument("--episodes", type=int, default=64, help="randomized drones in the evaluation")
    parser.add_argument("--oracle-episodes", type=int, default=16, help="randomized drones the oracle is chosen on")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    # 1-2. PPO on the batched env
    venv = VecMonitor(make_sb3_vec_env(args.num_envs, durations_s=(args.duration,), seed=args.seed),
                      info_keywords=("flysquirrel",))
    model = PPO("MlpPolicy", venv, n_steps=args.n_steps, batch_size=min(4096, args.num_envs * args.n_steps),
                seed=args.seed, verbose=0)
    start = time.perf_counter()
    model.learn(args.timesteps)
    wall_s = time.perf_counter() - start
    finished = [ep["flysquirrel"]["decreased_velocity"] for ep in model.ep_info_buffer]
    last = f"v_B - v_E {np.mean(finished):.3f} m/s over the last {len(finished)} episodes" if finished else \
        "no episode finished yet"
    print(f"PPO: {model.num_timesteps:,} env-steps in {wall_s:.0f} s ({model.num_timesteps / wall_s:,.0f}/s); {last}")

    # 3. the oracle's schedule, chosen on other draws than the evaluation's
    oracle = search(args.duration, episodes=args.oracle_episodes, seed=1000)
    print(f"oracle: open at t_B {oracle['open_rel_b_s']:+.3f} s, return {oracle['return']['mean']:.3f}")

    # 4. side by side on the same drones ("nominal" is the folded drone, always included); the oracle is a schedule,
    # flown open loop (the same on every drone)
    result = fs.evaluate({"sb3-ppo": sb3_controller(model)}, duration_s=args.duration, episodes=args.episodes,
                         open_loop=False, schedules={"oracle": np.asarray(oracle["schedule"])})
    rows = {"folded": result["closed_loop"]["nominal"], "sb3-ppo": result["closed_loop"]["sb3-ppo"],
            "oracle": result["open_loop"]["oracle"]}
    print(f"\nT = {args.duration} s, {args.episodes} randomized drones, means")
    print(f"{'controller':<12}{'return R':>10}{'v_B - v_E m/s':>15}")
    for name, cells in rows.items():
        print(f"{name:<12}{cells['episode_return']['mean']:>10.3f}{cells['decreased_velocity']['mean']:>15.3f}")
    return {"timesteps": model.num_timesteps, "wall_s": wall_s, "oracle": oracle, "evaluation": result}


if __name__ == "__main__":
    main()
