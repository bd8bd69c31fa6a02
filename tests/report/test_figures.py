"""The figures the report embeds, drawn by the plot functions from hand-made flight logs.

The flight logs are tiny hand-made numpy series (no simulation): a drone that speeds up at 2 m/s^2 for
1 s and slows down at 1 m/s^2 for 1 s, so every stopping metric can be worked out by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from PIL import Image

from flysquirrel.config import WingGeometry
from flysquirrel.errors import DataError
from flysquirrel.plots.actions import plot_wing_actions
from flysquirrel.plots.animation import render_flight_gif
from flysquirrel.plots.curves import metric_keys, plot_learning_curves
from flysquirrel.plots.decel import plot_deceleration, stopping_metrics
from flysquirrel.plots.sideview import left_membrane_b, row_data
from flysquirrel.rollout import FlightLog
from flysquirrel.sim.trajectory import ReferenceTimes
from flysquirrel.sim.wing import wing_area_centroid

DT_S = 0.05
T_B = 1.0
TIMES = ReferenceTimes(t_a=0.2, t_b=T_B, t_c=1.2, t_d=2.0, t_end=2.0)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def fake_log(*, n_envs: int = 2, decel_m_s2: float = 1.0, open_after_b: bool = False) -> FlightLog:
    """v_x = 2 t up to t_B = 1 s, then 2 - decel (t - 1), to t = 2 s (41 states); pitch -0.5 rad before B,
    +0.8 rad after; the wing opening 0 before B and 1 after it (open_after_b) or 0 throughout."""
    t = np.arange(41) * DT_S  # (K + 1,) = 0 .. 2 s
    after = np.clip(t - T_B, 0.0, None)
    v = np.where(t <= T_B, 2.0 * t, 2.0 - decel_m_s2 * after)
    x = np.where(t <= T_B, t * t, 1.0 + 2.0 * after - 0.5 * decel_m_s2 * after * after)  # exact integral of v
    pitch = np.where(t <= T_B, -0.5, 0.8)
    quat = np.stack((np.cos(pitch / 2), 0 * t, np.sin(pitch / 2), 0 * t), axis=-1)  # about body y: + = nose up
    zeros = np.zeros_like(t)
    pos = np.stack((x, zeros, -1.0 + 0.1 * t), axis=-1)  # altitude 1 m, sinking 0.1 m/s
    vel = np.stack((v, zeros, 0.1 + zeros), axis=-1)
    opening = (t > T_B).astype(float) if open_after_b else zeros

    def envs(a: np.ndarray) -> np.ndarray:
        return np.repeat(a[None], n_envs, axis=0)

    return FlightLog(time_s=t, pos_w=envs(pos), vel_w=envs(vel), quat_wb=envs(quat), pitch=envs(pitch),
                     pitch_ref=envs(pitch), thrust_n=envs(np.full((41, 4), 2.0)), opening=envs(opening),
                     wing_cmd=envs(opening[:-1]), saturated=envs(np.zeros(40, dtype=bool)))


@pytest.fixture(scope="module")
def figures_dir(tmp_path_factory):
    """A folder of the four figures, drawn by the plot functions."""
    out = tmp_path_factory.mktemp("run")
    fig = out / "figures"
    residual, nominal = fake_log(decel_m_s2=1.5, open_after_b=True), fake_log()
    t = residual.time_s[:-1]
    plot_wing_actions({"residual RL": {"2.0": (t, residual.wing_cmd[0]), "2.3": (t, 0 * t)},
                       "naive RL": {"2.0": (t, 0.5 + 0 * t)}}, {"2.0": T_B, "2.3": 1.15}, fig / "fig7.png")
    plot_deceleration({"residual": residual, "nominal (folded)": nominal}, T_B, fig / "fig8.png")
    plot_learning_curves({"residual-2.0": {"iteration": [0, 1, 2], "reward": [1.0, 2.0, 2.5], "v_B": [6, 6.1, 6.2]},
                          "naive-2.0": {"reward": [0.5, 0.7, 0.9]}}, fig / "curves.png")
    render_flight_gif({"residual": residual, "nominal": nominal}, TIMES, fig / "flight.gif", stride=10)
    return out


def test_plots_write_png_files(figures_dir):
    for name in ("fig7.png", "fig8.png", "curves.png"):
        data = (figures_dir / "figures" / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5_000
    assert not list((figures_dir / "figures").glob(".*"))  # no temp files left behind by the atomic writes


def test_gif_has_one_frame_per_stride(figures_dir):
    with Image.open(figures_dir / "figures" / "flight.gif") as im:
        # 41 states, stride 10: states 0, 10, 20, 30, 40 -> 5 frames (the last state is included)
        assert im.format == "GIF" and im.n_frames == 5
        assert im.size[0] == round(5.6 * 80)  # 5.6 in at 80 dpi
        im.seek(0)
        first = np.asarray(im.convert("RGB"))
        im.seek(4)
        assert not np.array_equal(first, np.asarray(im.convert("RGB")))  # the drone moved


def test_membrane_in_the_animation_is_the_simulators():
    """The drawn polygon (octagon padded to 10 points) has the area wing.py computes: 173 -> 661 cm^2."""
    geom = WingGeometry()
    opening = np.array([0.0, 0.5, 0.9, 1.0])  # 0.9 and 1.0 are octagons (switch at 0.81)
    poly = left_membrane_b(geom, opening)[..., :2]  # (4, 10, 2)
    x, y = poly[..., 0], poly[..., 1]
    drawn = 0.5 * np.abs((x * np.roll(y, -1, -1) - np.roll(x, -1, -1) * y).sum(-1))  # shoelace
    area, _, _ = wing_area_centroid(geom, torch.as_tensor(opening, dtype=torch.float64))
    np.testing.assert_allclose(drawn, area.numpy(), rtol=1e-12)
    assert 2 * drawn[-1] > 3 * 2 * drawn[0]  # open is visibly bigger than folded (661 vs 173 cm^2, both wings)


def test_drawn_drone_follows_the_logged_pitch():
    """Side view: nose up (+0.8 rad after B) puts the fuselage's front end above its rear end, nose down below.
    Fuselage from x_b = -0.145 to +0.145 m: height difference 0.29 sin(pitch) m (y = 0, no oblique offset)."""
    log = fake_log()
    row = row_data(log, np.array([0, 40]), 0, WingGeometry(), 1.0)
    (rear0, front0), (rear1, front1) = row["arms"][0, 4], row["arms"][1, 4]  # the fuselage segment
    assert front0[1] - rear0[1] == pytest.approx(0.29 * np.sin(-0.5))  # t = 0: pitch -0.5 rad
    assert front1[1] - rear1[1] == pytest.approx(0.29 * np.sin(0.8))  # t = 2 s: pitch +0.8 rad
    assert row["area_cm2"][0] == pytest.approx(row["area_cm2"][1])  # folded throughout


def test_stopping_metrics_by_hand():
    m = stopping_metrics(fake_log(decel_m_s2=1.5), T_B, env_index=1)
    # v_B = 2 * 1 = 2 m/s; v_E = 2 - 1.5 * 1 = 0.5 m/s; distance after B = 2 * 1 - 1.5 / 2 = 1.25 m
    assert m["v_B"] == pytest.approx(2.0)
    assert m["v_E"] == pytest.approx(0.5)
    assert m["decreased_velocity"] == pytest.approx(1.5)
    assert m["distance_after_b_m"] == pytest.approx(1.25)
    with pytest.raises(DataError, match="env_index 2"):
        stopping_metrics(fake_log(), T_B, env_index=2)


def test_plot_inputs_are_checked(tmp_path):
    t = np.linspace(0, 1, 5)
    with pytest.raises(DataError, match=r"no t_B for duration\(s\) \['2.3'\]"):
        plot_wing_actions({"x": {"2.3": (t, t)}}, {"2.0": 1.0}, tmp_path / "a.png")
    with pytest.raises(DataError, match="one value per iteration"):
        plot_learning_curves({"r": {"iteration": [0, 1], "reward": [1.0]}}, tmp_path / "c.png")
    assert metric_keys({"a": {"iteration": [0], "v_B": [1], "x": [2]}, "b": {"reward": [0]}}) == ["reward", "v_B", "x"]
    assert not list(tmp_path.iterdir())  # nothing written


