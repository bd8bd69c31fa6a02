"""`flysquirrel bench sim`: throughput and memory of the full 240 Hz step, measured, not asserted.

Each configuration runs in its own subprocess so that its peak memory (max RSS) is its own and one
configuration's compiled kernels or allocations cannot help or hurt another. Speeds are only
comparable as ratios within one run: the machine is shared.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from flysquirrel.errors import ConfigError

# glibc malloc settings for the workers (`--malloc-tuning`): keep freed memory in the process instead
# of returning it to the OS after every step (no mmap below 32 MiB, no trimming below 4 GiB, 256 MiB
# of padding per heap growth). They must be set before the process starts, hence the subprocess.
MALLOC_TUNING = {
    "MALLOC_MMAP_THRESHOLD_": "33554432",
    "MALLOC_TRIM_THRESHOLD_": "4294967296",
    "MALLOC_TOP_PAD_": "268435456",
}


@dataclass(frozen=True)
class BenchArgs:
    """Benchmarks. `sim`: env-steps/s of controller + mixer + motors + servos + aero + dynamics."""

    target: tyro.conf.Positional[Literal["sim", "pretrain", "train", "policy"]] = "sim"
    """What to measure: `sim` (the step), `pretrain` (training windows/s, `act` latency at B = 4096,
    wall time of the `default` preset to its validation target) or `train` (one PPO iteration at the
    largest --num-envs, residual vs naive, split into env / base / rest of rollout / update) or `policy`
    (single-step latency of the deployed wing controller, torch and onnxruntime)."""
    policy: tuple[Path, ...] = ()
    """`policy` only: policy.pt / model.pt files (default: a random residual and a random naive policy)."""
    base: Path | None = None
    """`train` only: the base policy model.pt (default: a random one of the paper's size; same cost)."""
    iterations: int = 3
    """`train` only: measured PPO iterations per mode (after one warm-up iteration)."""
    data: Path | None = None
    """`pretrain` only: a demonstration file (default: a synthetic 909-trajectory file)."""
    num_envs: tuple[int, ...] = (1, 256, 4096)
    """Batch sizes N."""
    substeps: tuple[int, ...] = (1, 2)
    """Physics substeps per control step (1 for the target; 2 is the default)."""
    modes: tuple[Literal["eager", "compiled"], ...] = ("eager", "compiled")
    """Eager torch and/or torch.compile (inductor) of the step (`build_step_fn`)."""
    seconds: float = 3.0
    """Measuring time per configuration, s (after warm-up and compilation)."""
    threads: int = 1
    """torch intra-op threads."""
    device: str = "cpu"
    """torch device."""
    malloc_tuning: bool = False
    """Run the workers with the glibc malloc settings of MALLOC_TUNING (on the 2-core CPU: no effect
    beyond the machine's noise; README, Speed)."""
    json: bool = False
    """Print {"results": [...]} as JSON."""


def run(args: BenchArgs) -> int:
    if args.threads < 1 or args.seconds <= 0:
        raise ConfigError("--threads must be >= 1 and --seconds > 0")
    if args.target == "pretrain":
        from flysquirrel.commands.pretrain import bench_pretrain

        result = bench_pretrain(args.data, threads=args.threads)
        print(json.dumps(result, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
        return 0
    if args.target == "policy":
        from flysquirrel.commands.bench_policy import BenchPolicyArgs, run_bench_policy

        return run_bench_policy(BenchPolicyArgs(policy=args.policy, threads=args.threads, json=args.json))
    if args.target == "train":
        from flysquirrel.commands.train import bench_train

        result = bench_train(num_envs=max(args.num_envs), iterations=args.iterations, base=args.base,
                             threads=args.threads)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            for mode, r in result["modes"].items():
                print(
                    f"{mode:8s} N={result['num_envs']}: {r['iteration_s']:.3f} s/iteration = env {r['env_s']:.3f} + "
                    f"base {r['base_s']:.3f} + rest of rollout {r['rollout_other_s']:.3f} + update {r['update_s']:.3f} "
                    f"({r['env_steps_per_s']:,.0f} env-steps/s)"
                )
            print(f"residual / naive iteration time: {result['residual_over_naive']:.2f}x (target <= 1.5x)")
        return 0
    env = {**os.environ, **(MALLOC_TUNING if args.malloc_tuning else {})}
    results = []
    for mode in args.modes:
        for substeps in args.substeps:
            for n in args.num_envs:
                cmd = [
                    sys.executable,
                    "-m",
                    "flysquirrel.bench_sim",
                    str(n),
                    str(substeps),
                    mode,
                    str(args.seconds),
                    str(args.threads),
                    args.device,
                ]
                proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
                if proc.returncode != 0:
                    print(proc.stderr, file=sys.stderr)
                    raise RuntimeError(f"benchmark worker failed for N={n}, substeps={substeps}, {mode}")
                row = json.loads(proc.stdout.strip().splitlines()[-1])
                results.append(row)
                if not args.json:
                    print(
                        f"{mode:9s} N={n:5d} substeps={substeps}: {row['env_steps_per_s']:>12,.0f} env-steps/s "
                        f"(best {row['env_steps_per_s_best']:>12,.0f}; {row['step_us']:8.1f} us/step), "
                        f"peak RSS {row['peak_mem_mb']:.0f} MB, warm-up {row['warmup_s']:.1f} s",
                        flush=True,
                    )
    if args.json:
        print(json.dumps({"results": results}, indent=2))
    return 0
