"""A training's bookkeeping sinks, apart from its loop (learn/train.py): metrics.csv, TensorBoard (tb/), the
progress bar and the plain log lines. Only rank 0 writes; on the other ranks every call is a no-op, so the loop
has no `rank == 0` islands for its logging.
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Callable
from pathlib import Path

from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from flysquirrel.io import atomic_path


class TrainLogger:
    """metrics.csv (rewritten from `history` at a resume, then one row appended per iteration), tb/ (every finite
    float of a row, purged after `start_it`), a tqdm bar with return / v_B / v_E and a `log` line every tenth."""

    def __init__(self, out: Path, *, rank: int, history: list[dict], start_it: int, total: int, desc: str,
                 progress: bool, log: Callable[[str], None] | None) -> None:
        self.on, self.total, self.log = rank == 0, total, log
        self.csv_path = Path(out) / "metrics.csv"
        self.writer = SummaryWriter(str(Path(out) / "tb"), purge_step=start_it) if self.on else None
        if self.on:
            rewrite_csv(self.csv_path, history)
        self.t_start = time.perf_counter()
        self.bar = tqdm(total=total, initial=start_it, disable=not progress or not self.on, desc=desc, unit="it",
                        dynamic_ncols=True)

    def iteration(self, it: int, row: dict) -> None:
        """Record iteration `it`'s row (0-based) in every sink."""
        if not self.on:
            return
        append_csv(self.csv_path, row)
        for k, v in row.items():
            if k != "iteration" and isinstance(v, float) and math.isfinite(v):
                self.writer.add_scalar(tb_name(k), v, it)
        self.bar.set_postfix(ret=f"{row['return']:.2f}", vB=f"{row['v_B']:.2f}", vE=f"{row['v_E']:.2f}",
                             dv=f"{row['decreased_velocity']:.3f}", refresh=False)
        self.bar.update(1)
        done = it + 1
        if self.log is not None and (done % max(1, self.total // 10) == 0 or done == self.total):
            self.log(progress_line(done, self.total, row, time.perf_counter() - self.t_start))

    def close_bar(self) -> None:
        self.bar.close()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def progress_line(done_it: int, iterations: int, row: dict, elapsed_s: float) -> str:
    """The log line of an iteration: the last finished episodes' metrics, or, before any episode has finished (a
    smoke run's rollouts are shorter than an episode), the reward per step of the iteration's rollout."""
    head = f"iteration {done_it}/{iterations}: "
    if math.isfinite(row.get("return", math.nan)):
        body = (f"return {row['return']:.3f}, v_B {row['v_B']:.3f}, v_B - v_E {row['decreased_velocity']:.3f} m/s")
    else:
        terms = {k.removeprefix("reward_"): v for k, v in row.items() if k.startswith("reward_")}
        body = (f"no episode finished yet; reward per step {sum(terms.values()):.4f} ("
                + ", ".join(f"{k} {v:.4f}" for k, v in terms.items()) + ")")
    return f"{head}{body}, {elapsed_s:.0f} s"


def tb_name(key: str) -> str:
    """TensorBoard tag of a metrics column: Loss/, Reward/, Perf/ (timings) or Episode/."""
    for prefix, group in (("loss_", "Loss/"), ("reward_", "Reward/")):
        if key.startswith(prefix):
            return group + key[len(prefix):]
    if key.endswith("_s"):
        return "Perf/" + key
    return "Episode/" + key


def rewrite_csv(path: Path, history: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            if history:
                w = csv.DictWriter(f, fieldnames=list(history[0]))
                w.writeheader()
                w.writerows(history)


def append_csv(path: Path, row: dict) -> None:
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def read_metrics(path: Path, keys=("iteration", "return", "decreased_velocity", "v_B", "mean_action_accel")
                 ) -> dict[str, list[float]]:
    """Columns of a run's metrics.csv (the ones present among `keys`)."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in keys if rows and k in rows[0]}
