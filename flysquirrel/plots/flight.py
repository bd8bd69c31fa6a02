"""Figure like the paper's Fig. 6: reference vs actual pitch, forward speed, motor thrusts with the
saturation limit and the wing opening over time, states A-D marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.io import atomic_path
from flysquirrel.sim.trajectory import ReferenceTimes


def mark_states(ax, times: ReferenceTimes) -> None:
    for label, t in zip("ABCD", (times.t_a, times.t_b, times.t_c, times.t_d), strict=True):
        ax.axvline(t, color="0.6", lw=0.8, ls="--", zorder=0)
        ax.text(t, 1.0, label, transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)


def plot_flight(
    log, times: ReferenceTimes, path: Path, *, thrust_max_n: float, title: str, env: int = 0
) -> Path:
    """Four stacked panels for env `env` of a `FlightLog`; written atomically as PNG."""
    t = log.time_s
    fig = Figure(figsize=(7.0, 8.0), constrained_layout=True)
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    ax.plot(t, np.degrees(log.pitch_ref[env]), "C0", label="reference")
    ax.plot(t, np.degrees(log.pitch[env]), "C3", label="actual")
    ax.set_ylabel("pitch [deg]")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[1]
    ax.plot(t, log.vel_w[env, :, 0], "C3", label="forward speed")
    ax.plot(t, -log.vel_w[env, :, 2], "C2", lw=0.8, label="climb rate")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("speed [m/s]")
    ax.legend(loc="upper left", fontsize=8)
    ax = axes[2]
    for i in range(4):
        ax.plot(t, log.thrust_n[env, :, i], lw=1.0, label=f"motor {i + 1}")
    ax.axhline(thrust_max_n, color="k", ls=":", lw=1.0, label="max thrust")
    ax.set_ylabel("thrust [N]")
    ax.legend(loc="upper left", fontsize=7, ncol=5)
    ax = axes[3]
    ax.step(t[:-1], log.wing_cmd[env], "C1", where="post", lw=0.8, label="command a_t")
    ax.plot(t, log.opening[env], "C0", label="servo opening")
    ax.set_ylim(-0.05, 1.05)
    ax.set_ylabel("wing")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper left", fontsize=8)
    for ax in axes:
        mark_states(ax, times)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return path
