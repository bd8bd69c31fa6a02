"""`flysquirrel train --task generalist`: residual PPO on the maneuver family, end to end through the CLI."""

from __future__ import annotations

import json

import pytest
import torch

from flysquirrel.cli import main
from flysquirrel.config import EnvConfig, ManeuverConfig, TrainConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.learn.policy import load_wing_policy
from flysquirrel.learn.vae import TransformerVae, load_base_policy, save_base_policy
from flysquirrel.rollout import fly_episode, policy_wings

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def base_path(tmp_path_factory):
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("base") / "model.pt"
    save_base_policy(TransformerVae(), path)
    return path


def test_the_generalist_task_config():
    cfg = TrainConfig(task="generalist", duration_s=2.1)  # no paper c_aux needed: the generalist has its own
    assert cfg.resolved_c_aux == 1.0 and TrainConfig(duration_s=2.0).resolved_c_aux == 0.75
    with pytest.raises(ConfigError, match="c_aux"):
        TrainConfig(duration_s=2.1)
    with pytest.raises(ConfigError, match="unknown task"):
        TrainConfig(task="everything")


def test_train_task_generalist_end_to_end(base_path, tmp_path):
    out = tmp_path / "gen"
    # smoke size, one iteration (the critic warms up), validated before and after on 2 maneuver draws
    assert main(["train", "--task", "generalist", "--preset", "smoke", "--base", str(base_path), "--out", str(out),
                 "--iterations", "1", "--eval-episodes", "2", "--no-progress", "--threads", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["task"] == "generalist" and summary["iterations"] == 1
    # every validation term is a number (the opening time is None when no maneuver opened: this untrained base)
    final = summary["final_validation"]
    assert all(final[k] is not None for k in final if k != "val_opening_time_rel_b_s")
    assert final["val_return"] > 0 and (out / "policy_last.pt").is_file()
    config = json.loads((out / "config.json").read_text())
    assert config["train"]["task"] == "generalist"
    policy = load_wing_policy(out / "policy.pt")
    assert policy.state_dim == 15 and policy.c_aux == 1.0 and policy.duration_s is None
    # the residual starts at zero: the policy is its base, which reads the paper's 12 values of each state
    base = load_base_policy(base_path)
    windows = torch.randn(16, 3, 15)
    windows[..., 11] = torch.rand(16, 3)  # a_{t-1} in [0, 1]
    torch.testing.assert_close(policy.act(windows), base.act(windows[..., :12]), rtol=0, atol=1e-6)
    # it flies the family's env (45 values per observation)
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, maneuvers=ManeuverConfig()))
    metrics, _ = fly_episode(env, policy_wings(policy, env), seed=0, record=False)
    assert metrics.episode_return.shape == (2,) and torch.isfinite(torch.as_tensor(metrics.episode_return)).all()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--task", "everything"], "--task"),
        (["experiment", "generalist"], "needs --policy"),
        (["experiment", "generalist", "--policy", "/nonexistent/policy.pt"], "no such policy file"),
        (["experiment", "generalist", "--policy", "x.pt", "--wings", "schedule:s.csv"],
         "policy:FILE or NAME=policy:FILE rows only"),
        (["experiment", "generalist", "--policy", "x.pt", "--episodes", "0"], "--episodes must be >= 1"),
        (["experiment", "unseen-durations", "--policy", "x.pt"], "generalist experiment's"),
    ],
)
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    out = tmp_path / "o"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err
    assert not out.exists()  # nothing written


def test_experiment_generalist_refuses_an_existing_out_folder(base_path, tmp_path, capsys):
    out = tmp_path / "exp"
    out.mkdir()
    (out / "results.json").write_text("{}")
    assert main(["experiment", "generalist", "--policy", str(base_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--force" in err
    assert (out / "results.json").read_text() == "{}"  # untouched
    (tmp_path / "file.json").write_text("{}")
    assert main(["experiment", "generalist", "--policy", str(base_path), "--out", str(tmp_path / "file.json")]) == 2
    assert "writes a folder" in capsys.readouterr().err
