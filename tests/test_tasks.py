"""Tasks as plug-ins (flysquirrel/tasks): one step function per env whatever the task, the compiled family step
equal to the eager one, a task written outside the package, and the observation layout's one source."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch._dynamo.utils import counters

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrajectoryConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.eval.controllers import policy_factory
from flysquirrel.learn.task import check_layout
from flysquirrel.tasks import BrakeTask, task_name
from flysquirrel.tasks.brake import STATE_DIM, paper_state

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SHORT = ManeuverConfig(duration_range_s=(0.8, 1.2), duration_steps=3)
REST = TrajectoryConfig(rest_s=0.1)


def test_the_family_builds_its_step_once_and_writes_the_vehicle_by_mask():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=4, maneuvers=SHORT, trajectory=REST), seed=1)
    step_fn = env._step_fn
    env.reset(seed=1)
    before = env.episode.vehicle
    mask = torch.tensor([True, False, True, False])
    env.reset_envs(mask)
    after = env.episode.vehicle
    assert env._step_fn is step_fn  # no rebuilt step at reset
    assert torch.equal(after.mass_kg[~mask], before.mass_kg[~mask])  # the envs not reset keep their drone
    assert not torch.equal(after.mass_kg[mask], before.mass_kg[mask])
    torch.testing.assert_close(env.model.dyn.mass_kg, after.mass_kg)  # env.model: what the step flies


@pytest.mark.slow
def test_the_compiled_family_step_equals_the_eager_one():
    # float32, 6 envs through their first autoresets (new maneuvers, new masses and servo rates): one graph for
    # every draw; compiled and eager differ only by float rounding (fused kernels), as the paper's step
    cfg = EnvConfig(num_envs=6, maneuvers=SHORT, trajectory=REST)
    eager = FlySquirrelVecEnv(cfg, seed=3)
    graphs = counters["stats"]["unique_graphs"]
    compiled = FlySquirrelVecEnv(cfg, seed=3, compile=True)
    oa, _ = eager.reset(seed=3)
    ob, _ = compiled.reset(seed=3)
    gen = torch.Generator().manual_seed(0)
    resets = 0
    for _ in range(330):  # past every first episode's end (0.8-1.2 s + 0.1 s rest = 216-312 steps)
        action = torch.rand(6, generator=gen)
        oa, ra, ta, _, info = eager.step(action)
        ob, rb, tb, _, _ = compiled.step(action)
        resets += int(ta.sum())
        torch.testing.assert_close(ob, oa, atol=2e-4, rtol=2e-4)
        torch.testing.assert_close(rb, ra, atol=2e-4, rtol=2e-4)
        assert torch.equal(ta, tb)
    assert resets >= 6  # every env met a second maneuver
    assert counters["stats"]["unique_graphs"] == graphs + 1  # one graph for every draw: no recompilation


class HoverTask(BrakeTask):
    """The docs/extending.md example: the paper's task, observing only the body velocity and the reference pitch,
    rewarded for a low speed at the end."""

    state_names = ("vel_b_x", "vel_b_y", "vel_b_z", "pitch_ref")

    def bounds(self):
        return np.full(4, -np.inf, np.float32), np.full(4, np.inf, np.float32)

    def observe(self, fs, model, draw, prev_action):
        return paper_state(fs, model, prev_action)[:, [0, 1, 2, 9]]

    def reward_terms(self, speed_before, speed, step_before, ep, end, speed_at_b, action, prev_action):
        return {"final_speed": torch.where(end, -speed.abs(), torch.zeros_like(speed))}


def test_a_task_written_outside_the_package_flies_in_the_same_env():
    cfg = EnvConfig(num_envs=2, durations_s=(1.0,), trajectory=REST, history=2)
    env = FlySquirrelVecEnv(cfg, task=HoverTask(cfg, FlightConfig()))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 2 * 4) and env.state_dim == 4 and env.history == 2
    paper = FlySquirrelVecEnv(cfg)
    paper.reset(seed=0)
    for _ in range(int(env.end_step.max())):
        obs, reward, term, _, info = env.step(torch.zeros(2))
        _, _, _, _, paper_info = paper.step(torch.zeros(2))
    assert list(info["reward_terms"]) == ["final_speed"] and term.all()
    # the same flight as the paper's task (same seed, same k_L, k_D): its states are columns of the paper's
    final = info["final_obs"].reshape(2, 2, 4)
    assert torch.equal(final, paper_info["final_obs"].reshape(2, 2, STATE_DIM)[..., [0, 1, 2, 9]])
    v_e = info["final_info"]["flysquirrel"]["v_E"]
    assert float(v_e.min()) > 0.5 and torch.equal(reward, -v_e.abs())


def test_the_history_comes_from_the_task_and_a_mismatched_policy_fails_in_one_line():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, history=4))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (2, 4 * STATE_DIM) and env.history == 4
    three = dataclasses.make_dataclass("P", [("history", int), ("state_dim", int)])(3, STATE_DIM)
    with pytest.raises(ConfigError, match="reads 3 states per observation but the env stacks 4") as err:
        check_layout(three, env)
    assert "\n" not in str(err.value)
    with pytest.raises(DataError, match="reads 3 states per observation but the env stacks 4"):
        policy_factory(three)(env)


def test_task_names_and_their_earlier_spellings():
    assert task_name("brake") == "brake" and task_name("family") == "family"
    assert task_name("paper") == "brake" and task_name("generalist") == "family"
    with pytest.raises(ConfigError, match="brake"):
        task_name("hover")


def test_train_config_takes_the_task_names_and_their_earlier_spellings():
    from flysquirrel.config import TrainConfig

    assert TrainConfig().task_name == "brake" and TrainConfig(task="brake").task_name == "brake"
    assert TrainConfig(task="family").task_name == TrainConfig(task="generalist").task_name == "family"
    assert TrainConfig(task="family").resolved_c_aux == TrainConfig(task="generalist").resolved_c_aux == 1.0
    with pytest.raises(ConfigError, match="--task brake or --task family"):
        TrainConfig(task="hover")
