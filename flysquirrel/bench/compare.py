"""`flysquirrel bench compare`: flysquirrel's compiled 240 Hz step against crazyflow's, on one CPU core.

Reference: crazyflow 0.4.0, `Sim(n_worlds=N, control="attitude", freq=240)` (its defaults: first-principles
dynamics, Euler, Mellinger attitude controller + force/torque mixer; the controllers' 500 Hz default is
above 240 Hz, so they run every step), stepped one `sim.step()` per control period with a fixed hover
attitude command. flysquirrel: the `flysquirrel bench sim` worker (`bench/sim_worker.py`), compiled, one torch
thread, the default substeps (`SimConfig().substeps`, read at run time).

Both workers run in their own process, pinned with `taskset -c 0` to the same core, one after the other
(A B A B ... for `rounds` rounds) so that the shared machine's noise hits both; the result is the median
of each and the ratio of the medians. JAX is also told to use one thread (XLA_SINGLE_THREAD): pinned to
one core, a thread pool could only time-slice it (unpinned at N = 4096 the step used one core anyway).

crazyflow pins JAX and MuJoCo versions of its own, so its worker may run under another interpreter
(`crazyflow_python`): it is this file run as a script with `python -P` (no flysquirrel, no torch, no
PYTHONPATH needed; `-P` keeps this folder off sys.path), hence only the standard library at the top.
`python -m flysquirrel.bench.compare crazyflow N SECONDS [K]` runs the same worker (prints one JSON line).
With `--steps-per-call K` every round also flies K steps per call on both sides (flysquirrel's compiled
multi-step call against crazyflow's `sim.step(K)`), in the same interleaved order.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REFERENCE_VERSION = "0.4.0"
"""The crazyflow release the comparison is defined against (`pip install crazyflow==0.4.0`)."""
PINNED_CPU = 0
"""The core both workers are pinned to (`taskset -c 0`)."""
XLA_SINGLE_THREAD = "--xla_cpu_multi_thread_eigen=false"
"""XLA_FLAGS of the crazyflow worker: no Eigen thread pool for XLA's CPU kernels (one thread, as torch's).
jaxlib 0.10 has no `intra_op_parallelism_threads` flag (an unknown `--` flag aborts XLA at start)."""
INSTALL_HINT = "pip install -e '.[compare]' (crazyflow==0.4.0) or pass --crazyflow-python PATH"

_WINDOW_S = 0.2  # measuring window, s; the median window rate is the result (as in bench/sim_worker.py)


def crazyflow_worker(num_envs: int, seconds: float, steps_per_call: int = 1) -> dict:
    """env-steps/s of crazyflow's attitude-controlled 240 Hz step, `sim.step(steps_per_call)` per call (1: one
    call per control period; K > 1: crazyflow's own multi-step call, a jax.lax.scan of K steps in one jit).

    Warm-up (JIT) excluded; every window ends with `jax.block_until_ready` on the state, so the
    asynchronously dispatched steps are all counted as done. Imports only jax and crazyflow."""
    import resource

    import crazyflow  # first: it sets SCIPY_ARRAY_API before anything imports scipy
    import jax
    import jax.numpy as jnp
    from crazyflow import Sim

    sim = Sim(n_worlds=num_envs, control="attitude", freq=240)
    # fixed command [roll, pitch, yaw] rad + collective thrust N: level hover, (N, 1 drone, 4)
    hover_n = float(sim.data.params.mass[0]) * 9.81
    sim.attitude_control(jnp.zeros((num_envs, 1, 4)).at[..., 3].set(hover_n))

    k = steps_per_call
    t0 = time.perf_counter()
    for _ in range(3):  # warm-up (and JIT compilation)
        sim.step(k)
    jax.block_until_ready(sim.data.states)
    warmup_s = time.perf_counter() - t0

    rates, cpu_rates, total_steps, calls = [], [], 0, max(1, 10 // k)
    t_start = time.perf_counter()
    while time.perf_counter() - t_start < seconds or len(rates) < 3:
        steps, w0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - w0 < _WINDOW_S:
            for _ in range(calls):
                sim.step(k)
            steps += calls * k
        jax.block_until_ready(sim.data.states)
        rates.append(num_envs * steps / (time.perf_counter() - w0))
        cpu_rates.append(num_envs * steps / max(time.process_time() - c0, 1e-9))
        total_steps += steps
    median = statistics.median(rates)
    return {
        "num_envs": num_envs,
        "steps_per_call": k,
        "env_steps_per_s": median,
        "env_steps_per_s_best": max(rates),
        "step_us": num_envs / median * 1e6,
        "cpu_env_steps_per_s": statistics.median(cpu_rates),
        "peak_mem_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "warmup_s": warmup_s,
        "steps": total_steps,
        "finite": bool(jnp.isfinite(sim.data.states.pos).all()),
        "crazyflow_version": crazyflow.__version__,
        "jax_version": jax.__version__,
        "dynamics": str(sim.dynamics),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def _fail_line(proc: subprocess.CompletedProcess) -> str:
    lines = (proc.stderr or proc.stdout or "").strip().splitlines()
    return lines[-1] if lines else f"exit code {proc.returncode}"


def crazyflow_interpreter(crazyflow_python: str | Path | None) -> tuple[str, str]:
    """(python, crazyflow version) of the interpreter that runs the reference; UserError if it cannot
    `import crazyflow`. None: the current interpreter."""
    from flysquirrel.errors import UserError

    python = str(crazyflow_python) if crazyflow_python is not None else sys.executable
    if not os.access(python, os.X_OK):
        raise UserError(f"--crazyflow-python {python} is not an executable file; {INSTALL_HINT}")
    proc = subprocess.run(
        [python, "-P", "-c", "import crazyflow; print(crazyflow.__version__)"], capture_output=True, text=True
    )
    if proc.returncode != 0:
        raise UserError(f"crazyflow is not importable by {python} ({_fail_line(proc)}); {INSTALL_HINT}")
    return python, proc.stdout.strip().splitlines()[-1]


def _run_pinned(cmd: list[str], env: dict[str, str], what: str, cwd: str | None = None) -> dict:
    proc = subprocess.run(["taskset", "-c", str(PINNED_CPU), *cmd], capture_output=True, text=True, env=env, cwd=cwd)
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        raise RuntimeError(f"{what} worker failed: {_fail_line(proc)} (command: {' '.join(cmd)})")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def bench_compare(
    *, num_envs: int = 4096, seconds: float = 3.0, rounds: int = 3, crazyflow_python: str | Path | None = None,
    steps_per_call: int = 1,
) -> dict:
    """Median env-steps/s of flysquirrel's compiled default step and of crazyflow's, interleaved, one core.

    ratio = flysquirrel / crazyflow (> 1: flysquirrel is faster), one call per control period on both sides.
    steps_per_call K > 1: each round also runs K steps per call on both (flysquirrel's
    `sim.multistep.build_multistep_fn`, K periods unrolled in one compiled graph; crazyflow's `sim.step(K)`),
    reported under "multistep" (only then) with its own ratio. Each round starts every worker anew, so each
    compiles again; only the measured windows count."""
    from flysquirrel.config import SimConfig
    from flysquirrel.errors import ConfigError

    if num_envs < 1 or seconds <= 0 or rounds < 1 or steps_per_call < 1:
        raise ConfigError("bench compare needs --num-envs >= 1, --seconds > 0, --rounds >= 1 and "
                          "--steps-per-call >= 1")
    if PINNED_CPU not in os.sched_getaffinity(0):
        raise ConfigError(f"CPU {PINNED_CPU} is not available to this process (affinity {os.sched_getaffinity(0)})")
    python, version = crazyflow_interpreter(crazyflow_python)
    substeps = SimConfig().substeps
    fs_cmd = [
        sys.executable,
        "-m",
        "flysquirrel.bench.sim_worker",
        str(num_envs),
        str(substeps),
        "compiled",
        str(seconds),
        "1",
        "cpu",
    ]
    cf_cmd = [python, "-P", str(Path(__file__).resolve()), "crazyflow", str(num_envs), str(seconds)]
    cf_env = {**os.environ, "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {XLA_SINGLE_THREAD}".strip()}
    k = steps_per_call
    per_round, multi_rounds = [], []

    def pair(fs_k: list[str], cf_k: list[str], scratch: str) -> dict:
        fs = _run_pinned(fs_cmd + fs_k, dict(os.environ), "flysquirrel")
        cf = _run_pinned(cf_cmd + cf_k, cf_env, "crazyflow", cwd=scratch)
        return {
            "flysquirrel_env_steps_per_s": fs["env_steps_per_s"],
            "crazyflow_env_steps_per_s": cf["env_steps_per_s"],
            "flysquirrel_cpu_env_steps_per_s": fs["cpu_env_steps_per_s"],
            "crazyflow_cpu_env_steps_per_s": cf["cpu_env_steps_per_s"],
            "flysquirrel_warmup_s": fs["warmup_s"],
            "crazyflow_warmup_s": cf["warmup_s"],
            "finite": bool(fs["finite"] and cf["finite"]),
        }

    with tempfile.TemporaryDirectory() as scratch:  # crazyflow's MuJoCo writes MUJOCO_LOG.TXT in its cwd
        for _ in range(rounds):
            per_round.append(pair([], [], scratch))
            if k > 1:
                multi_rounds.append(pair([str(k)], [str(k)], scratch))

    def median(key: str, rows: list[dict] = per_round) -> float:
        return statistics.median(r[key] for r in rows)

    fs_median, cf_median = median("flysquirrel_env_steps_per_s"), median("crazyflow_env_steps_per_s")
    fs_cpu, cf_cpu = median("flysquirrel_cpu_env_steps_per_s"), median("crazyflow_cpu_env_steps_per_s")
    notes = (
        f"ratio = flysquirrel / crazyflow env-steps/s, medians over {rounds} interleaved rounds of ~{seconds:g} s "
        f"each (median of {_WINDOW_S:g} s windows). Both pinned with taskset -c {PINNED_CPU}; torch 1 intra-op "
        f"thread; JAX XLA_FLAGS={cf_env['XLA_FLAGS']!r}. flysquirrel: compiled flight_step (backstepping + "
        f"mixer + motors + servo + wing aero + 6-DOF), {substeps} substeps per 240 Hz step. crazyflow: "
        "Sim(control='attitude', freq=240), first-principles dynamics, Euler, Mellinger attitude + "
        "force/torque controllers every step, one sim.step() per control period, fixed hover command. "
        "cpu_*: env-steps per second of the worker's CPU time, which other processes' time slices on the "
        "shared core do not dilute."
    )
    if version != REFERENCE_VERSION:
        notes += f" crazyflow {version} is not the reference {REFERENCE_VERSION}."
    out = {}
    if k > 1:
        fs_k = median("flysquirrel_env_steps_per_s", multi_rounds)
        cf_k = median("crazyflow_env_steps_per_s", multi_rounds)
        out["multistep"] = {
            "steps_per_call": k,
            "flysquirrel_env_steps_per_s": fs_k,
            "crazyflow_env_steps_per_s": cf_k,
            "ratio": fs_k / cf_k,
            "cpu_ratio": median("flysquirrel_cpu_env_steps_per_s", multi_rounds)
            / median("crazyflow_cpu_env_steps_per_s", multi_rounds),
            "flysquirrel_speedup_over_one_step": fs_k / fs_median,
            "crazyflow_speedup_over_one_step": cf_k / cf_median,
            "rounds": multi_rounds,
        }
        notes += (f" multistep: {k} control periods per call on both sides (flysquirrel: "
                  "sim.multistep.build_multistep_fn, the K steps unrolled in one compiled graph; crazyflow: "
                  "sim.step(K), a jax.lax.scan in one jit), interleaved in the same rounds.")
    return {
        **out,
        "num_envs": num_envs,
        "flysquirrel_env_steps_per_s": fs_median,
        "crazyflow_env_steps_per_s": cf_median,
        "ratio": fs_median / cf_median,
        "flysquirrel_cpu_env_steps_per_s": fs_cpu,
        "crazyflow_cpu_env_steps_per_s": cf_cpu,
        "cpu_ratio": fs_cpu / cf_cpu,
        "rounds": per_round,
        "substeps": substeps,
        "pinned_cpu": PINNED_CPU,
        "crazyflow_version": version,
        "notes": notes,
    }


def run_compare(
    *,
    num_envs: int = 4096,
    seconds: float = 3.0,
    rounds: int = 3,
    crazyflow_python: str | Path | None = None,
    as_json: bool = False,
    steps_per_call: int = 1,
) -> int:
    """`flysquirrel bench compare [--json]`: bench_compare, printed as JSON or as lines."""
    r = bench_compare(num_envs=num_envs, seconds=seconds, rounds=rounds, crazyflow_python=crazyflow_python,
                      steps_per_call=steps_per_call)
    if as_json:
        print(json.dumps(r, indent=2))
        return 0
    for i, row in enumerate(r["rounds"]):
        print(
            f"round {i + 1}: flysquirrel {row['flysquirrel_env_steps_per_s']:>12,.0f}  "
            f"crazyflow {row['crazyflow_env_steps_per_s']:>12,.0f} env-steps/s"
        )
    print(
        f"N={r['num_envs']}, CPU {r['pinned_cpu']}, median: flysquirrel ({r['substeps']} substeps) "
        f"{r['flysquirrel_env_steps_per_s']:,.0f}, crazyflow {r['crazyflow_version']} "
        f"{r['crazyflow_env_steps_per_s']:,.0f} env-steps/s; flysquirrel / crazyflow = {r['ratio']:.2f}x"
    )
    m = r.get("multistep")
    if m is not None:
        print(f"{m['steps_per_call']} steps per call: flysquirrel {m['flysquirrel_env_steps_per_s']:,.0f}, crazyflow "
              f"{m['crazyflow_env_steps_per_s']:,.0f} env-steps/s; flysquirrel / crazyflow = {m['ratio']:.2f}x")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (3, 4) or args[0] != "crazyflow":
        print("usage: python -m flysquirrel.bench.compare crazyflow N SECONDS [STEPS_PER_CALL]", file=sys.stderr)
        return 2
    print(json.dumps(crazyflow_worker(int(args[1]), float(args[2]), int(args[3]) if len(args) == 4 else 1)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
