"""The demonstrators' wing actions against the reference phases (the "human" curves of the paper's Fig. 7).

One panel per reference duration: copy 0 (the recording, no noise) of each flight thin, their mean
bold (over the frames all of them recorded), states A-D marked; optionally the action curves of base
policies flown closed loop (computed by the caller, `flysquirrel demos show --policy`) as thick lines.
Reads only the demo file and the curves it is given: it runs no simulation.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.config import TrajectoryConfig
from flysquirrel.demos.dataset import FPS
from flysquirrel.eval.demos import PolicyCurve, times_for
from flysquirrel.io import atomic_path
from flysquirrel.plots.flight import mark_states
from flysquirrel.rollout import OPEN_THRESHOLD


def mean_on_common_frames(records: list[tuple[str, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(time, mean action) over the frames k = round(t * FPS) that every record holds."""
    frames = [np.round(t * FPS).astype(np.int64) for _, t, _ in records]
    common = frames[0]
    for fr in frames[1:]:
        common = np.intersect1d(common, fr)
    values = [a[np.searchsorted(fr, common)] for fr, (_, _, a) in zip(frames, records, strict=True)]
    return common / FPS, np.mean(values, axis=0)


def plot_demos(
    groups: dict[float, list[tuple[str, np.ndarray, np.ndarray]]],
    path: Path,
    *,
    policies: Sequence[PolicyCurve] = (),
    trajectory: TrajectoryConfig = TrajectoryConfig(),
) -> Path:
    """Write the figure (PNG, atomically) of the recordings `groups` (`demos.dataset.read_originals`) to
    `path`, with each `policies` curve thick on the panel of its duration (a duration without demos gets no
    panel); returns `path`."""
    labels = list(dict.fromkeys(c.label for c in policies))  # one colour per policy, in order
    fig = Figure(figsize=(7.0, 2.4 * len(groups)), constrained_layout=True)
    axes = fig.subplots(len(groups), 1, squeeze=False)
    for ax, (duration, records) in zip(axes[:, 0], groups.items(), strict=True):
        for i, (flight, t, a) in enumerate(records):
            ax.plot(t, a, color=f"C{i}", lw=0.8, alpha=0.7, label=flight)
        t_mean, a_mean = mean_on_common_frames(records)
        ax.plot(t_mean, a_mean, color="k", lw=1.6, label=f"pilots' mean ({len(records)})")
        for curve in policies:
            if abs(curve.duration_s - duration) < 1e-9:
                ax.plot(curve.time_s, curve.action, color=f"C{len(records) + labels.index(curve.label)}",
                        lw=3.0, alpha=0.9, label=f"base policy ({curve.label})")
        times = times_for(duration, trajectory)
        mark_states(ax, times)
        ax.axvline(times.t_b, color="0.2", lw=1.0, zorder=0)  # t_B, what the opening times are measured from
        ax.axvspan(0.0, times.t_b, color="C3", alpha=0.06, lw=0)  # acceleration: the wings should be folded
        ax.axhline(OPEN_THRESHOLD, color="0.5", lw=0.6, ls=":")  # the opening-time threshold
        ax.set_xlim(0.0, times.t_end)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(f"T = {duration:g} s\nwing action")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("time since the reference start [s]")
    who = "pilots (copy 0) and base policy closed loop" if policies else "demonstrations (copy 0)"
    fig.suptitle(f"{who}: wing action, acceleration phase shaded", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)
