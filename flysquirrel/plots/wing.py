"""The wing mechanism drawn (`flysquirrel wing`): the documentation of our wing geometry, which the paper
does not give (SPEC §3).

A top view of the quadrotor (arms, motor discs, body, envelope) with both wings' linkage and membrane per
opening, the 12 points numbered on the folded panel, and area / centroid against the opening with the
decagon -> octagon switch marked.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from flysquirrel.config import WingGeometry
from flysquirrel.io import atomic_path
from flysquirrel.sim.wing import (
    fourbar_pins,
    membrane_polygon,
    polygon_area_centroid,
    servo_angle_rad,
    wing_area_centroid,
    wing_points,
)

PROP_RADIUS_M = 0.0508  # 4 in propellers (SPEC §2), drawing only


BODY_HALF_M = (0.085, 0.035)  # half length, half width of the body plate (battery + FC), drawing only


def wing_rows(geom: WingGeometry, openings: int) -> list[dict]:
    """Area, centroid and polygon of both wings at `openings` evenly spaced openings in [0, 1]."""
    a = torch.linspace(0.0, 1.0, openings, dtype=torch.float64)
    area, centroid, vertices = wing_area_centroid(geom, a)
    servo = servo_angle_rad(geom, a)
    return [
        {
            "opening": float(a[i]),
            "servo_deg": math.degrees(float(servo[i])),
            "area_m2": 2.0 * float(area[i]),
            "area_each_wing_m2": float(area[i]),
            "centroid_x_m": float(centroid[i, 0]),
            "centroid_y_m": 0.0,  # the right wing mirrors the left
            "centroid_z_m": geom.membrane_z_m,
            "vertices": int(vertices[i]),
        }
        for i in range(openings)
    ]


def _draw_panel(ax, geom: WingGeometry, opening: float, *, numbered: bool, zoom: bool = False) -> None:
    """Top view at one opening: horizontal = y_b (right), vertical = x_b (forward)."""
    env_l, env_w = geom.envelope_m
    ax.add_patch(_rect(-env_w / 2, -env_l / 2, env_w, env_l, ls="--", ec="0.5", fc="none", lw=0.8))
    hl, hw = BODY_HALF_M
    ax.add_patch(_rect(-hw, -hl, 2 * hw, 2 * hl, ec="k", fc="0.85", zorder=1))
    for mx, my in (geom.front_motor_m, geom.rear_motor_m):
        for sy in (-1.0, 1.0):
            ax.plot([0.0, sy * my], [0.0, mx], color="k", lw=3.0, solid_capstyle="round", zorder=2)
            ax.add_patch(_circle((sy * my, mx), PROP_RADIUS_M, ec="0.4", fc="0.93", lw=0.8, zorder=0))
            ax.add_patch(_circle((sy * my, mx), 0.012, ec="k", fc="0.3", zorder=3))
    a = torch.tensor([opening], dtype=torch.float64)
    pts_t = wing_points(geom, a)[0]  # (12, 2) left wing, body x, y
    pts = pts_t.numpy()
    poly = membrane_polygon(pts_t).numpy()
    crank_pin, rocker_pin = (p[0].numpy() for p in fourbar_pins(geom, a))
    chains = (
        ("C2", np.stack((pts[10], crank_pin, rocker_pin, pts[11]))),  # 4-bar: crank r2, coupler r3, rocker r4
        ("C3", pts[[10, 2, 3, 4]]),  # horn arm 2, front rod, front finger
        ("C1", pts[[11, 7, 6, 5]]),  # rocker output arm, rear rod, rear finger
    )
    for sy in (1.0,) if zoom else (1.0, -1.0):  # left wing, then its mirror (right wing: y -> -y)
        ax.fill(sy * poly[:, 1], poly[:, 0], color="C0", alpha=0.35, lw=0, zorder=4)
        ring = np.vstack((poly, poly[:1]))
        ax.plot(sy * ring[:, 1], ring[:, 0], color="C0", lw=1.0, zorder=5)
        for color, chain in chains:
            ax.plot(sy * chain[:, 1], chain[:, 0], color=color, lw=1.6, marker="o", ms=2.5, zorder=6)
    if numbered:
        for k, (xy, at) in enumerate(zip(_label_positions(pts, poly.mean(axis=0)), pts, strict=True)):
            ax.annotate(
                f"{{{k + 1}}}",
                (at[1], at[0]),
                xytext=(xy[1], xy[0]),
                fontsize=8,
                ha="center",
                va="center",
                zorder=8,
                arrowprops={"arrowstyle": "-", "lw": 0.4, "color": "0.4"},
                bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8},
            )
    servo = math.degrees(float(servo_angle_rad(geom, opening)))
    ax.set_aspect("equal")
    if zoom:
        ax.set_title(f"left wing, points {{1}}..{{12}} (a = {opening:.2f}, {len(poly)}-gon)", fontsize=9)
        ax.set_xlim(-0.2, 0.005)
        ax.set_ylim(-0.125, 0.125)
        ax.set_xticks([-0.15, -0.1, -0.05, 0.0])
        ax.set_yticks([-0.1, 0.0, 0.1])
    else:
        area = 2.0 * _area(poly)
        ax.set_title(f"a = {opening:.2f}, servo {servo:.0f}°: {area * 1e4:.0f} cm², {len(poly)}-gon", fontsize=9)
        ax.set_xlim(-0.25, 0.25)
        ax.set_ylim(-0.215, 0.215)
        ax.set_xticks([-0.2, 0.0, 0.2])
        ax.set_yticks([-0.15, 0.0, 0.15])
    ax.tick_params(labelsize=7)
    ax.set_xlabel("y_b [m] (right)", fontsize=7)
    ax.set_ylabel("x_b [m] (forward)", fontsize=7)


def _label_positions(pts, mid, *, radius_m: float = 0.016, gap_m: float = 0.019):
    """Label spots for the numbered points: pushed out from the membrane's middle, then apart from each other."""
    d = pts - mid
    spots = pts + radius_m * d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    for _ in range(200):  # simple pairwise repulsion until no two labels overlap
        diff = spots[:, None] - spots[None]  # (12, 12, 2)
        dist = np.linalg.norm(diff, axis=-1) + np.eye(len(spots))
        push = np.clip(gap_m - dist, 0.0, None)[..., None] * diff / dist[..., None]
        if not push.any():
            break
        spots = spots + 0.5 * push.sum(axis=1)
    return spots


def _area(poly) -> float:
    return float(polygon_area_centroid(torch.as_tensor(poly))[0])


def _rect(x, y, w, h, **kw):
    return Rectangle((x, y), w, h, **kw)


def _circle(xy, r, **kw):
    return Circle(xy, r, **kw)


def _draw_curves(ax, geom: WingGeometry, rows: list[dict], switch: float | None) -> None:
    a = torch.linspace(0.0, 1.0, 201, dtype=torch.float64)
    area, centroid, _ = wing_area_centroid(geom, a)
    ax.plot(a, 2e4 * area, "C0", label="area, both wings [cm²]")
    ax.plot([r["opening"] for r in rows], [r["area_m2"] * 1e4 for r in rows], "o", color="C0", ms=4)
    ax.set_xlabel("opening a (0 folded, 1 open)", fontsize=8)
    ax.set_ylabel("membrane area, both wings [cm²]", color="C0", fontsize=8)
    twin = ax.twinx()
    twin.plot(a, 1e3 * centroid[:, 0], "C3", label="centroid x_b [mm]")
    twin.set_ylabel("membrane centroid x_b [mm]", color="C3", fontsize=8)
    shift = 1e3 * float(centroid[-1, 0] - centroid[0, 0])
    top = ax.get_xaxis_transform()  # x in data, y in axes fraction
    if switch is not None:
        ax.axvline(switch, color="k", ls="--", lw=0.8)
        ax.text(
            switch - 0.02,
            0.5,
            f"switch a = {switch:.3f}: {{1}}, {{3}}, {{4}} collinear",
            transform=top,
            rotation=90,
            fontsize=7,
            ha="right",
            va="center",
            bbox={"fc": "white", "ec": "none", "alpha": 0.8, "pad": 1.0},
        )
        ax.text(switch / 2, 0.97, "decagon", transform=top, ha="center", fontsize=8, va="top")
        ax.text((1 + switch) / 2, 0.97, "octagon", transform=top, ha="center", fontsize=8, va="top")
    ax.set_title(f"area and centroid (centroid shift {shift:+.1f} mm)", fontsize=9)
    ax.tick_params(labelsize=7)
    twin.tick_params(labelsize=7)
    ax.grid(alpha=0.3)


def plot_wing(geom: WingGeometry, rows: list[dict], switch: float | None, path: Path) -> Path:
    """The wing figure (PNG, atomically): the numbered folded wing, one top view per row's opening, and area
    and centroid against the opening; returns `path`."""
    num = len(rows) + 2  # zoomed numbered wing, one panel per opening, curves
    ncols = min(4, num)
    nrows = math.ceil(num / ncols)
    fig = Figure(figsize=(4.3 * ncols, 4.1 * nrows), constrained_layout=True)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    flat = axes.flatten()
    _draw_panel(flat[0], geom, 0.0, numbered=True, zoom=True)
    for i, r in enumerate(rows):
        _draw_panel(flat[i + 1], geom, r["opening"], numbered=False)
    _draw_curves(flat[len(rows) + 1], geom, rows, switch)
    for ax in flat[num:]:
        ax.set_visible(False)
    fig.suptitle(
        "flysquirrel wing mechanism (top view): servo -> 4-bar (green) -> sliders on the arms "
        "(red front, orange rear), membrane (blue)",
        fontsize=9,
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)

