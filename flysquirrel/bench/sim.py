"""`flysquirrel bench sim`: throughput and memory of the full 240 Hz step, measured, not asserted.

Each configuration runs in its own subprocess (`bench.sim_worker`) so that its peak memory (max RSS) is
its own and one configuration's compiled kernels or allocations cannot help or hurt another. Speeds are
only comparable as ratios within one run: the machine is shared.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence

from flysquirrel.errors import ConfigError

# glibc malloc settings for the workers (`--malloc-tuning`): keep freed memory in the process instead
# of returning it to the OS after every step (no mmap below 32 MiB, no trimming below 4 GiB, 256 MiB
# of padding per heap growth). They must be set before the process starts, hence the subprocess.
MALLOC_TUNING = {
    "MALLOC_MMAP_THRESHOLD_": "33554432",
    "MALLOC_TRIM_THRESHOLD_": "4294967296",
    "MALLOC_TOP_PAD_": "268435456",
}


def sim_worker(num_envs: int, substeps: int, mode: str, *, seconds: float, threads: int, device: str,
               env: dict | None = None, prefix: Sequence[str] = (), steps_per_call: int = 1,
               task: str = "brake") -> dict:
    """One worker process: `prefix` (e.g. ("taskset", "-c", "0")) + python -m flysquirrel.bench.sim_worker."""
    cmd = [*prefix, sys.executable, "-m", "flysquirrel.bench.sim_worker", str(num_envs), str(substeps), mode,
           str(seconds), str(threads), device, str(steps_per_call), task]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"benchmark worker failed for N={num_envs}, substeps={substeps}, {mode}, "
                           f"K={steps_per_call}: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_sim(*, num_envs: Sequence[int], substeps: Sequence[int], modes: Sequence[str], seconds: float,
              threads: int = 1, device: str = "cpu", malloc_tuning: bool = False,
              steps_per_call: Sequence[int] = (1,), on_row: Callable[[dict], None] | None = None,
              task: str = "brake") -> list[dict]:
    """One row per (mode, substeps, N, task, K steps per call), in that order; `on_row` sees each as it comes.
    task="family": the maneuver family's step (per-env vehicle parameters), each row beside the paper task's
    ("brake").

    With two or more K for one (mode, substeps, N, task), every row of it gets `overhead_us`: the fixed cost of a
    call from the least-squares line call_us = overhead_us + K x per-step cost through those rows."""
    if threads < 1 or seconds <= 0 or min(steps_per_call, default=0) < 1:
        raise ConfigError("--threads and --steps-per-call must be >= 1 and --seconds > 0")
    if task == "family" and max(steps_per_call) > 1:
        raise ConfigError("--task family flies one step per call (the K-step chunk has no per-env vehicle "
                          "parameters yet); drop --steps-per-call or use --task brake")
    env = {**os.environ, **(MALLOC_TUNING if malloc_tuning else {})}
    rows = []
    for mode in modes:
        for sub in substeps:
            for n in num_envs:
                for t in ("brake", "family") if task == "family" else (task,):
                    group = []
                    for k in steps_per_call:
                        row = sim_worker(n, sub, mode, seconds=seconds, threads=threads, device=device, env=env,
                                         steps_per_call=k, task=t)
                        group.append(row)
                        if len(set(steps_per_call)) > 1 and k == steps_per_call[-1]:
                            fixed = call_overhead_us([r["steps_per_call"] for r in group],
                                                     [r["call_us"] for r in group])
                            for r in group:
                                r["overhead_us"] = fixed
                        rows.append(row)
                        if on_row is not None:
                            on_row(row)
    return rows


def call_overhead_us(steps_per_call: Sequence[int], call_us: Sequence[float]) -> float:
    """The intercept of the least-squares line call_us = a + b K: the cost of a call that flies no step.

    E.g. K = 1, 8 at 300 and 650 us per call: b = 350 / 7 = 50 us per step, a = 300 - 50 = 250 us."""
    k = [float(x) for x in steps_per_call]
    mk, mc = sum(k) / len(k), sum(call_us) / len(call_us)
    b = sum((x - mk) * (y - mc) for x, y in zip(k, call_us, strict=True)) / sum((x - mk) ** 2 for x in k)
    return mc - b * mk
