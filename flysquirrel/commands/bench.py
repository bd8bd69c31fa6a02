"""`flysquirrel bench sim | accuracy | compare | train | pretrain | policy | gym`: speed and accuracy, measured, never
asserted.

Speeds are only comparable as ratios within one run: the machine is shared (README, Speed).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from flysquirrel.commands import FlightFlags
from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError


@dataclass(frozen=True)
class BenchSimArgs:
    """Env-steps/s and memory of the 240 Hz step (controller, mixer, motors, servos, aero, dynamics)."""

    num_envs: tuple[int, ...] = (1, 256, 4096)
    """Batch sizes N."""
    substeps: tuple[int, ...] = (1, 2)
    """Physics substeps per control step."""
    modes: tuple[Literal["eager", "compiled"], ...] = ("eager", "compiled")
    """Eager torch and/or torch.compile (inductor) of the step (`sim.flight.build_step_fn`)."""
    seconds: float = 3.0
    """Measuring time per configuration, s (after warm-up and compilation)."""
    threads: int = 1
    """torch intra-op threads."""
    device: str = "cpu"
    """torch device."""
    task: Literal["brake", "family"] = "brake"
    """'brake': the paper task's step; 'family': the maneuver family's (91 references, per-env mass and servo
    rate as step inputs), each row beside the paper task's."""
    malloc_tuning: bool = False
    """Run the workers with the glibc malloc settings of `bench.sim.MALLOC_TUNING` (on the 2-core CPU: no
    effect beyond the machine's noise; README, Speed)."""
    steps_per_call: tuple[int, ...] = (1,)
    """Control steps per call K: 1 is the env's step (`build_step_fn`), K > 1 flies K steps in one call
    (`sim.multistep.build_multistep_fn`, one graph; compiling unrolls the K steps). Two or more values: each
    row also gets the per-call overhead (the intercept of call time against K)."""
    json: bool = False
    """Print {"results": [...]} as JSON."""


@dataclass(frozen=True)
class BenchAccuracyArgs:
    """Integration error on the nine paper cells (T x wings folded / after-b / open) against RK4-16 float64,
    with each setting's throughput beside it (`bench.accuracy`)."""

    integrators: tuple[Literal["midpoint", "euler", "rk4"], ...] = ("midpoint", "euler")
    """Schemes to score (SimConfig.integrator)."""
    substeps: tuple[int, ...] = (1, 2)
    """Physics substeps per 240 Hz control step."""
    dtypes: tuple[Literal["float32", "float64"], ...] = ("float32",)
    """Float types to score."""
    throughput: bool = True
    """Also measure each setting's env-steps/s (compiled and eager, N = num_envs, one subprocess each)."""
    num_envs: int = 4096
    """Batch of the throughput measurement."""
    seconds: float = 1.0
    """Measuring time per throughput configuration, s."""
    cpu: int | None = None
    """Pin the throughput workers to this CPU (e.g. 0; None: no pinning)."""
    json: bool = False
    """Print the whole table as JSON."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields (the physics flown; sim fields are
    replaced per setting); flags override it."""
    flight: FlightFlags = field(default_factory=FlightConfig)


@dataclass(frozen=True)
class BenchCompareArgs:
    """The compiled default step against crazyflow's attitude-controlled step, both on one pinned CPU core."""

    num_envs: int = 4096
    """Worlds N of both simulators."""
    seconds: float = 3.0
    """Measuring time per worker and round, s."""
    rounds: int = 3
    """Interleaved rounds (flysquirrel, crazyflow, flysquirrel, ...): the machine's noise hits both."""
    crazyflow_python: Path | None = None
    """A python that can import crazyflow==0.4.0 (default: this one; `pip install -e '.[compare]'`)."""
    steps_per_call: int = 1
    """K > 1: also K control steps per call on both sides in every round (flysquirrel's compiled multi-step
    call, crazyflow's `sim.step(K)`), reported under "multistep"."""
    json: bool = False
    """Print the result as JSON."""


@dataclass(frozen=True)
class BenchRolloutArgs:
    """Whole rollouts one step per call against many steps per call, timed in one run (`bench.rollout`):
    the calibration's compiled cell model and the oracle's search."""

    workloads: tuple[Literal["calibration", "oracle", "gym"], ...] = ("calibration", "oracle")
    """Which rollouts to time (gym: the one-drone env, eager against compiled, CPU time per step)."""
    rounds: int = 3
    """Interleaved rounds (one step per call, many, one, ...); medians are compared."""
    steps_per_call: int = 8
    """K of the calibration's compiled chunk (the oracle flies rollout's DEFAULT_CHUNK, eager)."""
    json: bool = False
    """Print the result as JSON."""


@dataclass(frozen=True)
class BenchTrainArgs:
    """One PPO iteration at the paper's sizes, residual vs naive, split into env / base / rollout / update."""

    num_envs: int = 4096
    """Parallel drones."""
    iterations: int = 3
    """Measured PPO iterations per mode (after one warm-up iteration)."""
    base: Path | None = None
    """The base policy model.pt (default: a random one of the paper's size; same cost)."""
    threads: int = 1
    """torch intra-op threads."""
    json: bool = False
    """Print the result as JSON."""


@dataclass(frozen=True)
class BenchPretrainArgs:
    """Pretraining windows/s, `act` latency at B = 4096, the default preset's wall time to its target."""

    data: Path | None = None
    """A demonstration file (default: the pipeline's own 909 trajectories, generated first)."""
    threads: int = 1
    """torch intra-op threads."""
    json: bool = False
    """Print the result as JSON."""


@dataclass(frozen=True)
class BenchPolicyArgs:
    """Latency of the wing controller at batch 1 (median, p99 over `calls`) and throughput at `batch`."""

    policy: tuple[Path, ...] = ()
    """policy.pt / model.pt files; none: a random residual and a random naive policy (latency does not
    depend on the weights)."""
    calls: int = 2000
    """Timed batch-1 calls per runtime, after `warmup` untimed ones."""
    warmup: int = 200
    """Untimed calls before the batch-1 timing."""
    batch: int = 4096
    """Batch size of the throughput measurement (the training batch)."""
    threads: int = 1
    """torch intra-op threads and onnxruntime intra-op threads (1: the deployment case)."""
    exporter: Literal["dynamo", "torchscript"] = "dynamo"
    """ONNX exporter for the onnxruntime rows (flysquirrel export --exporter)."""
    json: bool = False
    """Print {"target_us", "results": [...]} as JSON (else a table)."""


def run_sim(args: BenchSimArgs) -> int:
    from flysquirrel.bench.sim import bench_sim

    def show(row: dict) -> None:
        if not args.json:
            overhead = f", overhead {row['overhead_us']:.0f} us/call" if "overhead_us" in row else ""
            print(f"{row['task']:6s} {row['mode']:9s} N={row['num_envs']:5d} substeps={row['substeps']} "
                  f"K={row['steps_per_call']:3d}: "
                  f"{row['env_steps_per_s']:>12,.0f} env-steps/s (best {row['env_steps_per_s_best']:>12,.0f}; "
                  f"{row['step_us']:8.1f} us/step, {row['call_us']:8.1f} us/call{overhead}), "
                  f"peak RSS {row['peak_mem_mb']:.0f} MB, warm-up {row['warmup_s']:.1f} s", flush=True)

    rows = bench_sim(num_envs=args.num_envs, substeps=args.substeps, modes=args.modes, seconds=args.seconds,
                     threads=args.threads, device=args.device, malloc_tuning=args.malloc_tuning,
                     steps_per_call=args.steps_per_call, on_row=show, task=args.task)
    if args.json:
        print(json.dumps({"results": rows}, indent=2))
    return 0


def run_accuracy(args: BenchAccuracyArgs) -> int:
    import sys

    from flysquirrel.bench.accuracy import accuracy_table

    if min(args.substeps, default=0) < 1 or args.num_envs < 1 or args.seconds <= 0:
        raise ConfigError("--substeps and --num-envs must be >= 1 and --seconds > 0")

    def progress(msg: str) -> None:
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    table = accuracy_table(args.integrators, args.substeps, args.dtypes, flight=args.flight,
                           measure_throughput=args.throughput, num_envs=args.num_envs, seconds=args.seconds,
                           cpu=args.cpu, progress=progress)
    if args.json:
        print(json.dumps(table, indent=2))
        return 0
    conv = table["reference_convergence"]
    print(f"\nreference RK4-16 float64; RK4-16 vs RK4-32: {conv['max_abs_err_v_B_m_s'] * 1e3:.4f} / "
          f"{conv['max_abs_err_v_E_m_s'] * 1e3:.4f} mm/s (v_B / v_E; converged: {conv['converged']})")
    head = f"{'setting':18s} {'max|err| v_B':>13s} {'max|err| v_E':>13s}  ok"
    if args.throughput:
        head += f" {'compiled':>12s} {'eager':>12s}  (env-steps/s, N={args.num_envs})"
    print(head)
    for r in table["settings"]:
        name = f"{r['integrator']}-{r['substeps']} {r['dtype']}"
        line = (f"{name:18s} {r['max_abs_err_v_B_m_s'] * 1e3:10.3f} mm {r['max_abs_err_v_E_m_s'] * 1e3:10.3f} mm  "
                f"{'yes' if r['within_tolerance'] else 'no ':3s}")
        if args.throughput:
            line += f" {r['compiled_env_steps_per_s']:12,.0f} {r['eager_env_steps_per_s']:12,.0f}"
        print(line)
    print(f"ok: both errors <= {table['tolerance_m_s'] * 1e3:.0f} mm/s; speeds compare only as ratios in one run")
    return 0


def run_compare(args: BenchCompareArgs) -> int:
    from flysquirrel.bench.compare import run_compare as compare

    return compare(num_envs=args.num_envs, seconds=args.seconds, rounds=args.rounds,
                   crazyflow_python=args.crazyflow_python, as_json=args.json, steps_per_call=args.steps_per_call)


def run_rollout(args: BenchRolloutArgs) -> int:
    import sys

    from flysquirrel.bench.rollout import bench_rollout

    if args.rounds < 1 or args.steps_per_call < 1:
        raise ConfigError("--rounds and --steps-per-call must be >= 1")
    result = bench_rollout(workloads=args.workloads, rounds=args.rounds, steps_per_call=args.steps_per_call,
                           progress=lambda msg: print(msg, file=sys.stderr if args.json else sys.stdout, flush=True))
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for name in args.workloads:
        r = result[name]
        print(f"{name}: one step per call {r['one_step_s']:.2f} s, many steps per call {r['multistep_s']:.2f} s: "
              f"{r['speedup']:.2f}x faster (medians of {args.rounds} interleaved rounds)")
    return 0


def run_train(args: BenchTrainArgs) -> int:
    from flysquirrel.bench.train import bench_train

    result = bench_train(num_envs=args.num_envs, iterations=args.iterations, base=args.base, threads=args.threads)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    for mode, r in result["modes"].items():
        print(f"{mode:8s} N={result['num_envs']}: {r['iteration_s']:.3f} s/iteration = env {r['env_s']:.3f} + "
              f"base {r['base_s']:.3f} + rest of rollout {r['rollout_other_s']:.3f} + update {r['update_s']:.3f} "
              f"({r['env_steps_per_s']:,.0f} env-steps/s)")
    print(f"residual / naive iteration time: {result['residual_over_naive']:.2f}x (target <= 1.5x)")
    return 0


def run_pretrain(args: BenchPretrainArgs) -> int:
    from flysquirrel.bench.pretrain import bench_pretrain

    result = bench_pretrain(args.data, threads=args.threads)
    print(json.dumps(result, indent=2) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))
    return 0


def run_policy(args: BenchPolicyArgs) -> int:
    from rich.console import Console
    from rich.table import Table

    from flysquirrel.bench.policy import TARGET_US, bench_policy, random_policy
    from flysquirrel.eval.controllers import load_policy_file

    if args.calls < 1 or args.warmup < 0 or args.batch < 1 or args.threads < 1:
        raise ConfigError("--calls, --batch and --threads must be >= 1 and --warmup >= 0")
    if args.policy:
        policies = {str(p): load_policy_file(p) for p in args.policy}
    else:
        policies = {"random-residual": random_policy("residual"), "random-naive": random_policy("naive")}
    rows = bench_policy(policies, calls=args.calls, warmup=args.warmup, batch=args.batch, threads=args.threads,
                        exporter=args.exporter)
    if args.json:
        print(json.dumps({"target_us": TARGET_US, "results": rows}, indent=2))
        return 0
    table = Table(title=f"wing controller, {args.threads} thread(s), us per call at batch 1 (target p99 <= "
                        f"{TARGET_US:.0f})")
    for col in ("policy", "runtime", "median", "p90", "p99", "cpu", f"B={args.batch} ms", "ok"):
        table.add_column(col, justify="left" if col in ("policy", "runtime") else "right", no_wrap=col == "policy")
    for r in rows:
        table.add_row(r["policy"], "ort" if r["runtime"] == "onnxruntime" else r["runtime"],
                      *(f"{r[k]:.1f}" for k in ("median_us", "p90_us", "p99_us", "cpu_us")),
                      f"{r[f'batch{args.batch}_ms']:.2f}", "yes" if r["meets_target"] else "no")
    errs = [f"{r['policy']} ({r['mode']}) {r['max_abs_err']:.1e}" for r in rows if "max_abs_err" in r]
    table.caption = (f"cpu: process CPU time per call; ok: p99 <= {TARGET_US:.0f} us; ort = onnxruntime, "
                     "max |ort - torch|: " + ", ".join(errs))
    Console().print(table)
    return 0


@dataclass(frozen=True)
class BenchGymArgs:
    """Env-steps/s of the one-drone gymnasium env and, at N drones, of the torch env and the SB3 VecEnv."""

    num_envs: int = 1024
    """Drones N of the batched rows (torch and the stable-baselines3 adapter, numpy in and out)."""
    seconds: float = 3.0
    """Measuring time per row, s (after 20 untimed steps)."""
    threads: int = 1
    """torch intra-op threads."""
    json: bool = False
    """Print {"results": [...]} as JSON."""


def run_gym(args: BenchGymArgs) -> int:
    from flysquirrel.bench.clients import bench_clients

    if args.num_envs < 1 or args.seconds <= 0 or args.threads < 1:
        raise ConfigError("--num-envs and --threads must be >= 1 and --seconds > 0")
    rows = bench_clients(num_envs=args.num_envs, seconds=args.seconds, threads=args.threads)
    if args.json:
        print(json.dumps({"results": rows}, indent=2))
        return 0
    for r in rows:
        print(f"{r['client']:9s} N={r['num_envs']:5d}: {r['env_steps_per_s']:>12,.0f} env-steps/s, "
              f"{r['cpu_us_per_env_step']:9.2f} us CPU per env-step")
    return 0
