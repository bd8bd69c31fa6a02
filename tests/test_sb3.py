"""flysquirrel.sb3: the batched env as a stable-baselines3 VecEnv, the same flight as the torch env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("stable_baselines3")

from flysquirrel.config import EnvConfig  # noqa: E402
from flysquirrel.env import FlySquirrelVecEnv  # noqa: E402
from flysquirrel.errors import ConfigError  # noqa: E402
from flysquirrel.sb3 import make_sb3_vec_env  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_numpy_steps_are_the_torch_env_steps():
    venv = make_sb3_vec_env(3, durations_s=(2.0,), seed=5)
    env = FlySquirrelVecEnv(EnvConfig(num_envs=3, durations_s=(2.0,)), seed=5)
    obs, (ref, _) = venv.reset(), env.reset(seed=5)
    np.testing.assert_array_equal(obs, ref.numpy())
    actions = np.array([[0.0], [0.5], [1.0]], np.float32)
    for _ in range(5):
        obs, rewards, dones, infos = venv.step(actions)
        ref, ref_reward, _, _, _ = env.step(torch.from_numpy(actions[:, 0]))
    assert obs.dtype == np.float32 and obs.shape == (3, 36) and rewards.dtype == np.float32
    np.testing.assert_array_equal(obs, ref.numpy())
    np.testing.assert_array_equal(rewards, ref_reward.numpy())
    assert dones.dtype == bool and not dones.any() and infos == [{}, {}, {}]


def test_a_finished_episode_gives_sb3_its_terminal_observation_and_the_paper_metrics():
    venv = make_sb3_vec_env(2, durations_s=(2.0,), max_episode_steps=10)
    venv.reset()
    for _ in range(9):
        _, _, dones, _ = venv.step(np.zeros((2, 1), np.float32))
        assert not dones.any()
    obs, _, dones, infos = venv.step(np.zeros((2, 1), np.float32))
    assert dones.all()
    for i in range(2):
        # cut by max_episode_steps: a time-out that PPO bootstraps; the returned obs is the next episode's first
        assert infos[i]["TimeLimit.truncated"] is True
        assert infos[i]["terminal_observation"].shape == (36,)
        assert infos[i]["terminal_observation"][-12] > 0.0 and obs[i, -12] == 0.0  # moving forward vs at rest
        assert set(infos[i]["flysquirrel"]) == {"v_B", "v_E", "decreased_velocity"}


def test_the_batch_is_one_object_for_get_attr_and_set_attr():
    venv = make_sb3_vec_env(4, durations_s=(2.0,))
    assert venv.get_attr("num_envs") == [4] * 4 and venv.get_attr("num_envs", indices=[1]) == [4]
    assert venv.env_is_wrapped(object) == [False] * 4 and venv.render_mode is None
    with pytest.raises(ConfigError, match="one batched env"):
        venv.set_attr("seed_offset", 1, indices=[0])
    with pytest.raises(ConfigError, match="num_envs must be >= 1"):
        make_sb3_vec_env(0)
