"""The gymnasium env under the tools researchers run: episode statistics wrappers (gymnasium's, SB3's Monitor),
async vector envs with the default start method, gymnasium's vector wrappers."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import flysquirrel  # noqa: F401  (registers FlySquirrel-v0)
from flysquirrel.env import STATE_DIM, STATE_NAMES
from flysquirrel.gym import INFO_KEY

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("one_torch_thread")
METRICS = ("v_B", "v_E", "decreased_velocity")


def _fly_to_the_end(env) -> dict:
    """The info of the last step of one folded-wing episode."""
    env.reset(seed=0)
    for _ in range(10_000):
        _, _, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        if terminated or truncated:
            return info
    raise AssertionError("the episode never ended")


def test_record_episode_statistics_keeps_the_paper_metrics():
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("FlySquirrel-v0", durations_s=(2.0,)))
    info = _fly_to_the_end(env)
    metrics = info[INFO_KEY]
    assert metrics["v_B"] > 1.0 and metrics["decreased_velocity"] == pytest.approx(metrics["v_B"] - metrics["v_E"])
    steps = env.unwrapped.vec.model.num_steps[0].item()
    assert info["episode"]["l"] == steps and np.isfinite(info["episode"]["r"])  # the wrapper's own key


def test_sb3_monitor_keeps_the_paper_metrics():
    monitor = pytest.importorskip("stable_baselines3.common.monitor")
    env = monitor.Monitor(gym.make("FlySquirrel-v0", durations_s=(2.0,)))
    info = _fly_to_the_end(env)
    assert set(METRICS) <= set(info[INFO_KEY]) and "r" in info["episode"]


ASYNC_SCRIPT = """
import json, gymnasium as gym, numpy as np, flysquirrel
from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics
env = gym.make_vec("FlySquirrel-v0", num_envs=2, vectorization_mode="async", durations_s=(2.0,))
env = NormalizeObservation(RecordEpisodeStatistics(env))
obs, _ = env.reset(seed=0)
for step in range(10_000):
    obs, reward, terminated, truncated, info = env.step(np.zeros((2, 1), np.float32))
    if "episode" in info:
        break
print(json.dumps({"steps": step + 1, "shape": obs.shape, "lengths": info["episode"]["l"].tolist(),
                  "ended": info["_flysquirrel"].tolist(), "v_B": info["flysquirrel"]["v_B"].tolist()}))
env.close()
"""


def test_async_vector_env_with_the_default_start_method_from_a_plain_script():
    # a plain script (no __main__ guard), fork (Linux's default), torch's default thread count: it used to hang
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"} | {"PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", ASYNC_SCRIPT], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)  # its own group: the workers die with it
    try:
        stdout, stderr = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("the async vector env hung for 60 s (forked workers waiting on torch's thread pool)")
    assert proc.returncode == 0, stderr
    out = json.loads(stdout)
    assert out["shape"] == [2, 36] and out["lengths"] == [out["steps"]] * 2 and out["ended"] == [True, True]
    assert min(out["v_B"]) > 1.0  # both drones' v_B, wings folded: a forward flight


def test_sync_vector_env_passes_the_vector_wrappers():
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    env = NormalizeObservation(RecordEpisodeStatistics(
        gym.make_vec("FlySquirrel-v0", num_envs=2, vectorization_mode="sync", durations_s=(2.0,))))
    obs, _ = env.reset(seed=0)
    seen = [obs]
    for _ in range(10_000):
        obs, _, _, _, info = env.step(np.zeros((2, 1), np.float32))
        seen.append(obs)
        if "episode" in info:
            break
    assert info["_episode"].all() and info["_flysquirrel"].all() and (info[INFO_KEY]["v_B"] > 1.0).all()
    # s_t's gravity_b_z: about 0.9 raw (the drone nearly level, obs_rms.mean), about 0 once normalized
    g = 2 * STATE_DIM + STATE_NAMES.index("gravity_b_z")
    assert env.obs_rms.mean[g] > 0.8 and abs(np.stack(seen)[..., g].mean()) < 0.2


def test_json_kwargs_are_the_config_types():
    # an env spec's kwargs come back from JSON (Minari's recover_environment): lists and dicts
    env = gym.make("FlySquirrel-v0", durations_s=[2.0], reward={"form": "sparse", "action_rate": 0.1}).unwrapped
    cfg = env.vec.cfg
    assert cfg.durations_s == (2.0,) and cfg.reward.form == "sparse" and cfg.reward.action_rate == 0.1
    assert cfg.reward.speed_at_b == 5.0  # the other weights keep their defaults


def test_the_batched_env_passes_the_vector_wrappers_with_next_step_autoreset():
    import torch
    from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics

    from flysquirrel.gym import make_numpy_vec

    assert gym.make_vec("FlySquirrel-v0", num_envs=2, autoreset="next-step").metadata["autoreset_mode"] \
        == gym.vector.AutoresetMode.NEXT_STEP
    env = RecordEpisodeStatistics(NormalizeObservation(make_numpy_vec(2, durations_s=(2.0,), seed=0)))
    obs, _ = env.reset(seed=0)
    assert isinstance(obs, np.ndarray) and obs.shape == (2, 3 * STATE_DIM)
    # the same flight in the default SAME_STEP torch env, for its metrics and returns
    ref = gym.make_vec("FlySquirrel-v0", num_envs=2, durations_s=(2.0,), seed=0).unwrapped
    ref.reset(seed=0)
    action, ret, flown = np.array([[0.3], [0.8]], np.float32), np.zeros(2), 0
    while flown < 10_000:
        flown += 1
        obs, reward, terminated, _, info = env.step(action)
        _, ref_reward, _, _, ref_info = ref.step(torch.as_tensor(action))
        assert isinstance(reward, np.ndarray) and np.array_equal(reward, ref_reward.numpy())
        ret += ref_reward.numpy()
        if "episode" in info:
            break
    steps = env.unwrapped.model.num_steps[0].item()
    assert flown == steps and terminated.all() and info["_episode"].all() and info["_flysquirrel"].all()
    assert (info["episode"]["l"] == steps).all() and np.allclose(info["episode"]["r"], ret)
    for k, v in ref_info["final_info"][INFO_KEY].items():  # the paper's metrics kept, as numpy, bit for bit
        assert np.array_equal(info[INFO_KEY][k], v.numpy())
    assert (info[INFO_KEY]["v_B"] > 1.0).all() and np.isfinite(obs).all()
    # the next step starts both envs' next episodes: reward 0, not done, the wrapper's counters restarted
    obs, reward, terminated, truncated, info = env.step(action)
    assert np.array_equal(reward, [0.0, 0.0]) and not (terminated | truncated).any() and "episode" not in info
    assert env.episode_lengths.tolist() == [0, 0]
