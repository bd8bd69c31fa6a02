"""The event-triggered generalist (learn/trigger.py): its exact look-up is what it flies, the fit never ends below
the best fixed schedule on validation, its file and its command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from flysquirrel.cli import main
from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TriggerConfig
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.eval.controllers import policy_factory
from flysquirrel.experiments.generalist import fly_family
from flysquirrel.learn.policy import load_any_policy
from flysquirrel.learn.trigger import (
    FEATURES,
    TriggerPolicy,
    fit_trigger,
    fly_grid,
    grid_return,
    opening_index,
    save_trigger_policy,
    trigger_dict,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")
WINDOW = (-0.20, -0.10)
EPISODES = 6


@pytest.fixture(scope="module")
def grids():
    return {seed: fly_grid(ManeuverConfig(), episodes=EPISODES, seed=seed, window_s=WINDOW) for seed in (3, 4)}


def _policy(grid, weights) -> TriggerPolicy:
    feats = torch.stack([torch.as_tensor(grid.states[..., 0])] * len(FEATURES), dim=-1)  # any positive scale works
    return TriggerPolicy([-0.15, *weights], np.zeros(len(FEATURES)), np.ones(len(FEATURES)) * float(feats.abs().max()
                                                                                                     + 1.0), WINDOW)


def test_the_look_up_is_what_the_trigger_flies(grids):
    """Returns read off the grid (folded states up to the opening, the return of opening there) match the
    trigger flown closed loop on the same maneuvers, for a fixed threshold and for one that follows the state."""
    grid = grids[3]
    for weights in (np.zeros(len(FEATURES)), np.linspace(-0.5, 0.5, len(FEATURES))):
        policy = _policy(grid, weights)
        flown = fly_family({"trigger": policy_factory(policy)},
                           env_cfg=EnvConfig(num_envs=EPISODES, maneuvers=ManeuverConfig()), seed=3,
                           flight=FlightConfig())["trigger"]
        np.testing.assert_allclose(flown.episode_return, grid_return(policy, grid), rtol=1e-6, atol=1e-6)
    assert grid.returns.shape == (EPISODES, grid.rel_steps.size)
    assert not np.isnan(grid.states).any()


def test_a_state_dependent_threshold_moves_the_opening(grids):
    grid = grids[3]
    fixed = opening_index(_policy(grid, np.zeros(len(FEATURES))), grid)
    assert np.unique(fixed).size <= 2  # one threshold: the same step relative to B up to t_B's rounding
    moved = opening_index(_policy(grid, np.eye(len(FEATURES))[FEATURES.index("vel_b_x")] * 20.0), grid)
    assert not np.array_equal(moved, fixed)


def test_the_fit_is_never_below_its_start_on_validation(grids):
    policy, summary = fit_trigger(grids[3], grids[4], window_s=WINDOW, generations=4, popsize=6)
    start = TriggerPolicy([summary["start_threshold_s"], *np.zeros(len(FEATURES))], policy.feature_mean,
                          policy.feature_std, WINDOW)
    assert grid_return(policy, grids[4]).mean() >= grid_return(start, grids[4]).mean()
    assert summary["train_return"]["fitted"] >= summary["train_return"]["start"]
    assert len(summary["cma_history"]) == 4


def test_the_file_round_trips_and_a_foreign_one_fails(grids, tmp_path):
    policy = _policy(grids[3], np.linspace(-0.5, 0.5, len(FEATURES)))
    save_trigger_policy(policy, tmp_path / "policy.pt")
    back = load_any_policy(tmp_path / "policy.pt")
    s = torch.as_tensor(grids[3].states[:, 0])
    torch.testing.assert_close(back.threshold_s(s), policy.threshold_s(s), rtol=0, atol=0)
    bad = trigger_dict(policy) | {"features": ["vel_b_x"]}
    torch.save(bad, tmp_path / "bad.pt")
    with pytest.raises(DataError, match="features"):
        load_any_policy(tmp_path / "bad.pt")


def test_the_config_refuses_bad_values():
    for kw in ({"episodes": 3}, {"window_s": (0.1, -0.1)}, {"popsize": 2}):
        with pytest.raises(ConfigError):
            TriggerConfig(**kw)


def test_train_method_trigger_end_to_end(tmp_path, capsys):
    out = tmp_path / "trig"
    argv = ["train", "--task", "generalist", "--method", "trigger", "--trigger.episodes", "16",
            "--trigger.validation-episodes", "16", "--trigger.window-s", "-0.2", "-0.1", "--trigger.generations", "2",
            "--trigger.popsize", "4", "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["validation_return"]["fitted"] >= summary["validation_return"]["start"] or \
        summary["kept"].startswith("start")
    assert (out / "metrics.csv").read_text().count("\n") == 3  # header + 2 generations
    assert main(argv) == 2 and "--force" in capsys.readouterr().err  # an earlier run is never overwritten
    exp = tmp_path / "exp"  # the trigger as the generalist under test, and once more as a named row
    assert main(["experiment", "generalist", "--policy", str(out / "policy.pt"), "--episodes", "4",
                 "--wings", f"same again=policy:{out / 'policy.pt'}", "--out", str(exp)]) == 0
    table = json.loads((exp / "results.json").read_text())
    rows = {row[0]: row for row in table["rows"]}
    assert "same again" in rows and "base" not in table["data"]["controllers"]  # a trigger has no base
    assert rows["same again"][1:] == rows["generalist"][1:]
    assert main(["fly", "--duration", "2.3", "--wings", f"policy:{out / 'policy.pt'}"]) == 2
    assert "15 values per state" in capsys.readouterr().err
    assert main(["train", "--method", "trigger", "--out", str(tmp_path / "x")]) == 2
    assert "--task generalist" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
