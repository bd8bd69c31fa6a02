"""A residual wing policy for a duration the paper never flew (T = 2.45 s), from demonstrations to evaluation.

    python examples/train_new_duration.py [--out runs/example-T2.45] [--duration 2.45] [--c-aux 0.75]
                                          [--preset smoke] [--iterations N]

1. demonstrations: the synthetic pilots fly the paper's durations, one noisy copy per flight (the paper: 100)
2. pretrain the Transformer-VAE base policy on them (the base has never seen T = 2.45 s)
3. residual PPO on top of the frozen base at the new duration; a new duration has no paper c_aux (the residual's
   scale: 0.75 / 0.75 / 1.0 for 2.0 / 2.3 / 2.6 s), so it is passed
4. evaluate it beside the base alone and the folded drone, closed and open loop

The smoke preset (the default here) shows every stage and learns little. It took 26 s and 33 s of CPU time in two
runs on the shared 2-core machine (30 s and 101 s wall: the wall time is mostly whatever else runs there), measured
with `OMP_NUM_THREADS=1 /usr/bin/time python examples/train_new_duration.py`. Each stage prints its own CPU time;
in the second run: evaluation 13.6 s (three controllers closed loop, their nominal flights and open-loop replays,
whole 240 Hz episodes of 16 drones), PPO 10.5 s (the preset's 3 iterations), demonstrations 4.3 s, pretraining
3.5 s. The smoke PPO rollouts are shorter than an episode, so training reports no finished episode.
`--preset default` is the size that learns the paper's behaviour (README, Speed), with the paper's 100
copies per flight (`AugmentConfig()` below instead of copies=1).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import flysquirrel as fs


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/example-T2.45"), help="folder for all three stages")
    parser.add_argument("--duration", type=float, default=2.45, help="the new reference duration T, s")
    parser.add_argument("--c-aux", type=float, default=0.75, help="residual scale c_aux")
    parser.add_argument("--preset", default="smoke", choices=sorted(fs.PRESETS), help="sizes of every stage")
    parser.add_argument("--iterations", type=int, default=None, help="PPO iterations (default: the preset's)")
    parser.add_argument("--episodes", type=int, default=16, help="randomized drones in the evaluation")
    args = parser.parse_args(argv)
    preset = fs.PRESETS[args.preset]

    cpu = Stopwatch()

    # 1. demonstrations -> out/demos/demos.h5 (force: a rerun replaces this example's own files)
    demos = fs.generate_demos(args.out / "demos", augment=fs.AugmentConfig(copies=1), force=True)
    print(f"demos: {demos['num_trajectories']} trajectories of {demos['num_flights']} flights ({cpu.lap()})")

    # 2. the base policy -> out/base/model.pt
    base = fs.pretrain(Path(demos["path"]), args.out / "base", preset.pretrain, force=True, progress=False)
    print(f"base: validation MSE {base['best_val_mse']:.2e} after {base['epoch']} epochs ({cpu.lap()})")

    # 3. residual PPO at the new duration -> out/residual/policy.pt (the deployable controller, base included)
    cfg = fs.train_config(args.preset, mode="residual", duration_s=args.duration, c_aux=args.c_aux,
                          iterations=args.iterations)
    run = fs.train(cfg, out=args.out / "residual", base_path=args.out / "base" / "model.pt", progress=False)
    dv = run.last["decreased_velocity"]
    last = "no episode finished yet" if math.isnan(dv) else f"last v_B - v_E {dv:.3f} m/s"
    print(f"residual: {run.iterations} iterations, {last} ({cpu.lap()})")

    # 4. evaluation: the same spec strings as `flysquirrel evaluate --wings`
    controllers = {
        "residual": fs.parse_controller(f"policy:{args.out / 'residual' / 'policy.pt'}")[0],
        "base": fs.parse_controller(f"policy:{args.out / 'base' / 'model.pt'}")[0],
    }
    result = fs.evaluate(controllers, duration_s=args.duration, episodes=args.episodes)
    print(f"evaluation: {cpu.lap()}")
    print(f"\nT = {args.duration} s, v_B - v_E (m/s) over {args.episodes} randomized drones")
    for name, cells in result["closed_loop"].items():
        dv, before_b = cells["decreased_velocity"], cells["mean_action_accel"]["mean"]
        print(f"  {name:<10} {dv['mean']:.3f} +- {dv['std']:.3f}   mean a before B {before_b:.3f}")
    print(f"in all {cpu.total_s:.0f} s of CPU time")
    return {"train": dataclasses.asdict(cfg), "evaluation": result}


class Stopwatch:
    """This process's CPU time (what a stage costs, whatever else the machine runs), per stage and in all."""

    def __init__(self) -> None:
        self.start_s = self.last_s = time.process_time()

    def lap(self) -> str:
        now = time.process_time()
        text, self.last_s = f"{now - self.last_s:.1f} s CPU", now
        return text

    @property
    def total_s(self) -> float:
        return time.process_time() - self.start_s


if __name__ == "__main__":
    main()
