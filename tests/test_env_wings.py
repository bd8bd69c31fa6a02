"""The action layout EnvConfig.wings (issue #20): one command for both wings, or one per wing."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import flysquirrel  # noqa: F401  (registers FlySquirrel-v0)
from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.sim.flight import FlightModel
from flysquirrel.tasks.brake import PREV_ACTION, STATE_NAMES, state_names


def test_gym_make_differential_passes_check_env():
    env = gym.make("FlySquirrel-v0", wings="differential")
    assert env.action_space.shape == (2,) and env.observation_space.shape == (3 * 13,)
    check_env(env.unwrapped)  # render check included: the side view draws each wing at its own opening
    assert gym.make("FlySquirrel-v0").action_space.shape == (1,)


def test_differential_state_layout_and_bounds():
    names = state_names("differential")
    assert names == (*STATE_NAMES[:-1], "prev_action_left", "prev_action_right")
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, wings="differential"))
    assert env.task.state_names == names and env.state_dim == 13
    assert env.fs.vehicle.wing_opening.shape == (2, 2)
    low, high = env.single_observation_space.low[:13], env.single_observation_space.high[:13]
    np.testing.assert_array_equal(low[PREV_ACTION:], [0.0, 0.0])
    np.testing.assert_array_equal(high[PREV_ACTION:], [1.0, 1.0])


def test_each_wing_commanded_and_observed():
    # step 1 with (0.4, 0.2) from a_{-1} = (0, 0): the action rate is -0.275 (|0.4| + |0.2|) / 2 = -0.0825
    # ((1, 0): -0.1375; the mean, so that equal commands score as the paper's one command), and the
    # newest state's last two entries are the action; the servo delay (5 steps) then the rate limit move the wings
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, wings="differential", randomize_coefs=False))
    env.reset(seed=0)
    obs, _, _, _, info = env.step(torch.tensor([[0.4, 0.2], [1.0, 0.0]]))
    torch.testing.assert_close(info["reward_terms"]["action_rate"], torch.tensor([-0.0825, -0.1375]))
    newest = obs.reshape(2, 3, 13)[:, -1]
    torch.testing.assert_close(newest[:, PREV_ACTION:], torch.tensor([[0.4, 0.2], [1.0, 0.0]]))
    for _ in range(60):
        env.step(torch.tensor([[0.4, 0.2], [1.0, 0.0]]))
    torch.testing.assert_close(env.fs.vehicle.wing_opening, torch.tensor([[0.4, 0.2], [1.0, 0.0]]))


def test_equal_commands_fly_as_the_symmetric_env():
    # the paper's task, float32, a schedule with a step and a ramp: the two-wing env with (a, a) against the
    # symmetric one with a, over one whole episode and the first steps of the next; observations (without the
    # second a_{t-1}) and rewards to 5e-5 (observed 5.7e-6 and 2.4e-6 on states of order 1-10: the float32
    # rounding of the two-wing sums, tests/sim/test_wing_pair.py; the action rate is the wings' mean, exact)
    cfg = EnvConfig(num_envs=3, durations_s=(2.0, 2.3, 2.6), randomize_coefs=True)
    sym = FlySquirrelVecEnv(cfg, seed=4)
    two = FlySquirrelVecEnv(dataclasses.replace(cfg, wings="differential"), seed=4)
    sym.reset(seed=4)
    two.reset(seed=4)
    keep = [i for k in range(3) for i in range(13 * k, 13 * k + 12)]  # drop prev_action_right
    for k in range(650):
        a = torch.full((3,), 0.0 if k < 150 else min(1.0, (k - 150) / 100.0))
        obs_s, r_s, end_s, _, _ = sym.step(a)
        obs_d, r_d, end_d, _, _ = two.step(torch.stack((a, a), -1))
        assert torch.equal(end_s, end_d)
        torch.testing.assert_close(obs_d[:, keep], obs_s, atol=5e-5, rtol=0)
        torch.testing.assert_close(r_d, r_s, atol=5e-5, rtol=0)


def test_family_task_with_two_wings():
    cfg = EnvConfig(num_envs=4, wings="differential", maneuvers=ManeuverConfig())
    env = FlySquirrelVecEnv(cfg)
    obs, _ = env.reset(seed=0)
    assert env.state_dim == 13 + 3 and obs.shape == (4, 3 * 16)
    obs, *_ = env.step(torch.rand(4, 2))
    assert torch.isfinite(obs).all()


def test_layout_mismatch_fails_fast():
    flight = FlightConfig()
    two = dataclasses.replace(flight, servo=dataclasses.replace(flight.servo, wings="differential"))
    with pytest.raises(ConfigError, match="EnvConfig"):
        FlySquirrelVecEnv(EnvConfig(num_envs=1), two)
    FlySquirrelVecEnv(EnvConfig(num_envs=1, wings="differential"), two)  # agreeing: fine
    with pytest.raises(ConfigError, match="servo.wings"):  # a model built for one wing command
        FlySquirrelVecEnv(EnvConfig(num_envs=1, wings="differential"), model=FlightModel.build(flight, [2.0]))
    with pytest.raises(ConfigError, match="wings must be one of"):
        EnvConfig(wings="left")
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, wings="differential"))
    with pytest.raises(RuntimeError):  # one command per env where two are due
        env.step(torch.zeros(2))
