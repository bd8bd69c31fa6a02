"""Learning curves of the PPO runs (residual and naive, one per duration): one panel per metric.

curves[run_name] = {"iteration": [...], "reward": [...], "decreased_velocity": [...], "v_B": [...]};
any metric may be missing (a panel is drawn for each metric that some run has), "iteration" defaults
to 0, 1, 2, ... Reads only the lists given (the training metrics files, parsed by the caller).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path

KNOWN_METRICS = {
    "reward": "mean episode reward",
    "reward_per_step": "reward per step",
    "decreased_velocity": "v_B - v_E [m/s]",
    "v_B": "v_B [m/s]",
}
"""Panel order and y labels; other metric keys follow in the order the runs give them."""
CSV_KEYS = ("iteration", "return", "decreased_velocity", "v_B", "mean_action_accel", "reward_speed_at_b",
            "reward_speed_decrease", "reward_action_rate")
"""The columns of a training run's metrics.csv the report's learning curves read (`learn.train.read_metrics`)."""
TERM_PREFIX = "reward_"
"""metrics.csv's per-term rollout means (reward per step): drawn as one panel, their sum "reward_per_step"."""


def with_reward_per_step(series: dict[str, list[float]]) -> dict[str, list[float]]:
    """A run's series with its reward terms (reward_<term>: the rollout's mean per step) summed into one,
    "reward_per_step": the curve that exists from the first iteration on, before any episode has finished."""
    terms = [k for k in series if k.startswith(TERM_PREFIX) and k != "reward_per_step"]
    if not terms:
        return series
    out = {k: v for k, v in series.items() if k not in terms}
    out["reward_per_step"] = np.sum([np.asarray(series[k], dtype=np.float64) for k in terms], axis=0).tolist()
    return out


def metric_keys(curves: dict[str, dict[str, list[float]]]) -> list[str]:
    """Metrics present in any run: the known ones first, then the others in first-seen order."""
    seen = [k for run in curves.values() for k in run if k != "iteration"]
    return [k for k in KNOWN_METRICS if k in seen] + list(dict.fromkeys(k for k in seen if k not in KNOWN_METRICS))


def plot_learning_curves(curves: dict[str, dict[str, list[float]]], path: Path) -> Path:
    """Write the PNG (atomically) to `path` and return it; one line per run in every panel it has. A run's reward
    terms (reward_<term>) are drawn summed (reward per step); a panel no run has a finite value in (the episode
    metrics of runs whose rollouts are shorter than an episode: smoke) says so instead of being empty."""
    curves = {run: with_reward_per_step(series) for run, series in curves.items()}
    metrics = metric_keys(curves)
    if not metrics:
        raise DataError("learning-curve figure: no run has a metric; pass e.g. {'run': {'reward': [...]}}")
    fig = Figure(figsize=(6.5, 2.2 * len(metrics) + 0.4), constrained_layout=True)
    axes = fig.subplots(len(metrics), 1, sharex=True, squeeze=False)
    handles = {}
    for i, (run, series) in enumerate(curves.items()):
        for ax, key in zip(axes[:, 0], metrics, strict=True):
            if key not in series:
                continue
            y = np.asarray(series[key], dtype=np.float64)
            x = np.asarray(series.get("iteration", np.arange(len(y))), dtype=np.float64)
            if x.shape != y.shape or y.ndim != 1:
                raise DataError(f"learning curve {run!r}: {key} has {y.shape} values for {x.shape} iterations; "
                                "give one value per iteration")
            (handles[run],) = ax.plot(x, y, color=f"C{i}", lw=1.2, label=run)
    for ax, key in zip(axes[:, 0], metrics, strict=True):
        ax.set_ylabel(KNOWN_METRICS.get(key, key), fontsize=8)
        ax.grid(alpha=0.3)
        if not any(np.isfinite(np.asarray(series.get(key, []), dtype=np.float64)).any() for series in curves.values()):
            ax.text(0.5, 0.5, "no episode finished in any run (the rollouts are shorter than an episode)",
                    transform=ax.transAxes, ha="center", va="center", fontsize=8, color="0.4")
            ax.set_yticks([])  # no scale for no data
    fig.legend(list(handles.values()), list(handles), loc="outside lower center", ncol=min(4, len(handles)), fontsize=7)
    axes[-1, 0].set_xlabel("PPO iteration")
    fig.suptitle("learning curves", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)


def plot_validation_curves(runs: dict[str, dict[str, dict[str, list[float]]]], lines: dict[str, dict[str, float]],
                           path: Path) -> Path:
    """The deterministic policy's return on the validation draws against the PPO iteration, one panel per
    duration: runs[duration][run name] = {"iteration": [...], "val_return": [...]} (NaN where not validated),
    lines[duration] = {"oracle": R, "base": R} drawn dashed / dotted. Writes the PNG atomically."""
    if not runs:
        raise DataError("validation-curve figure: no runs given")
    fig = Figure(figsize=(3.3 * len(runs) + 0.6, 3.1), constrained_layout=True)
    axes = fig.subplots(1, len(runs), squeeze=False)[0]
    for ax, (duration, group) in zip(axes, runs.items(), strict=True):
        for i, (name, series) in enumerate(group.items()):
            x = np.asarray(series.get("iteration", []), dtype=np.float64)
            y = np.asarray(series.get("val_return", []), dtype=np.float64)
            keep = np.isfinite(y)
            ax.plot(x[keep], y[keep], marker="o", ms=2.5, lw=1.0, color=f"C{i}", label=name)
        for key, style in (("oracle", "--"), ("base", ":")):
            if key in lines.get(duration, {}):
                ax.axhline(lines[duration][key], color="k", ls=style, lw=1.0, label=f"{key} (validation draws)")
        ax.set_title(f"T = {duration} s", fontsize=9)
        ax.set_xlabel("PPO iteration", fontsize=8)
        ax.grid(alpha=0.3)
        ax.tick_params(labelsize=7)
    axes[0].set_ylabel("validation return R (deterministic)", fontsize=8)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(4, len(labels)), fontsize=7)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)
