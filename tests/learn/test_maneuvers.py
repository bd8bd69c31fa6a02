"""The maneuver family (EnvConfig.maneuvers, the generalist's task): the draws, the observation, exact resume,
and the paper's env untouched when the option is off."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from flysquirrel.config import EnvConfig, ManeuverConfig, TrajectoryConfig
from flysquirrel.env import STATE_DIM, FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.sim.trajectory import reference_times
from flysquirrel.tasks.family import MANEUVER_NAMES

pytestmark = pytest.mark.usefixtures("one_torch_thread")
FAMILY = ManeuverConfig()
SHORT = ManeuverConfig(duration_range_s=(0.8, 1.2), duration_steps=3)
"""Short maneuvers (with REST) for the tests that fly through episode ends: 216-312 steps instead of 552-840."""
REST = TrajectoryConfig(rest_s=0.1)


def family_env(n: int = 64, seed: int = 0, **kw) -> FlySquirrelVecEnv:
    return FlySquirrelVecEnv(EnvConfig(num_envs=n, maneuvers=FAMILY, **kw), seed=seed)


def test_the_grid():
    # 13 durations every 0.1 s, 7 pitches every 5 deg; reference r = i_T * 7 + i_pitch
    assert FAMILY.durations_s == tuple(round(1.8 + 0.1 * i, 9) for i in range(13))
    assert FAMILY.decel_pitches_deg == (50.0, 55.0, 60.0, 65.0, 70.0, 75.0, 80.0)
    assert len(FAMILY.references) == 91 and FAMILY.references[7 * 2 + 4] == (2.0, 70.0)
    with pytest.raises(ConfigError, match="mass_scale_range"):
        ManeuverConfig(mass_scale_range=(1.1, 0.9))
    with pytest.raises(ConfigError, match="exclude"):
        EnvConfig(num_envs=2, maneuvers=FAMILY, gust_peak_m_s=(1.0, -1.0))


def test_draws_lie_in_their_ranges_and_are_deterministic_per_seed():
    env = family_env(n=512)
    env.reset(seed=3)
    m = env.maneuver
    assert m.ref_idx.min() >= 0 and m.ref_idx.max() < 91
    assert len(set(m.ref_idx.tolist())) > 80  # 512 uniform draws over 91 cells miss ~0.3 of them on average
    assert float(m.mass_scale.min()) >= 0.9 and float(m.mass_scale.max()) <= 1.1
    assert float(m.servo_rate_scale.min()) >= 0.7 and float(m.servo_rate_scale.max()) <= 1.3
    assert float(m.gust_peak_m_s.abs().max()) <= 2.0
    assert (m.gust_peak_m_s < 0).any() and (m.gust_peak_m_s > 0).any()  # head and tail wind
    # the physics of each env follows its draw; the controller keeps the nominal mass
    torch.testing.assert_close(env.model.dyn.mass_kg, env.flight.vehicle.mass_kg * m.mass_scale)
    assert env.model.ctrl is env._nominal_model.ctrl
    # the same seed draws the same maneuvers, another seed others
    again = family_env(n=512, seed=99)
    again.reset(seed=3)
    for f in dataclasses.fields(m):
        assert torch.equal(getattr(m, f.name), getattr(again.maneuver, f.name))
    again.reset(seed=4)
    assert not torch.equal(m.mass_scale, again.maneuver.mass_scale)


def test_blocks_share_draws_like_the_coefficients():
    env = family_env(n=12, coef_repeat=3)  # env i gets draw i % 4
    env.reset(seed=0)
    for f in dataclasses.fields(env.maneuver):
        x = getattr(env.maneuver, f.name)
        assert torch.equal(x[:4], x[4:8]) and torch.equal(x[:4], x[8:])
    assert torch.equal(env.coef_scale[:4], env.coef_scale[8:])


def test_the_reference_in_the_observation():
    env = family_env(n=8)
    obs, _ = env.reset(seed=1)
    assert env.state_dim == STATE_DIM + len(MANEUVER_NAMES) == 15 and obs.shape == (8, 45)
    assert env.single_observation_space.shape == (45,)
    s = obs.reshape(8, 3, 15)[:, -1]
    refs = [FAMILY.references[i] for i in env.maneuver.ref_idx.tolist()]
    t_b = [reference_times(dataclasses.replace(env.cfg.trajectory, duration_s=d, decel_pitch_deg=p)).t_b
           for d, p in refs]
    torch.testing.assert_close(s[:, 12], -torch.tensor(t_b))  # t - t_B at t = 0
    torch.testing.assert_close(s[:, 13], torch.tensor([d for d, _ in refs]))
    torch.testing.assert_close(s[:, 14], torch.tensor([math.radians(p) for _, p in refs]))
    # the pitch reference peaks at each env's own peak pitch; state B is each env's own
    assert torch.equal(env.step_at_b, env.model.step_at_b[env.maneuver.ref_idx])
    for _ in range(int(env.step_at_b.max())):
        obs, *_ = env.step(torch.zeros(8))
    s = obs.reshape(8, 3, 15)[:, -1]
    assert (s[:, 12] >= -1e-6).all()  # every env is at or past its B
    blind = FlySquirrelVecEnv(EnvConfig(num_envs=8, maneuvers=dataclasses.replace(FAMILY, observe_reference=False)))
    assert blind.reset(seed=1)[0].shape == (8, 36)


def test_episodes_redraw_their_maneuver_and_report_the_finished_one():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=4, maneuvers=SHORT, trajectory=REST, randomize_coefs=False))
    env.reset(seed=2)
    first = env.maneuver
    ended = None
    for _ in range(int(env.end_step.max())):
        _, _, term, _, info = env.step(torch.zeros(4))
        if "final_info" in info and ended is None:
            ended, done = info["final_info"]["maneuver"], info["final_info"]["_flysquirrel"]
    assert torch.equal(ended.ref_idx[done], first.ref_idx[done])
    changed = env.maneuver.ref_idx != first.ref_idx
    assert changed.any()  # 4 new draws over 21 references


def test_exact_resume_from_the_state_dict():
    cfg = EnvConfig(num_envs=6, maneuvers=SHORT, trajectory=REST)
    a = FlySquirrelVecEnv(cfg, seed=5)
    a.reset(seed=5)
    for _ in range(250):  # past the first episode ends (0.8-1.2 s + 0.1 s rest = 216-312 steps)
        a.step(torch.full((6,), 0.5))
    state = dict(a.state_dict())
    b = FlySquirrelVecEnv(cfg, seed=123)
    b.load_state_dict(state)
    for _ in range(250):
        oa, ra, *_ = a.step(torch.full((6,), 1.0))
        ob, rb, *_ = b.step(torch.full((6,), 1.0))
    assert torch.equal(oa, ob) and torch.equal(ra, rb)


def test_off_is_the_paper_env_and_a_one_point_family_flies_it_bit_for_bit():
    # the family draws from its own generator: the lift/drag draws of a seed do not change
    point = ManeuverConfig(duration_range_s=(1.0, 1.0), duration_steps=1, decel_pitch_range_deg=(70.0, 70.0),
                           decel_pitch_steps=1, gust_peak_max_m_s=0.0, mass_scale_range=(1.0, 1.0),
                           servo_rate_scale_range=(1.0, 1.0), observe_reference=False)
    paper = FlySquirrelVecEnv(EnvConfig(num_envs=4, durations_s=(1.0,), trajectory=REST), seed=3)
    one = FlySquirrelVecEnv(EnvConfig(num_envs=4, maneuvers=point, trajectory=REST), seed=3)
    assert paper.state_dim == STATE_DIM and "maneuver" not in paper.state_dict()
    oa, _ = paper.reset(seed=5)
    ob, _ = one.reset(seed=5)
    assert torch.equal(oa, ob) and torch.equal(paper.coef_scale, one.coef_scale)
    for k in range(int(paper.end_step.max()) + 20):  # through the autoreset
        action = torch.full((4,), float(k > 150))
        ra, rb = paper.step(action), one.step(action)
        assert torch.equal(ra[0], rb[0]) and torch.equal(ra[1], rb[1]), k
    # compile=True is no longer refused for the family (issue 18): tests/test_tasks.py checks the compiled family
    # step against the eager one
