"""Figure like the paper's Fig. 7: the wing action a_t of each controller, one panel per reference duration.

The paper's reading of it (SPEC §8): naive RL hovers near a = 0.5 (2.0 s) or opens during acceleration
(2.3 s, 2.6 s), the pilots unfold before the acceleration ends, only residual RL keeps a = 0 until state B
and unfolds after it. The acceleration phase [0, t_B] is shaded, t_B dashed. Draws only the arrays given.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path


def _duration_keys(curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]) -> list[str]:
    """All duration keys ("2.0", ...) of all labels, sorted by value."""
    keys = {k for per_label in curves.values() for k in per_label}
    try:
        return sorted(keys, key=float)
    except ValueError as exc:
        raise DataError(f"wing-action curves: duration keys must be numbers like '2.0', got {sorted(keys)}") from exc


def plot_wing_actions(
    curves: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]],
    t_b_s: dict[str, float],
    path: Path,
    *,
    title: str | None = None,
) -> Path:
    """Write the PNG (atomically) to `path` and return it.

    curves[label][duration_key] = (time_s (K,), action (K,)), e.g. label "residual RL", key "2.0";
    t_b_s[duration_key] = t_B, s (end of acceleration, state B). A label may skip a duration.
    """
    if not curves:
        raise DataError("wing-action figure: no curves given; pass at least one label with one duration")
    durations = _duration_keys(curves)
    missing = [d for d in durations if d not in t_b_s]
    if missing:
        raise DataError(f"wing-action figure: no t_B for duration(s) {missing}; pass t_b_s for every duration")
    fig = Figure(figsize=(3.2 * len(durations) + 0.6, 3.0), constrained_layout=True)
    axes = fig.subplots(1, len(durations), squeeze=False, sharey=True)
    handles = {}
    for ax, key in zip(axes[0], durations, strict=True):
        for i, (label, per_label) in enumerate(curves.items()):  # one colour per label in every panel
            if key not in per_label:
                continue
            t, a = (np.asarray(x, dtype=np.float64) for x in per_label[key])
            if t.shape != a.shape or t.ndim != 1:
                raise DataError(f"wing-action curve {label!r} T = {key} s: time {t.shape} and action {a.shape} "
                                "must be 1-D of equal length")
            (handles[label],) = ax.plot(t, a, color=f"C{i}", lw=1.4, label=label)
        t_b = float(t_b_s[key])
        ax.axvspan(0.0, t_b, color="C3", alpha=0.06, lw=0)  # acceleration: the wings should stay folded
        ax.axvline(t_b, color="0.3", ls="--", lw=1.0)
        ax.text(t_b, 1.0, " B", transform=ax.get_xaxis_transform(), ha="left", va="bottom", fontsize=8)
        ax.set_ylim(-0.02, 1.02)  # [0, 1] with room for a line at 0 or 1
        ax.set_title(f"T = {key} s", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("wing action a_t")
    order = [label for label in curves if label in handles]  # legend once, for labels in any panel
    fig.legend([handles[k] for k in order], order, loc="outside lower center", ncol=min(4, len(order)), fontsize=8)
    fig.suptitle(title or "wing action (0 folded, 1 open); acceleration shaded, state B dashed", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)
