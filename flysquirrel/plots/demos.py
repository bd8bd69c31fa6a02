"""The demonstrators' wing actions against the reference phases (the "human" curves of the paper's Fig. 7).

One panel per reference duration: copy 0 (the recording, no noise) of each flight thin, their mean
bold (over the frames all of them recorded), states A-D marked; optionally the action curves of base
policies flown closed loop (computed by the caller, `flysquirrel demos show --policy`) as thick lines.
Reads only the demo file and the curves it is given: it runs no simulation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from flysquirrel.config import TrajectoryConfig
from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path
from flysquirrel.learn.dataset import FPS, SCHEMA
from flysquirrel.plots.flight import mark_states
from flysquirrel.sim.trajectory import reference_times

OPEN_THRESHOLD = 0.5
"""A flight has opened its wings at the first action a_t >= 0.5 (as `rollout.fly_episode`)."""


@dataclass(frozen=True)
class PolicyCurve:
    """One closed-loop flight of a base policy: its wing command per 240 Hz control step."""

    label: str
    """Legend name (the policy's run folder)."""
    duration_s: float
    """Reference duration T, s."""
    time_s: np.ndarray  # (K,) s since the reference start, one per control step
    action: np.ndarray  # (K,) commanded a_t in [0, 1]


@dataclass(frozen=True)
class OpeningTime:
    """When a recorded or flown action first reached OPEN_THRESHOLD, relative to t_B."""

    rel_b_s: float
    """t_open - t_B, s (negative: before the end of acceleration); NaN when not seen (see the flags)."""
    before_recording: bool
    """The first recorded frame is already open: the take starts after the onset (e.g. recorded after B),
    so only an upper bound is known: rel_b_s <= recording_start_rel_b_s."""
    recording_start_rel_b_s: float
    """First recorded time - t_B, s."""


def opening_time(time_s: np.ndarray, action: np.ndarray, *, t_b_s: float) -> OpeningTime:
    """First a >= OPEN_THRESHOLD of one series, relative to t_B; NaN if it never opens or opened before
    the take started (then `before_recording`)."""
    start = float(time_s[0]) - t_b_s
    opened = np.flatnonzero(action >= OPEN_THRESHOLD)
    if not opened.size:
        return OpeningTime(math.nan, False, start)
    if opened[0] == 0 and time_s[0] > 0.0:  # open in the very first frame of a take that starts late
        return OpeningTime(math.nan, True, start)
    return OpeningTime(float(time_s[opened[0]]) - t_b_s, False, start)


def times_for(duration_s: float, trajectory: TrajectoryConfig = TrajectoryConfig()):
    """The reference's phase knots (A, B, C, D, end) for one duration."""
    return reference_times(TrajectoryConfig(**{**trajectory.__dict__, "duration_s": duration_s}))


def read_originals(path: Path) -> dict[float, list[tuple[str, np.ndarray, np.ndarray]]]:
    """duration -> [(flight, timestamp (K,) s, action (K,))] of the copy-0 trajectories, flights sorted."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such demo file; run `flysquirrel demos generate` or `demos augment`")
    out: dict[float, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    with h5py.File(path, "r") as f:
        schema = f["data"].attrs.get("schema") if "data" in f else None
        schema = schema.decode() if isinstance(schema, bytes) else schema
        if schema != SCHEMA:
            raise DataError(f"{path}: schema {schema!r}, expected {SCHEMA!r}; pass a file written by "
                            "`flysquirrel demos generate` or `demos augment`")
        for g in f["data"].values():
            if int(g.attrs["copy"]) != 0:
                continue
            flight = g.attrs["flight"]
            flight = flight.decode() if isinstance(flight, bytes) else str(flight)
            out.setdefault(float(g.attrs["duration_s"]), []).append(
                (flight, g["timestamp"][...], g["actions"][...].astype(np.float64)))
    if not out:
        raise DataError(f"{path}: no original (copy 0) trajectories; the file holds no recording")
    return {d: sorted(v, key=lambda r: r[0]) for d, v in sorted(out.items())}


def mean_on_common_frames(records: list[tuple[str, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """(time, mean action) over the frames k = round(t * FPS) that every record holds."""
    frames = [np.round(t * FPS).astype(np.int64) for _, t, _ in records]
    common = frames[0]
    for fr in frames[1:]:
        common = np.intersect1d(common, fr)
    values = [a[np.searchsorted(fr, common)] for fr, (_, _, a) in zip(frames, records, strict=True)]
    return common / FPS, np.mean(values, axis=0)


def plot_demos(
    data: Path,
    path: Path,
    *,
    policies: Sequence[PolicyCurve] = (),
    trajectory: TrajectoryConfig = TrajectoryConfig(),
) -> Path:
    """Write the figure (PNG, atomically) of the demo file `data` to `path`, with each `policies` curve
    thick on the panel of its duration (a duration without demos gets no panel); returns `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = read_originals(data)
    labels = list(dict.fromkeys(c.label for c in policies))  # one colour per policy, in order
    fig, axes = plt.subplots(len(groups), 1, figsize=(7.0, 2.4 * len(groups)), squeeze=False,
                             constrained_layout=True)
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
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return Path(path)
