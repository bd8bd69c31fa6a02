"""sim.multistep: K control steps per call against one step per call.

Eager, a chunk of K steps is the same arithmetic as K calls of the step: equal bit for bit (torch.equal).
Compiled (slow, `make test-slow`: each K compiles for 1-3 min on 2 cores), inductor fuses the K steps of a
graph differently from one: the tolerance is the compiled step's own (tests/sim/test_compiled.py, atol =
rtol = 1e-5 on the state; the metrics of a whole episode: 1e-4 m/s, 1e-3 in the return), and one graph
per chunk (no recompilation from the first call's layout to the later chunks').
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from torch._dynamo.utils import counters

from flysquirrel.config import EnvConfig, FlightConfig, SimConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.experiments.calibration.model import PARAMS, CellModel, theta_of
from flysquirrel.rollout import METRICS, fixed_wings, fly_episode, schedule_wings
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn
from flysquirrel.sim.multistep import OpenLoopWings, build_multistep_fn
from flysquirrel.sim.rotation import quat_exp

pytestmark = pytest.mark.usefixtures("one_torch_thread")

N = 5


def _start(model: FlightModel, n: int = N):
    g = torch.Generator().manual_seed(1)
    fs = FlightState.initial(model, torch.arange(n) % 2)
    v = fs.vehicle.replace(vel_w=torch.randn(n, 3, generator=g), quat_wb=quat_exp(0.2 * torch.randn(n, 3, generator=g)))
    fs = FlightState(vehicle=v, ctrl=fs.ctrl, step=fs.step, dur_idx=fs.dur_idx)
    return fs, torch.rand(n, generator=g), 0.8 + 0.4 * torch.rand(n, 2, generator=g), torch.randn(n, 3, generator=g)


def _state(fs: FlightState) -> torch.Tensor:
    v = fs.vehicle
    return torch.cat((v.pos_w, v.vel_w, v.quat_wb, v.ang_vel_b, v.thrust_n, v.wing_opening[:, None], fs.ctrl.chi), -1)


def _one_by_one(model, fs, wing, coef, wind, steps):
    step = build_step_fn(model)
    for _ in range(steps):
        fs, _, _ = step(fs, wing, coef, wind)
    return fs


@pytest.mark.parametrize("k", [1, 3, 12])
def test_eager_multistep_equals_k_single_steps_bit_for_bit(k):
    model = FlightModel.build(FlightConfig(), (0.5, 0.6))
    fs, wing, coef, wind = _start(model)
    multi = build_multistep_fn(model, steps=k)
    out = fs
    for _ in range(24 // k):
        out = multi(out, wing, coef, wind)
    ref = _one_by_one(model, fs, wing, coef, wind, 24 // k * k)
    assert torch.equal(_state(out), _state(ref)) and torch.equal(out.step, ref.step)


def test_open_loop_wings_window_and_table():
    step = torch.tensor([0, 5, 9, 10, 400])
    w = OpenLoopWings(open_at=torch.tensor([0, 5, 10, 0, 0]), close_at=torch.tensor([1, 6, 99, 10, 10**6]))
    assert w(step).tolist() == [1.0, 1.0, 0.0, 0.0, 1.0]  # open_at <= t < close_at
    table = torch.arange(12.0).reshape(2, 6)
    t = OpenLoopWings(open_at=step[:2], close_at=step[:2], table=table)
    assert t(torch.tensor([2, 50])).tolist() == [2.0, 11.0]  # past its end, a table holds its last value
    both = OpenLoopWings.cat([w, OpenLoopWings(open_at=torch.tensor([3]), close_at=torch.tensor([4]))], 500)
    assert both.table is None
    assert both(torch.tensor([0, 5, 9, 10, 400, 3])).tolist() == [1.0, 1.0, 0.0, 0.0, 1.0, 1.0]
    # a window and a table: one table, the window written out over 20 steps, the table held at its last value
    late = OpenLoopWings(open_at=torch.tensor([15]), close_at=torch.tensor([10**6]))
    mixed = OpenLoopWings.cat([late, t], 20)
    assert mixed.table.shape == (3, 20)
    assert mixed(torch.tensor([14, 2, 50])).tolist() == [0.0, 2.0, 11.0]
    assert mixed(torch.tensor([19, 19, 5])).tolist() == [1.0, 5.0, 11.0]


@pytest.mark.parametrize("k", [5, 8])
def test_calibration_cells_are_the_same_for_any_steps_per_call(k):
    flight = FlightConfig(sim=SimConfig(control_hz=120.0))  # half the steps: the same code paths
    theta = np.stack([theta_of(flight), theta_of(flight) * np.linspace(0.9, 1.1, len(PARAMS))])
    one = CellModel(flight, batch_members=2, steps_per_call=1).simulate(theta)
    many = CellModel(flight, batch_members=2, steps_per_call=k).simulate(theta)
    for key in ("cells", "v_B", "v_E"):
        assert np.array_equal(one[key], many[key]), key


# ---------------------------------------------------------------------- compiled (slow)


@pytest.mark.slow
def test_compiled_multistep_equals_eager_in_one_graph():
    # as test_compiled_step_equals_eager_step: float32, mixed durations, per-env (k_L, k_D) and wind
    model = FlightModel.build(FlightConfig(), (0.5, 0.6))
    fs, wing, coef, wind = _start(model)
    multi = build_multistep_fn(model, steps=4, compile=True)
    graphs = counters["stats"]["unique_graphs"]
    out = fs
    for _ in range(15):  # 60 steps
        out = multi(out, wing, coef, wind)
    assert counters["stats"]["unique_graphs"] == graphs + 1
    ref = _one_by_one(model, fs, wing, coef, wind, 60)
    torch.testing.assert_close(_state(out), _state(ref), atol=1e-5, rtol=1e-5)
    assert torch.equal(out.step, ref.step)


@pytest.mark.slow
def test_compiled_rollout_metrics_equal_the_one_step_path():
    # a random 0/1 schedule per env, mixed durations, randomized (k_L, k_D): fly_episode one step per call
    # through env.step against 4 steps per compiled call
    cfg = EnvConfig(num_envs=N, durations_s=(0.5, 0.6))
    sched = np.random.default_rng(0).uniform(0, 1, (N, 200)).round()
    env = FlySquirrelVecEnv(cfg, seed=2)
    slow, _ = fly_episode(env, schedule_wings(sched, env), seed=3, record=False, fast=False)
    env = FlySquirrelVecEnv(cfg, seed=2)
    fast, _ = fly_episode(env, schedule_wings(sched, env), seed=3, record=False, steps_per_call=4, compile=True)
    for k in METRICS:
        atol = 1e-3 if k == "episode_return" else 1e-4
        np.testing.assert_allclose(getattr(fast, k), getattr(slow, k), atol=atol, rtol=0, err_msg=k)


def test_fast_path_leaves_the_env_at_its_last_state():
    env = FlySquirrelVecEnv(dataclasses.replace(EnvConfig(num_envs=2, durations_s=(0.5,))), seed=0)
    fly_episode(env, fixed_wings("after-b", env), seed=0, record=False, steps_per_call=7)
    assert env.fs.step.tolist() == [245, 245]  # 240 steps rounded up to chunks of 7


def test_compile_options_by_device():
    # CPU: the step's C++ wrapper; CUDA: CUDA graphs (chosen by the model's device, nothing CPU-only otherwise)
    from flysquirrel.sim.flight import COMPILE_OPTIONS
    from flysquirrel.sim.multistep import compile_options

    assert compile_options("cpu") == COMPILE_OPTIONS
    assert compile_options("cuda:0") == {"triton.cudagraphs": True}
