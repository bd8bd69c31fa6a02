"""rollout.fly_episode's fast path (sim.multistep, K steps per call) against the one-step path over env.step.

Eager, the fast path flies the same arithmetic in the same order: metrics and logs equal bit for bit
(np.array_equal, NaN == NaN), for every open-loop controller kind, both reward forms, a gust, a time-out,
mixed durations (envs that end before the others) and the maneuver family. Short references (T = 0.5 s:
(0.5 + 0.5) s x 240 Hz = 240 steps) keep the file fast.
"""

import dataclasses

import numpy as np
import pytest
import torch

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, RewardConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import SimulationError
from flysquirrel.rollout import (
    METRICS,
    NEVER,
    fixed_wings,
    fly_episode,
    relative_wings,
    schedule_wings,
)

pytestmark = pytest.mark.usefixtures("one_torch_thread")

BASE = EnvConfig(num_envs=6, durations_s=(0.5, 0.6), randomize_coefs=True)


def _both(cfg: EnvConfig, make, *, record: bool, flight: FlightConfig = FlightConfig(), steps_per_call: int = 8):
    out = []
    for fast in (False, True):
        env = FlySquirrelVecEnv(cfg, flight, seed=5)
        out.append(fly_episode(env, make(env), seed=7, record=record, fast=fast, steps_per_call=steps_per_call))
    return out


def _assert_same(slow, fast):
    (m_slow, log_slow), (m_fast, log_fast) = slow, fast
    for k in METRICS:
        a, b = getattr(m_slow, k), getattr(m_fast, k)
        assert np.array_equal(a, b, equal_nan=True), (k, a, b)
    assert (log_slow is None) == (log_fast is None)
    if log_slow is not None:
        for f in dataclasses.fields(log_slow):
            a, b = getattr(log_slow, f.name), getattr(log_fast, f.name)
            assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f.name


def _schedule(env):
    rng = np.random.default_rng(0)
    return schedule_wings(rng.uniform(-0.2, 1.2, (env.num_envs, 150)), env)  # clipped to [0, 1]; shorter: held


def _relative(env):
    o = torch.tensor([-20, -5, 0, 3, 10, NEVER])
    c = torch.tensor([NEVER, 4, -30, NEVER, 0, NEVER])
    return relative_wings(env, o, c)


CONTROLLERS = {
    "folded": lambda env: fixed_wings("folded", env),
    "open": lambda env: fixed_wings("open", env),
    "after-b": lambda env: fixed_wings("after-b", env),
    "schedule": _schedule,
    "relative": _relative,
}


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_fast_path_equals_one_step_path_bit_for_bit(name):
    # mixed durations: the 0.5 s envs end 24 steps before the 0.6 s ones and fly on, masked
    _assert_same(*_both(BASE, CONTROLLERS[name], record=False))


@pytest.mark.parametrize("steps_per_call", [1, 7, 240])
def test_log_equals_one_step_path_for_any_chunk(steps_per_call):
    cfg = dataclasses.replace(BASE, durations_s=(0.5,))  # a log needs one end step (the slow path logs autoresets)
    slow, fast = _both(cfg, _schedule, record=True, steps_per_call=steps_per_call)
    assert fast[1].wing_cmd.shape == (6, 240) and fast[1].pos_w.shape == (6, 241, 3)
    _assert_same(slow, fast)


def test_sparse_reward_gust_and_time_out_are_the_same():
    cfg = dataclasses.replace(BASE, reward=RewardConfig(form="sparse"), gust_peak_m_s=(-2.0, 1.0, 0.0),
                              max_episode_steps=200, wind_w=(0.3, 0.0, -0.1))
    slow, fast = _both(cfg, CONTROLLERS["after-b"], record=False)
    assert np.isfinite(fast[0].v_E).all()  # the time-out ends every episode at step 200
    _assert_same(slow, fast)


def test_maneuver_family_is_the_same():
    cfg = EnvConfig(num_envs=8, maneuvers=ManeuverConfig())
    _assert_same(*_both(cfg, _relative_eight, record=False))


def _relative_eight(env):
    return relative_wings(env, torch.arange(-8, 8, 2), torch.full((8,), NEVER))


def test_non_open_loop_controller_takes_the_one_step_path():
    env = FlySquirrelVecEnv(BASE, seed=5)
    calls = []

    def wings(obs, step):  # reads the observation: not open loop
        calls.append(obs.shape)
        return torch.zeros(env.num_envs)

    fly_episode(env, wings, seed=7, record=False)
    assert calls[0] == (6, 36) and len(calls) == 264  # (0.6 + 0.5) s x 240 Hz, one call per step


@pytest.mark.parametrize("fast", [False, True])
def test_both_paths_raise_on_a_non_finite_state_with_its_env(fast):
    env = FlySquirrelVecEnv(BASE, seed=5)
    nan_wind = torch.zeros(6, 3)
    nan_wind[1, 0] = float("nan")  # env 1 flies into a non-finite air velocity
    env.wind_at = lambda step: nan_wind
    with pytest.raises(SimulationError, match=r"env ids \[1\]"):
        fly_episode(env, fixed_wings("open", env), seed=7, record=False, fast=fast)


def test_evaluate_blocks_of_open_loop_controllers_take_the_fast_path_bit_for_bit(monkeypatch):
    import flysquirrel.eval.evaluate as ev
    from flysquirrel.eval.controllers import fixed_factory, schedule_factory

    factories = {"after-b": fixed_factory("after-b"), "open": fixed_factory("open"),
                 "replay": schedule_factory(np.linspace(0.0, 1.0, 240))}  # a window block beside a table block
    calls = []

    def fly(*args, **kw):
        calls.append(kw.get("fast", True))
        return fly_episode(*args, **kw)

    monkeypatch.setattr(ev, "fly_episode", fly)
    fast = ev.fly_blocks(factories, duration_s=0.5, episodes=3, seed=2)
    monkeypatch.setattr(ev, "fly_episode", lambda *a, **kw: fly_episode(*a, **kw, fast=False))
    slow = ev.fly_blocks(factories, duration_s=0.5, episodes=3, seed=2)
    assert calls == [True]
    for name in factories:
        _assert_same(slow[name], fast[name])


def test_a_compiled_env_keeps_its_compiled_step(monkeypatch):
    # FlySquirrelVecEnv(compile=True) flies its own compiled step one step per call, not an eager chunk;
    # the compiled step is stubbed by the eager one under the compiled step's name (no compilation here)
    env = FlySquirrelVecEnv(BASE, seed=5)
    eager = env._step_fn
    calls = []

    def compiled_step(*args):
        calls.append(1)
        return eager(*args)

    env._step_fn = compiled_step
    fly_episode(env, fixed_wings("open", env), seed=7, record=False)
    assert len(calls) == 264
