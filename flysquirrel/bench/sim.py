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
               env: dict | None = None, prefix: Sequence[str] = (), task: str = "brake") -> dict:
    """One worker process: `prefix` (e.g. ("taskset", "-c", "0")) + python -m flysquirrel.bench.sim_worker."""
    cmd = [*prefix, sys.executable, "-m", "flysquirrel.bench.sim_worker", str(num_envs), str(substeps), mode,
           str(seconds), str(threads), device, task]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise RuntimeError(f"benchmark worker failed for N={num_envs}, substeps={substeps}, {mode}: {tail}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_sim(*, num_envs: Sequence[int], substeps: Sequence[int], modes: Sequence[str], seconds: float,
              threads: int = 1, device: str = "cpu", malloc_tuning: bool = False,
              on_row: Callable[[dict], None] | None = None, task: str = "brake") -> list[dict]:
    """One row per (mode, substeps, N), in that order; `on_row` sees each as it comes. task="family": the
    maneuver family's step (per-env vehicle parameters), each row beside the paper task's ("brake")."""
    if threads < 1 or seconds <= 0:
        raise ConfigError("--threads must be >= 1 and --seconds > 0")
    env = {**os.environ, **(MALLOC_TUNING if malloc_tuning else {})}
    rows = []
    for mode in modes:
        for k in substeps:
            for n in num_envs:
                for t in ("brake", "family") if task == "family" else (task,):
                    row = sim_worker(n, k, mode, seconds=seconds, threads=threads, device=device, env=env, task=t)
                    rows.append(row)
                    if on_row is not None:
                        on_row(row)
    return rows
