"""Change the reward terms (`EnvConfig.reward`) and see what each wing behaviour earns under them.

    python examples/custom_reward.py [--duration 2.3] [--episodes 8] [--action-rate 2.0]

The reward is three named, weighted terms (`flysquirrel.config.RewardConfig`; env.py), each in
info["reward_terms"] at every step:
    speed_at_b      speed_at_b x v_B               (paper: 5)
    speed_decrease  speed_decrease x |v_B - v_E|   (paper: 10)
    action_rate     -action_rate x sum_t |a_t - a_{t-1}|   (paper: 0.275)
paid as telescoping increments (form="dense", the default) or at B and at the end (form="sparse", as the paper
writes it): the same episode sums. Three rewards fly three wing behaviours on the same randomized drones: the
paper's, a calmer one (a heavier action-rate weight) and the paper's weights in sparse form. The same RewardConfig
goes to `gymnasium.make("FlySquirrel-v0", reward=...)`, `flysquirrel.sb3.make_sb3_vec_env(N, reward=...)` and the
oracle's search (`eval.oracle.search(..., reward=...)`).
"""

from __future__ import annotations

import argparse

import torch

import flysquirrel as fs
from flysquirrel.config import RewardConfig

BEHAVIOURS = ("folded", "open after B", "flapping after B")
"""Wing behaviours: always folded, open from B on, open and folded in turns of 0.1 s (24 control steps) after B."""


def wings_at(behaviour: str, k: int, step_at_b: int) -> float:
    """a_t of control step k."""
    if behaviour == "folded" or k < step_at_b:
        return 0.0
    return 1.0 if behaviour == "open after B" else float((k - step_at_b) // 24 % 2 == 0)


def episode_terms(reward: RewardConfig, *, duration_s: float, episodes: int) -> dict[str, dict[str, float]]:
    """behaviour -> each reward term summed over one episode, mean over the drones. One batch: block c of
    `episodes` envs flies behaviour c, every block on the same lift/drag draws (coef_repeat)."""
    c = len(BEHAVIOURS)
    env = fs.FlySquirrelVecEnv(fs.EnvConfig(num_envs=c * episodes, durations_s=(duration_s,), reward=reward,
                                            coef_repeat=c), seed=0)
    env.reset(seed=0)
    step_at_b = int(env.model.step_at_b[0])
    sums: dict[str, torch.Tensor] = {}
    for k in range(int(env.model.num_steps[0])):  # one episode: the last step ends it (and autoresets)
        a = torch.tensor([wings_at(b, k, step_at_b) for b in BEHAVIOURS]).repeat_interleave(episodes)  # (c N,)
        _, _, _, _, info = env.step(a)
        for name, value in info["reward_terms"].items():
            sums[name] = sums.get(name, 0.0) + value
    return {b: {name: float(value.reshape(c, episodes)[i].mean()) for name, value in sums.items()}
            for i, b in enumerate(BEHAVIOURS)}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.3, help="reference duration T, s")
    parser.add_argument("--episodes", type=int, default=8, help="randomized drones per behaviour")
    parser.add_argument("--action-rate", type=float, default=2.0, help="the calmer reward's action-rate weight")
    args = parser.parse_args(argv)
    rewards = {
        "paper": RewardConfig(),
        f"calm (action_rate {args.action_rate:g})": RewardConfig(action_rate=args.action_rate),
        "paper, sparse": RewardConfig(form="sparse"),
    }
    out: dict = {}
    print(f"T = {args.duration} s, {args.episodes} randomized drones: episode return R = sum of the terms, mean")
    print(f"{'reward':<26}{'behaviour':<19}{'R':>8}{'speed_at_b':>12}{'speed_decr.':>12}{'action_rate':>12}")
    for rname, reward in rewards.items():
        for behaviour, terms in episode_terms(reward, duration_s=args.duration, episodes=args.episodes).items():
            out[(rname, behaviour)] = {**terms, "return": sum(terms.values())}
            print(f"{rname:<26}{behaviour:<19}{sum(terms.values()):8.3f}{terms['speed_at_b']:12.3f}"
                  f"{terms['speed_decrease']:12.3f}{terms['action_rate']:12.3f}")
    return out


if __name__ == "__main__":
    main()
