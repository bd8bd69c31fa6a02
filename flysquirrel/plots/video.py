"""Side-view MP4 of flights (H.264, yuv420p: every player opens it), real time, one row per flight.

The GIF of `animation.py` is sized for a report page (448 px wide, 120 frames at most); this is the
video for a talk or a web page: 1280 x 720 at 60 frames per second, the 240 Hz log sampled at the
frame times so that it plays in real time. It draws the same drone as the GIF (its helpers: the
oblique side view, the logged attitude, the membrane polygons of `sim/wing.py` at the logged opening)
and adds what one reads off a video: the time, the reference phase, and per flight its forward speed,
pitch against the reference, the wing opening as a bar (with the commanded opening as a tick) and
whether a motor command was clipped.

Layout, per row: the track (the drone magnified, the trail so far), a close-up at true scale, the
read-outs; a phase strip at the bottom (1 to A, 2 to B, 3 to C, 4 to D, rest) with a cursor.

Speed: one figure, the static part drawn once, the moving artists updated in place and blitted onto
it, each RGB frame piped to ffmpeg (imageio-ffmpeg) as it is drawn: ~60 ms a frame on one core.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flysquirrel.config import WingGeometry
from flysquirrel.errors import DataError, UserError
from flysquirrel.io import atomic_path
from flysquirrel.plots.sideview import CLOSE_UP_M, project, row_data
from flysquirrel.rollout import FlightLog
from flysquirrel.sim.trajectory import ReferenceTimes

HEIGHT_IN = 7.2
"""Figure height in inches; the dpi is size[1] / HEIGHT_IN, so fonts scale with the frame height."""
PHASES = ("1 · accelerate to A", "2 · to B (end of acceleration)", "3 · brake to C", "4 · to D (stop)",
          "rest (after D)")
"""Reference phases (sim/trajectory.py): knots A = peak acceleration, B, C = peak deceleration, D = T."""
PHASE_COLORS = ("#c6dbef", "#6baed6", "#fcbba1", "#fb6a4a", "#e0e0e0")
DRONE_FRACTION = 0.12
"""Drawn body length on the track as a fraction of its x span (the GIF's 0.08 is for a 448 px frame)."""


def phase_index(t_s: np.ndarray | float, times: ReferenceTimes) -> np.ndarray:
    """Phase 0..4 (PHASES) at t: 0 before A, 1 before B, 2 before C, 3 before D, 4 after; a knot starts
    the next phase (as `force_reference`'s bucketize)."""
    knots = np.array([times.t_a, times.t_b, times.t_c, times.t_d])
    return np.searchsorted(knots, np.asarray(t_s, dtype=np.float64), side="right")


def frame_times(logs: dict[str, FlightLog], fps: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Frame times f / fps, s, up to the longest log's end, and each log's state index at them (the
    state at or before the frame time; a shorter log holds its last state)."""
    t_end = max(float(log.time_s[-1]) for log in logs.values())
    frame_t = np.arange(math.floor(t_end * fps + 1e-9) + 1) / fps
    idx = {k: np.clip(np.searchsorted(log.time_s, frame_t + 1e-9, side="right") - 1, 0, len(log.time_s) - 1)
           for k, log in logs.items()}
    return frame_t, idx


def _check(logs: dict[str, FlightLog], fps: int, size: tuple[int, int], env_index: int) -> None:
    if not logs:
        raise DataError("flight video: no flight logs given; pass at least one label")
    if fps < 1:
        raise DataError(f"flight video: fps must be >= 1, got {fps}")
    w, h = size
    if w < 320 or h < 180 or w % 2 or h % 2:
        raise DataError(f"flight video: size {w}x{h} must be even and at least 320x180 (yuv420p halves it)")
    for label, log in logs.items():
        if not 0 <= env_index < log.pos_w.shape[0]:
            raise DataError(f"flight log {label!r} has {log.pos_w.shape[0]} env(s); env_index {env_index} "
                            "is out of range")


def render_flight_mp4(
    logs: dict[str, FlightLog],
    times: ReferenceTimes,
    path: Path,
    *,
    geometry: WingGeometry = WingGeometry(),
    fps: int = 60,
    size: tuple[int, int] = (1280, 720),
    env_index: int = 0,
) -> Path:
    """Write the MP4 (atomically) to `path` and return it. logs[label] = FlightLog of the reference whose
    knots are `times`; env `env_index` of each is drawn, one row per label; `size` = (width, height) px."""
    try:
        import imageio_ffmpeg
    except ImportError as err:
        raise UserError("imageio-ffmpeg is not installed; pip install imageio-ffmpeg") from err
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    _check(logs, fps, size, env_index)
    frame_t, idx = frame_times(logs, fps)
    phase = phase_index(frame_t, times)  # (F,)
    width, height = size
    fig = plt.figure(figsize=(width * HEIGHT_IN / height, HEIGHT_IN), dpi=height / HEIGHT_IN)
    try:
        moving, update, caption = _layout(fig, logs, times, idx, frame_t, geometry, env_index)
        # the static part is drawn once per phase (its caption changes 4 times in a flight), then the
        # moving artists are blitted onto it: text is what costs (glyphs), so only numbers move
        backgrounds = {}
        for p in np.unique(phase):
            caption.set_text(f"phase {PHASES[p]}")
            fig.canvas.draw()
            backgrounds[p] = fig.canvas.copy_from_bbox(fig.bbox)
        if fig.canvas.get_width_height() != (width, height):
            raise DataError(f"flight video: the figure is {fig.canvas.get_width_height()} px, not {size}")
        with atomic_path(path) as tmp:
            # the temp name ends in .tmp: the container is named (-f mp4), not guessed from the extension;
            # RGBA goes in as it is (no copy here), ffmpeg converts it to yuv420p in its own process
            writer = imageio_ffmpeg.write_frames(
                str(tmp), size, fps=fps, codec="libx264", pix_fmt_in="rgba", pix_fmt_out="yuv420p",
                quality=None, macro_block_size=2, ffmpeg_log_level="error",
                output_params=["-crf", "20", "-preset", "fast", "-movflags", "+faststart", "-f", "mp4"])
            writer.send(None)  # start ffmpeg
            try:
                for f in range(len(frame_t)):
                    fig.canvas.restore_region(backgrounds[phase[f]])
                    update(f)
                    for a in moving:
                        fig.draw_artist(a)
                    writer.send(fig.canvas.buffer_rgba())
            finally:
                writer.close()
    finally:
        plt.close(fig)
    return Path(path)


def _layout(fig, logs, times, idx, frame_t, geometry, env_index):
    """Build the static axes and the moving artists of every row.

    Returns (moving artists, update(frame) -> None, the phase caption: a static text set per phase)."""
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Polygon, Rectangle

    n = len(logs)
    tracks = np.concatenate([project(log.pos_w[env_index]) for log in logs.values()])
    x_lo, x_hi = tracks[:, 0].min(), tracks[:, 0].max()
    x_span = max(x_hi - x_lo, 1.0)
    scale = max(1.0, DRONE_FRACTION * x_span / geometry.envelope_m[0])
    pad = 0.6 * scale * geometry.envelope_m[0]  # room for the magnified drone around the track
    rows = {label: row_data(log, idx[label], env_index, geometry, scale) for label, log in logs.items()}

    fs_big, fs, fs_small = 20, 15, 12  # points; at 100 dpi (720 px high) 28, 21, 17 px
    mono = {"family": "monospace", "animated": True}
    grid = fig.add_gridspec(n + 1, 3, width_ratios=(3.3, 1.0, 1.15), height_ratios=(*(1.0,) * n, 0.16),
                            left=0.055, right=0.985, bottom=0.085, top=0.9, hspace=0.3, wspace=0.06)
    fig.text(0.015, 0.975, "t =      s", ha="left", va="top", fontsize=fs_big, family="monospace", weight="bold")
    time_text = fig.text(0.015, 0.975, "", ha="left", va="top", fontsize=fs_big, weight="bold", **mono)
    caption = fig.text(0.3, 0.975, "", ha="left", va="top", fontsize=fs_big)
    fig.text(0.985, 0.975, f"T = {times.t_d:.1f} s reference", ha="right", va="top", fontsize=fs_small, color="0.35")
    moving = [time_text]
    rows_art = []
    for i, (label, row) in enumerate(rows.items()):
        log, color = logs[label], f"C{i}"
        ax, close, hud = (fig.add_subplot(grid[i, j]) for j in range(3))
        tr = row["track"]
        _equal_limits(ax, (x_lo - pad, x_hi + pad), (tr[:, 1].min() - pad, tr[:, 1].max() + pad))
        ax.plot(tr[:, 0], tr[:, 1], color="0.85", lw=1.5)
        for name, t_knot in zip("ABCD", (times.t_a, times.t_b, times.t_c, times.t_d), strict=True):
            p = project(np.array([np.interp(t_knot, log.time_s, log.pos_w[env_index, :, j]) for j in range(3)]))
            ax.plot(*p, "k|", ms=14, mew=1.5)
            ax.annotate(name, p, xytext=(0, 9), textcoords="offset points", ha="center", fontsize=fs_small)
        ax.set_title(label, fontsize=fs, loc="left", color=color, weight="bold")
        ax.set_ylabel("altitude [m]", fontsize=fs_small)
        ax.tick_params(labelsize=fs_small - 1)
        ax.text(0.995, 0.03, f"x [m]; drone drawn x{scale:.0f}", transform=ax.transAxes, ha="right",
                fontsize=fs_small - 1, color="0.4")
        _equal_limits(close, (-CLOSE_UP_M, CLOSE_UP_M), (-0.6 * CLOSE_UP_M, 0.6 * CLOSE_UP_M))
        close.set(xticks=[], yticks=[])
        close.set_title("true scale, -- pitch ref", fontsize=fs_small, color="0.35")
        _hud_static(hud, fs, fs_small)
        art = {
            "trace": ax.plot([], [], color=color, lw=2.2)[0],
            "far_track": ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.35, lw=0)),
            "arms_track": ax.add_collection(LineCollection([], colors="k", linewidths=(1.0,) * 4 + (2.0,))),
            "near_track": ax.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.65, lw=0)),
            "ref": close.plot([], [], color="0.45", ls="--", lw=1.2)[0],
            "far": close.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.3, ec=color, lw=0.8)),
            "arms": close.add_collection(LineCollection([], colors="k", linewidths=(1.5,) * 4 + (3.5,))),
            "near": close.add_patch(Polygon(np.zeros((3, 2)), closed=True, fc=color, alpha=0.6, ec=color, lw=1.0)),
            "bar": hud.add_patch(Rectangle((0.0, 0.12), 0.0, 0.14, fc=color, ec="none")),
            "cmd": hud.plot([], [], color="k", lw=3.0)[0],
            "sat": hud.text(0.42, 0.5, "", fontsize=fs_small, va="top", weight="bold", **mono),
        }
        for key, y, size in (("speed", 0.98, fs), ("pitch", 0.8, fs), ("pitch_ref", 0.66, fs), ("wing", 0.3, fs)):
            art[key] = hud.text(0.72, y, "", fontsize=size, ha="right", va="top" if key != "wing" else "bottom",
                                **mono)
        art["cmd_value"] = hud.text(0.4, 0.08, "", fontsize=fs_small, ha="right", va="top", color="0.35", **mono)
        art["area"] = hud.text(0.86, 0.08, "", fontsize=fs_small, ha="right", va="top", color="0.35", **mono)
        for a in art.values():
            a.set_animated(True)
        moving += list(art.values())
        k_cmd = np.minimum(row["k"], log.wing_cmd.shape[1] - 1)  # per-step entries: K, states K + 1
        rows_art.append((art, row, {
            "pos": project(log.pos_w[env_index, row["k"]]),  # (F, 2) drone on the track
            "pitch_deg": np.degrees(log.pitch[env_index, row["k"]]),
            "pitch_ref_deg": np.degrees(log.pitch_ref[env_index, row["k"]]),
            "wing_cmd": log.wing_cmd[env_index, k_cmd],
            "saturated": log.saturated[env_index, k_cmd],
        }))

    phases = _phase_strip(fig.add_subplot(grid[n, :]), times, float(frame_t[-1]), fs_small)
    cursor = phases.axvline(0.0, color="k", lw=3.0, animated=True)
    moving.append(cursor)

    def update(f: int) -> None:
        t = frame_t[f]
        time_text.set_text(f"    {t:4.2f}")  # under the static "t =      s"
        cursor.set_xdata([t, t])
        for art, row, extra in rows_art:
            k, pos = row["k"][f], extra["pos"][f]
            art["trace"].set_data(row["track"][: k + 1, 0], row["track"][: k + 1, 1])
            art["far_track"].set_xy(pos + scale * row["left"][f])  # the left wing is the far one (y < 0)
            art["arms_track"].set_segments(list(pos + scale * row["arms"][f]))
            art["near_track"].set_xy(pos + scale * row["right"][f])
            art["ref"].set_data(row["ref"][f, :, 0], row["ref"][f, :, 1])
            art["far"].set_xy(row["left"][f])
            art["arms"].set_segments(list(row["arms"][f]))
            art["near"].set_xy(row["right"][f])
            art["speed"].set_text(f"{row['speed'][f]:5.2f}")
            art["pitch"].set_text(_signed(extra["pitch_deg"][f]))
            art["pitch_ref"].set_text(_signed(extra["pitch_ref_deg"][f]))
            sat = bool(extra["saturated"][f])
            art["sat"].set_text("SATURATED" if sat else "ok")
            art["sat"].set_color("#c0392b" if sat else "0.45")
            c = float(extra["wing_cmd"][f])
            art["bar"].set_width(float(np.clip(row["opening"][f], 0.0, 1.0)))
            art["cmd"].set_data([c, c], [0.08, 0.3])
            art["wing"].set_text(f"{row['opening'][f]:.2f}")
            art["cmd_value"].set_text(f"{c:.2f}")
            art["area"].set_text(f"{row['area_cm2'][f]:3.0f}")

    return moving, update, caption


def _signed(deg: float) -> str:
    """'+63.7' or '-0.5'; a value that rounds to zero is '+0.0', not '-0.0'."""
    return f"{round(float(deg), 1) + 0.0:+5.1f}"


def _hud_static(hud, fs: float, fs_small: float) -> None:
    """The read-outs' labels and units (drawn once); the numbers are right-aligned at x = 0.72."""
    from matplotlib.patches import Rectangle

    hud.set(xlim=(0, 1), ylim=(0, 1))
    hud.axis("off")
    for text, unit, y, size in (("v_x", "m/s", 0.98, fs), ("pitch", "°", 0.8, fs), ("  ref", "°", 0.66, fs)):
        hud.text(0.0, y, text, fontsize=size, va="top", family="monospace")
        hud.text(0.75, y, unit, fontsize=size, va="top", family="monospace")
    hud.text(0.0, 0.5, "thrust", fontsize=fs_small, va="top", family="monospace", color="0.35")
    hud.text(0.0, 0.3, "wing", fontsize=fs, va="bottom", family="monospace")
    hud.text(0.75, 0.3, "open", fontsize=fs_small, va="bottom", color="0.35")
    hud.add_patch(Rectangle((0.0, 0.12), 1.0, 0.14, fc="0.92", ec="0.5", lw=1.0))
    hud.text(0.0, 0.08, "cmd", fontsize=fs_small, va="top", color="0.35")
    hud.text(0.43, 0.08, "area", fontsize=fs_small, va="top", color="0.35")
    hud.text(0.88, 0.08, "cm²", fontsize=fs_small, va="top", color="0.35")


def _equal_limits(ax, x_lim: tuple[float, float], y_lim: tuple[float, float]) -> None:
    """Set limits that hold x_lim and y_lim (centred) at equal scale in the axes' box: one metre is as
    long in x as in altitude, and the box keeps its place in the layout."""
    box = ax.get_position()  # figure fraction
    fig_w, fig_h = ax.figure.get_size_inches()
    box_ratio = (box.height * fig_h) / (box.width * fig_w)  # height / width, inches
    (x0, x1), (y0, y1) = x_lim, y_lim
    half_x = 0.5 * max(x1 - x0, (y1 - y0) / box_ratio)
    half_y = half_x * box_ratio
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    ax.set(xlim=(xm - half_x, xm + half_x), ylim=(ym - half_y, ym + half_y))


def _phase_strip(ax, times: ReferenceTimes, t_end: float, fontsize: float):
    """The static phase strip: one coloured span per phase, the knots A-D labelled, time axis in s."""
    edges = (0.0, times.t_a, times.t_b, times.t_c, times.t_d, max(t_end, times.t_d))
    for i in range(5):
        if edges[i + 1] > edges[i]:
            ax.axvspan(edges[i], edges[i + 1], color=PHASE_COLORS[i], lw=0)
            ax.text(0.5 * (edges[i] + edges[i + 1]), 0.5, str(i + 1) if i < 4 else "rest", ha="center",
                    va="center", fontsize=fontsize)
    for name, t_knot in zip("ABCD", edges[1:5], strict=True):
        ax.axvline(t_knot, color="0.3", lw=1.0)
        ax.text(t_knot, 1.08, name, ha="center", va="bottom", fontsize=fontsize, transform=ax.get_xaxis_transform())
    ax.set(xlim=(0.0, max(t_end, times.t_d)), ylim=(0, 1), yticks=[])
    ax.tick_params(labelsize=fontsize - 1)
    ax.set_xlabel("time [s]", fontsize=fontsize, labelpad=1)
    return ax
