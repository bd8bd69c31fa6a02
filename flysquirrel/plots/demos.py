"""The demonstrators' wing actions against the reference phases (the "human" curves of the paper's Fig. 7).

One panel per reference duration: copy 0 (the recording, no noise) of each flight thin, their mean
bold (over the frames all of them recorded), states A-D marked. Reads only the demo file.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from flysquirrel.config import TrajectoryConfig
from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path
from flysquirrel.learn.dataset import FPS, SCHEMA
from flysquirrel.plots.flight import mark_states
from flysquirrel.sim.trajectory import reference_times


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


def plot_demos(data: Path, path: Path, *, trajectory: TrajectoryConfig = TrajectoryConfig()) -> Path:
    """Write the figure (PNG, atomically) of the demo file `data` to `path`; returns `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = read_originals(data)
    fig, axes = plt.subplots(len(groups), 1, figsize=(7.0, 2.4 * len(groups)), squeeze=False,
                             constrained_layout=True)
    for ax, (duration, records) in zip(axes[:, 0], groups.items(), strict=True):
        for i, (flight, t, a) in enumerate(records):
            ax.plot(t, a, color=f"C{i}", lw=0.8, alpha=0.7, label=flight)
        t_mean, a_mean = mean_on_common_frames(records)
        ax.plot(t_mean, a_mean, color="k", lw=2.2, label=f"mean of {len(records)}")
        times = reference_times(TrajectoryConfig(**{**trajectory.__dict__, "duration_s": duration}))
        mark_states(ax, times)
        ax.axvspan(0.0, times.t_b, color="C3", alpha=0.06, lw=0)  # acceleration: the wings should be folded
        ax.set_xlim(0.0, times.t_end)
        ax.set_ylim(-0.05, 1.05)
        ax.set_ylabel(f"T = {duration:g} s\nwing action")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    axes[-1, 0].set_xlabel("time since the reference start [s]")
    fig.suptitle("demonstrations: wing action (copy 0), acceleration phase shaded", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")
    plt.close(fig)
    return Path(path)
