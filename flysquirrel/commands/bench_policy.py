"""`flysquirrel bench policy`: per-step latency (batch 1, the 240 Hz deployment case) and batch
throughput of the wing controller, torch eager vs onnxruntime (flysquirrel.bench_policy)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from flysquirrel.errors import ConfigError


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


def run_bench_policy(args: BenchPolicyArgs) -> int:
    from flysquirrel.bench_policy import TARGET_US, bench_policy, random_policy
    from flysquirrel.learn.wing_policy import load_any_policy

    if args.calls < 1 or args.warmup < 0 or args.batch < 1 or args.threads < 1:
        raise ConfigError("--calls, --batch and --threads must be >= 1 and --warmup >= 0")
    if args.policy:
        policies = {str(p): load_any_policy(p) for p in args.policy}
    else:
        policies = {"random-residual": random_policy("residual"), "random-naive": random_policy("naive")}
    rows = bench_policy(
        policies,
        calls=args.calls,
        warmup=args.warmup,
        batch=args.batch,
        threads=args.threads,
        exporter=args.exporter,
    )
    if args.json:
        print(json.dumps({"target_us": TARGET_US, "results": rows}, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    title = f"wing controller, {args.threads} thread(s), us per call at batch 1 (target p99 <= {TARGET_US:.0f})"
    table = Table(title=title)
    for col in ("policy", "runtime", "median", "p90", "p99", "cpu", f"B={args.batch} ms", "ok"):
        table.add_column(col, justify="left" if col in ("policy", "runtime") else "right", no_wrap=col == "policy")
    for r in rows:
        table.add_row(
            r["policy"],
            "ort" if r["runtime"] == "onnxruntime" else r["runtime"],
            *(f"{r[k]:.1f}" for k in ("median_us", "p90_us", "p99_us", "cpu_us")),
            f"{r[f'batch{args.batch}_ms']:.2f}",
            "yes" if r["meets_target"] else "no",
        )
    errs = [f"{r['policy']} ({r['mode']}) {r['max_abs_err']:.1e}" for r in rows if "max_abs_err" in r]
    table.caption = (
        f"cpu: process CPU time per call; ok: p99 <= {TARGET_US:.0f} us; ort = onnxruntime, max |ort - torch|: "
        + ", ".join(errs)
    )
    Console().print(table)
    return 0
