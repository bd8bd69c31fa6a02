"""The batched task: gymnasium contract, seeding, rewards, autoreset, bad states."""

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from flysquirrel.config import EnvConfig, FlightConfig, RewardConfig
from flysquirrel.env import FlySquirrelEnv, FlySquirrelVecEnv
from flysquirrel.errors import ConfigError, SimulationError
from flysquirrel.rollout import fixed_wings, fly_episode


def test_check_env_single_adapter():
    env = FlySquirrelEnv(EnvConfig(num_envs=1, durations_s=(2.0,)))
    check_env(env, skip_render_check=True)


def test_spaces_and_shapes():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=4))
    obs, info = env.reset(seed=1)
    assert obs.shape == (4, 36) and env.single_observation_space.shape == (36,)
    assert env.single_action_space.shape == (1,)
    assert isinstance(env, gym.vector.VectorEnv)
    # at reset the history is s_0 three times; s_0: at rest, level (gravity along +z_b), a_{-1} = 0
    s = obs.reshape(4, 3, 12)
    assert torch.equal(s[:, 0], s[:, 2])
    torch.testing.assert_close(s[0, 2, 6:9], torch.tensor([0.0, 0.0, 1.0]))
    assert float(s[0, 2, 11]) == 0.0


def _rollout(seed: int):
    env = FlySquirrelVecEnv(EnvConfig(num_envs=3, durations_s=(2.0,), randomize_coefs=True), seed=seed)
    obs, _ = env.reset(seed=seed)
    total = torch.zeros(3)
    for k in range(100):
        obs, r, term, trunc, info = env.step(torch.full((3,), 0.3 if k > 50 else 0.0))
        total += r
    return obs, total, env.coef_scale.clone()


def test_same_seed_same_rollout_and_different_seed_differs():
    a, b = _rollout(7), _rollout(7)
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)
    c = _rollout(8)
    assert not torch.equal(a[2], c[2])


def test_dense_reward_telescopes_to_paper_terms():
    # dense: sum of speed_at_b = 5 v_B, sum of speed_decrease = 10 (v_B - v_E); sparse pays the same at B and at the end
    sums = {}
    for form in ("dense", "sparse"):
        env = FlySquirrelVecEnv(
            EnvConfig(num_envs=2, durations_s=(2.0,), randomize_coefs=False, reward=RewardConfig(form=form))
        )
        env.reset(seed=0)
        acc = {"speed_at_b": 0.0, "speed_decrease": 0.0, "action_rate": 0.0}
        steps = int(env.model.num_steps[0])
        for k in range(steps):
            a = torch.tensor([0.0, 1.0 if k >= env.model.step_at_b[0] else 0.0])
            _, r, term, trunc, info = env.step(a)
            for key in acc:
                acc[key] += info["reward_terms"][key].numpy()
        assert bool(term.all()) and not bool(trunc.any())
        ep = info["final_info"]["flysquirrel"]
        assert info["final_info"]["_flysquirrel"].all() and info["_final_info"].all()
        np.testing.assert_allclose(acc["speed_at_b"], 5.0 * ep["v_B"].numpy(), rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(
            acc["speed_decrease"], 10.0 * ep["decreased_velocity"].numpy(), rtol=1e-4, atol=1e-4
        )
        # one switch 0 -> 1 costs 0.275 (drone 1); drone 0 never moves its wings
        np.testing.assert_allclose(acc["action_rate"], [0.0, -0.275], atol=1e-6)
        sums[form] = acc
    np.testing.assert_allclose(sums["dense"]["speed_at_b"], sums["sparse"]["speed_at_b"], rtol=1e-4)


def test_same_step_autoreset_gives_final_obs_and_fresh_state():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, durations_s=(2.0,)))
    env.reset(seed=0)
    steps = int(env.model.num_steps[0])
    for _ in range(steps - 1):
        _, _, term, _, info = env.step(torch.zeros(2))
        assert not bool(term.any()) and "final_obs" not in info and "final_info" not in info
    obs, _, term, trunc, info = env.step(torch.zeros(2))
    assert bool(term.all())
    assert info["_final_obs"].all()
    # the final observation is moving forward; the returned one is the next episode's start (at rest)
    assert float(info["final_obs"][0, -12]) != 0.0
    assert float(obs[0, -12].abs()) == 0.0
    assert int(env.fs.step[0]) == 0


def test_truncation_is_a_time_out_not_a_termination():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=1, max_episode_steps=10))
    env.reset(seed=0)
    for _ in range(9):
        env.step(torch.zeros(1))
    _, _, term, trunc, _ = env.step(torch.zeros(1))
    assert bool(trunc[0]) and not bool(term[0])


def test_mixed_durations_in_one_batch_match_separate_batches():
    both = FlySquirrelVecEnv(EnvConfig(num_envs=2, durations_s=(2.0, 2.6), randomize_coefs=False))
    m_both, _ = fly_episode(both, fixed_wings("folded", both), record=False)
    for i, t in enumerate((2.0, 2.6)):
        one = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(t,), randomize_coefs=False))
        m_one, _ = fly_episode(one, fixed_wings("folded", one), record=False)
        np.testing.assert_allclose(m_both.decreased_velocity[i], m_one.decreased_velocity[0], atol=1e-5)


def test_non_finite_state_raises_with_env_ids():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=3))
    env.reset(seed=0)
    env.fs.vehicle.vel_w[1, 0] = float("nan")
    with pytest.raises(SimulationError, match=r"env ids \[1\]"):
        env.step(torch.zeros(3))


def test_bad_env_config():
    with pytest.raises(ConfigError, match="duration"):
        EnvConfig(durations_s=(0.0,))
    with pytest.raises(ConfigError, match="num_envs"):
        EnvConfig(num_envs=0)
    with pytest.raises(ConfigError, match="reward.form"):
        RewardConfig(form="shaped")


def test_wings_help_decelerate():
    # opening at B adds drag during deceleration: v_B - v_E grows; always open costs speed at B
    env = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(2.6,), randomize_coefs=False), FlightConfig())
    res = {m: fly_episode(env, fixed_wings(m, env), record=False)[0] for m in ("folded", "after-b", "open")}
    assert res["after-b"].decreased_velocity[0] > res["folded"].decreased_velocity[0]
    assert res["after-b"].v_B[0] == pytest.approx(res["folded"].v_B[0], abs=1e-6)
    assert res["open"].v_B[0] < res["folded"].v_B[0]
