"""The batched task: gymnasium contract, seeding, rewards, autoreset, bad states."""

import dataclasses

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


def _flown_hash(env: FlySquirrelVecEnv, steps: int) -> tuple[str, list]:
    """sha256 over every step's obs, reward, terminated, truncated, reward terms and final obs; the ends' v_E."""
    import hashlib

    h, ends = hashlib.sha256(), []
    for t in range(steps):
        a = 0.5 + 0.5 * torch.sin(torch.arange(3) + 0.05 * t)
        obs, r, te, tr, info = env.step(a)
        for x in (obs, r, te, tr, *info["reward_terms"].values()):
            h.update(x.contiguous().numpy().tobytes())
        if "final_info" in info:
            ends.append((t, info["_final_obs"].tolist(), info["final_info"]["flysquirrel"]["v_E"].tolist()))
            h.update(info["final_obs"].numpy().tobytes())
    return h.hexdigest(), ends


def test_default_same_step_path_is_the_run_recorded_before_next_step_mode():
    # recorded at 6f50fd7 (before EnvConfig.autoreset), CPU float32: 3 envs of 600, 672 and 744 steps, each reset once
    env = FlySquirrelVecEnv(EnvConfig(num_envs=3, durations_s=(2.0, 2.3, 2.6)), seed=3)
    env.reset(seed=3)
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    digest, ends = _flown_hash(env, 749)
    assert [(t, mask) for t, mask, _ in ends] == [(599, [True, False, False]), (671, [False, True, False]),
                                                  (743, [False, False, True])]
    assert [v[i] for i, (_, _, v) in enumerate(ends)] == [2.321965217590332, 1.7704828977584839, 1.2706983089447021]
    assert digest == "0304d9d1144b98a82bfe4c96d6dc19d0cc88b6f16a182e054ad7cd4ddf629d28"


def test_next_step_autoreset_is_same_step_with_one_reset_step_inserted():
    # 3 envs, 10-step episodes; env 1 restarted by hand after 4 steps, so it ends at step 14, envs 0 and 2 at 10
    cfg = EnvConfig(num_envs=3, max_episode_steps=10, durations_s=(2.0,))
    same = FlySquirrelVecEnv(cfg, seed=5)
    nxt = FlySquirrelVecEnv(dataclasses.replace(cfg, autoreset="next-step"), seed=5)
    assert nxt.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert same.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP  # per instance
    a = torch.tensor([0.2, 0.6, 0.9])
    same.reset(seed=5), nxt.reset(seed=5)
    first, second = torch.tensor([True, False, True]), torch.tensor([False, True, False])
    for t in range(1, 11):  # steps 1..10: the same flight
        if t == 5:
            same.reset_envs(second), nxt.reset_envs(second)
        o_s, r_s, te_s, tr_s, i_s = same.step(a)
        o_n, r_n, te_n, tr_n, i_n = nxt.step(a)
        assert torch.equal(r_s, r_n) and torch.equal(te_s, te_n) and torch.equal(tr_s, tr_n)
    # step 10 ends envs 0 and 2: NEXT_STEP returns their last observation, no final_obs, the metrics under our key
    assert torch.equal(tr_n, first) and "final_obs" not in i_n and "final_info" not in i_n
    assert torch.equal(o_n, i_s["final_obs"]) and torch.equal(i_n["_flysquirrel"], first)
    for k, v in i_s["final_info"]["flysquirrel"].items():
        assert torch.equal(i_n["flysquirrel"][k][first], v[first])
    after_same_reset = o_s
    # step 11: envs 0 and 2 reset (action ignored, reward 0, not done), env 1 flies its 7th step
    o_s, r_s, *_ = same.step(a)
    o_n, r_n, te_n, tr_n, i_n = nxt.step(torch.tensor([0.0, 0.6, 1.0]))
    assert torch.equal(o_n[first], after_same_reset[first]) and torch.equal(o_n[1], o_s[1])
    assert r_n.tolist()[0] == 0.0 and r_n.tolist()[2] == 0.0 and float(r_n[1]) == float(r_s[1])
    assert not (te_n | tr_n).any() and all(float(v[0]) == 0.0 == float(v[2]) for v in i_n["reward_terms"].values())
    assert "flysquirrel" not in i_n
    # from here the next-step run is the same-step one a step late in envs 0 and 2, on time in env 1
    prev_same = o_s
    for t in range(12, 16):
        o_s, r_s, te_s, tr_s, i_s = same.step(a)
        o_n, r_n, te_n, tr_n, i_n = nxt.step(a)
        assert torch.equal(o_n[first], prev_same[first])
        if t == 14:  # env 1's end: terminal observation now, the reset at 15
            assert torch.equal(tr_n, second) and torch.equal(o_n[1], i_s["final_obs"][1])
            assert torch.equal(i_n["flysquirrel"]["v_E"][1], i_s["final_info"]["flysquirrel"]["v_E"][1])
            fresh_1 = o_s[1]
        prev_same = o_s
    assert torch.equal(o_n[1], fresh_1) and float(r_n[1]) == 0.0  # step 15 started env 1's next episode
    # reset() clears what was pending: the step after it flies every env (no history of s_0 repeated)
    for _ in range(10):
        *_, tr_n, _ = nxt.step(a)
    assert torch.equal(tr_n, second)  # env 1 pending (step 25)
    nxt.reset(seed=5)
    obs = nxt.step(a)[0].reshape(3, 3, -1)
    assert (obs[:, 1] != obs[:, 2]).any(-1).all()  # every env flew a step


def test_autoreset_config_is_checked():
    with pytest.raises(ConfigError, match="autoreset"):
        EnvConfig(num_envs=2, autoreset="same_step")
    env = FlySquirrelVecEnv(EnvConfig(num_envs=2, autoreset="next-step"))
    with pytest.raises(ConfigError, match="fly_episode needs autoreset='same-step'"):  # it reads final_info
        fly_episode(env, fixed_wings("folded", env))
