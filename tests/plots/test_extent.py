"""The report's figures at their full extent: nothing drawn reaches the image's edge (a title or legend wider
than the figure used to be cut off there), and the learning curves of runs where no episode finished."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image

from flysquirrel.plots.actions import plot_wing_actions
from flysquirrel.plots.curves import plot_learning_curves, with_reward_per_step

C0 = np.array([31, 119, 180])  # matplotlib's first colour, the first run's line


def _edges_are_white(path) -> bool:
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    edges = np.concatenate((img[0], img[-1], img[:, 0], img[:, -1]))  # the outermost rows and columns
    return bool((edges >= 250).all())


def test_a_one_panel_wing_action_figure_keeps_its_title_and_legend(tmp_path):
    # fig7-servo's shape: one duration, five labels, the default title (wider than one 3.8-inch panel)
    t = np.linspace(0.0, 2.0, 50)
    curves = {name: {"2.3": (t, 0 * t + i / 5)} for i, name in
              enumerate(("residual RL", "naive RL", "pilots", "base policy", "oracle schedule"))}
    path = plot_wing_actions(curves, {"2.3": 1.0}, tmp_path / "fig7-servo.png")
    assert _edges_are_white(path)
    assert Image.open(path).width > 456  # wider than the figure itself (3.8 in x 120 dpi): the title fits


def test_learning_curves_of_runs_without_a_finished_episode_draw_the_reward_per_step(tmp_path):
    nan = math.nan
    smoke = {"iteration": [0.0, 1.0, 2.0], "return": [nan] * 3, "v_B": [nan] * 3,
             "reward_speed_at_b": [0.010, 0.012, 0.014], "reward_action_rate": [-0.004, -0.003, -0.002]}
    summed = with_reward_per_step(smoke)
    np.testing.assert_allclose(summed["reward_per_step"], [0.006, 0.009, 0.012])  # the terms' sums
    assert "reward_speed_at_b" not in summed and summed["return"] == smoke["return"]
    path = plot_learning_curves({"residual T=2.0": smoke}, tmp_path / "learning-curves.png")
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    line = (np.abs(img - C0).sum(axis=-1) < 30).sum()
    assert line > 100, line  # the reward-per-step line is drawn (the legend's sample alone is ~30 pixels)
    assert _edges_are_white(path)


def test_the_opening_time_discussion_is_one_short_line_per_duration():
    from flysquirrel.pipeline.results import discussion

    def cell(opening_s: float, accel: float) -> dict:
        return {"opening_time_rel_b_s": {"mean": opening_s}, "mean_action_accel": {"mean": accel}}

    metrics = {"2.0": {"residual": cell(0.05, 0.01), "base": cell(-0.1, 0.2)},
               "2.3": {"residual": cell(0.025, 0.0), "base": cell(math.nan, 0.0)}}
    paras = discussion({}, metrics)
    assert paras[1:] == ["T = 2.0 s: residual opens at t_B +0.050 s (a 0.010). base opens at t_B -0.100 s (a 0.200).",
                         "T = 2.3 s: residual opens at t_B +0.025 s (a 0.000). base never opens (a 0.000)."]
    assert all(len(sentence) < 120 for p in paras for sentence in p.split(". "))
