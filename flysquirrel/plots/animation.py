"""Side-view GIF of flights: x forward, altitude h = -z up, one row per flight (e.g. residual vs nominal).

Each row: the track (the drone magnified, the factor is printed, or it would be a dot; the states A-D
marked where the flight is at the reference's knot times) and a close-up at true scale that follows the
drone. The drone is drawn at its logged attitude (full quaternion: pitch tilts the body) in an oblique
side view, world (x, y, z) -> screen (x + k y cos 210 deg, -z + k y sin 210 deg), k = 0.5: the right wing
(y > 0, towards the viewer) sits down-left of the body, the left wing up-right. The membranes are the
polygons of `sim/wing.py` at the logged (actual, servo) opening, so the folded decagon and the open
octagon differ visibly; the close-up also shows the reference pitch (dashed) and the membrane area.

Frames are blitted (static axes drawn once) and written with Pillow: matplotlib's PillowWriter redraws
every axis per frame (~170 ms a frame here, 17 s for 100 frames of two flights).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flysquirrel.config import WingGeometry
from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path
from flysquirrel.plots.sideview import CLOSE_UP_M, DRONE_FRACTION, project, row_data
from flysquirrel.sim.trajectory import ReferenceTimes

MAX_FRAMES = 120
"""Frames when stride is None (stride = ceil(states / MAX_FRAMES))."""


def _frame_indices(logs: dict, stride: int | None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Frame times (the longest log's samples, every stride-th and the last) and each log's state index
    at them (a shorter log holds its last state)."""
    longest = max(logs.values(), key=lambda log: log.time_s[-1])
    t = np.asarray(longest.time_s, dtype=np.float64)
    if stride is None:
        stride = max(1, math.ceil(len(t) / MAX_FRAMES))
    if stride < 1:
        raise DataError(f"flight animation: stride must be >= 1 (None: at most {MAX_FRAMES} frames), got {stride}")
    sel = np.arange(0, len(t), stride)
    if sel[-1] != len(t) - 1:
        sel = np.append(sel, len(t) - 1)
    frame_t = t[sel]
    idx = {k: np.clip(np.searchsorted(log.time_s, frame_t + 1e-9, side="right") - 1, 0, len(log.time_s) - 1)
           for k, log in logs.items()}
    return frame_t, idx


def render_flight_gif(
    logs: dict,
    times: ReferenceTimes,
    path: Path,
    *,
    env_index: int = 0,
    fps: int = 20,
    stride: int | None = None,
    geometry: WingGeometry = WingGeometry(),
) -> Path:
    """Write the GIF (atomically) to `path` and return it. logs[label] = FlightLog of the reference whose
    knots are `times`; env `env_index` of each is drawn, one row per label, `fps` frames per second;
    every `stride`-th state is a frame (default: at most 120 frames)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon
    from PIL import Image

    if not logs:
        raise DataError("flight animation: no flight logs given; pass at least one label")
    if fps < 1:
        raise DataError(f"flight animation: fps must be >= 1, got {fps}")
    for label, log in logs.items():
        if not 0 <= env_index < log.pos_w.shape[0]:
            raise DataError(f"flight log {label!r} has {log.pos_w.shape[0]} env(s); env_index {env_index} "
                            "is out of range")
    frame_t, idx = _frame_indices(logs, stride)
    tracks = np.concatenate([project(log.pos_w[env_index]) for log in logs.values()])
    x_lo, x_hi = tracks[:, 0].min(), tracks[:, 0].max()
    x_span = max(x_hi - x_lo, 1.0)
    scale = max(1.0, DRONE_FRACTION * x_span / geometry.envelope_m[0])
    pad = 0.6 * scale * geometry.envelope_m[0]  # room for the magnified drone around the track
    rows = {label: row_data(log, idx[label], env_index, geometry, scale) for label, log in logs.items()}
    h_range = max(np.ptp(r["track"][:, 1]) for r in rows.values())
    h_half = 0.5 * max(h_range + 2 * pad, 0.33 * (x_span + 2 * pad))  # at least as tall as the close-up

    n = len(logs)
    fig = plt.figure(figsize=(5.6, 1.45 * n + 0.45), dpi=80)
    grid = fig.add_gridspec(n, 2, width_ratios=(2.3, 1.0), left=0.1, right=0.98, bottom=0.3 / (1.45 * n + 0.45),
                            top=1.0 - 0.3 / (1.45 * n + 0.45), hspace=0.35, wspace=0.08)
    time_text = fig.text(0.5, 0.995, "", ha="center", va="top", fontsize=9, animated=True)
    moving = [time_text]
    updates = []
    for i, (label, row) in enumerate(rows.items()):
        log, color = logs[label], f"C{i}"
        ax, close = fig.add_subplot(grid[i, 0]), fig.add_subplot(grid[i, 1])
        tr = row["track"]
        h_mid = 0.5 * (tr[:, 1].min() + tr[:, 1].max())
        ax.set(xlim=(x_lo - pad, x_hi + pad), ylim=(h_mid - h_half, h_mid + h_half), aspect="equal")
        ax.plot(tr[:, 0], tr[:, 1], color="0.8", lw=1.0)
        for name, t_knot in zip("ABCD", (times.t_a, times.t_b, times.t_c, times.t_d), strict=True):
            p = project(np.array([np.interp(t_knot, log.time_s, log.pos_w[env_index, :, j]) for j in range(3)]))
            ax.plot(*p, "k|", ms=8)
            ax.annotate(name, p, xytext=(0, 6), textcoords="offset points", ha="center", fontsize=7)
        ax.set_title(label, fontsize=8, loc="left")
        ax.set_ylabel("altitude [m]", fontsize=7)
        close.set(xlim=(-CLOSE_UP_M, CLOSE_UP_M), ylim=(-0.75 * CLOSE_UP_M, 0.75 * CLOSE_UP_M), aspect="equal",
                  xticks=[], yticks=[])
        close.set_title("close-up, true scale", fontsize=6)
        for a in (ax, close):
            a.tick_params(labelsize=6)
        art = {
            "trace": ax.plot([], [], color=color, lw=1.4)[0],
            "arms_track": ax.add_collection(LineCollection([], colors="k", linewidths=(0.8,) * 4 + (1.6,))),
            "info": ax.text(0.99, 0.05, "", transform=ax.transAxes, ha="right", fontsize=7),
            "ref": close.plot([], [], color="0.5", ls="--", lw=0.8)[0],
            "far": close.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.3, ec=color, lw=0.5)),
            "arms": close.add_collection(LineCollection([], colors="k", linewidths=(1.0,) * 4 + (2.5,))),
            "near": close.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.6, ec=color, lw=0.6)),
            "area": close.text(0.5, 0.03, "", transform=close.transAxes, ha="center", fontsize=6),
        }
        for a in art.values():
            a.set_animated(True)
        moving += list(art.values())
        updates.append((art, row))
    fig.text(0.1, 0.005, f"x [m]; drone on the track drawn x{scale:.0f}", fontsize=7, va="bottom")

    fig.canvas.draw()  # the static part once, then blit the moving artists onto it
    background = fig.canvas.copy_from_bbox(fig.bbox)
    frames = []
    for f, t in enumerate(frame_t):
        fig.canvas.restore_region(background)
        time_text.set_text(f"t = {t:.2f} s")
        for art, row in updates:
            k = row["k"][f]
            art["trace"].set_data(row["track"][: k + 1, 0], row["track"][: k + 1, 1])
            art["arms_track"].set_segments(list(row["arms_track"][f]))
            art["info"].set_text(f"v_x {row['speed'][f]:5.2f} m/s")
            art["ref"].set_data(row["ref"][f, :, 0], row["ref"][f, :, 1])
            art["far"].set_xy(row["left"][f])  # the left wing is the far one (y < 0, away from the viewer)
            art["arms"].set_segments(list(row["arms"][f]))
            art["near"].set_xy(row["right"][f])
            art["area"].set_text(f"wing {row['opening'][f]:.2f}, {row['area_cm2'][f]:.0f} cm$^2$")
        for a in moving:
            a.axes.draw_artist(a) if a.axes is not None else fig.draw_artist(a)
        frames.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()))
    plt.close(fig)
    with atomic_path(path) as tmp:
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0)
    return Path(path)
