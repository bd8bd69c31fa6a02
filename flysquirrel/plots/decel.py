"""Figure like the paper's Fig. 8: how far and how fast the drone still travels after state B.

Two stacked panels from a little before t_B to the end: forward position x - x(t_B) (the distance
travelled after B) and forward speed v_x, one line per flight (e.g. residual RL vs nominal = folded).
The legend carries the stopping metrics of each flight: v_B, v_E, v_B - v_E (Table III) and the
distance after B. Draws only the logs given (no simulation here).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path

LEAD_S = 0.25
"""Time shown before t_B, s."""


def stopping_metrics(log, t_b_s: float, *, env_index: int = 0) -> dict[str, float]:
    """v_B = v_x(t_B), v_E = v_x(end) (m/s, linear interpolation in time), their difference, and the
    forward distance after B = x(end) - x(t_B), m, of env `env_index` of a `FlightLog`."""
    t = np.asarray(log.time_s, dtype=np.float64)
    n = log.pos_w.shape[0]
    if not 0 <= env_index < n:
        raise DataError(f"flight log has {n} env(s); env_index {env_index} is out of range")
    if not t[0] <= t_b_s <= t[-1]:
        raise DataError(f"t_B = {t_b_s:.3f} s lies outside the flight log ({t[0]:.3f} to {t[-1]:.3f} s)")
    x = log.pos_w[env_index, :, 0]
    v = log.vel_w[env_index, :, 0]  # world x = direction of travel (SPEC §1)
    v_b = float(np.interp(t_b_s, t, v))
    v_e = float(v[-1])
    return {
        "v_B": v_b,
        "v_E": v_e,
        "decreased_velocity": v_b - v_e,
        "distance_after_b_m": float(x[-1] - np.interp(t_b_s, t, x)),
    }


def plot_deceleration(
    logs: dict, t_b_s: float, path: Path, *, env_index: int = 0, title: str | None = None
) -> Path:
    """Write the PNG (atomically) to `path` and return it. logs[label] = FlightLog of the same reference
    (t_b_s = its t_B, s); env `env_index` of each log is drawn."""
    if not logs:
        raise DataError("deceleration figure: no flight logs given; pass at least one label")
    fig = Figure(figsize=(6.5, 5.0), constrained_layout=True)
    ax_x, ax_v = fig.subplots(2, 1, sharex=True)
    t_end = t_b_s
    for i, (label, log) in enumerate(logs.items()):
        m = stopping_metrics(log, t_b_s, env_index=env_index)
        t = np.asarray(log.time_s, dtype=np.float64)
        shown = t >= t_b_s - LEAD_S
        x_rel = log.pos_w[env_index, :, 0] - np.interp(t_b_s, t, log.pos_w[env_index, :, 0])
        text = (f"{label}: v_B {m['v_B']:.2f}, v_E {m['v_E']:.2f}, v_B - v_E {m['decreased_velocity']:.3f} m/s, "
                f"{m['distance_after_b_m']:.2f} m after B")
        ax_x.plot(t[shown], x_rel[shown], color=f"C{i}", lw=1.4, label=text)
        ax_v.plot(t[shown], log.vel_w[env_index, shown, 0], color=f"C{i}", lw=1.4)
        ax_v.plot(t[-1], m["v_E"], "o", color=f"C{i}", ms=4)  # v_E, the end of the episode
        t_end = max(t_end, float(t[-1]))
    for ax in (ax_x, ax_v):
        ax.axvline(t_b_s, color="0.3", ls="--", lw=1.0)
        ax.text(t_b_s, 1.0, " B", transform=ax.get_xaxis_transform(), ha="left", va="bottom", fontsize=8)
        ax.grid(alpha=0.3)
    ax_x.axhline(0.0, color="k", lw=0.5)
    ax_v.axhline(0.0, color="k", lw=0.5)
    ax_x.set_ylabel("x - x(t_B) [m]")
    ax_v.set_ylabel("forward speed v_x [m/s]")
    ax_v.set_xlabel("time [s]")
    ax_v.set_xlim(t_b_s - LEAD_S, t_end)
    ax_x.legend(loc="upper left", fontsize=7)
    fig.suptitle(title or "deceleration after state B", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)
