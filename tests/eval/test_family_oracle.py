"""The per-maneuver oracle of the maneuver family (eval.oracle.search_family) and the schedules timed on each
maneuver's own reference (relative_wings)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrajectoryConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.eval.oracle import search_family
from flysquirrel.rollout import NEVER, fly_episode, fly_relative, relative_wings, step_at_d_table

pytestmark = pytest.mark.usefixtures("one_torch_thread")
FLIGHT = FlightConfig()
SHORT = ManeuverConfig(duration_range_s=(0.8, 1.2), duration_steps=3, decel_pitch_range_deg=(60.0, 80.0),
                       decel_pitch_steps=3)
"""A smaller family of short maneuvers for speed (T 0.8-1.2 s, 60-80 deg; with REST ~260 steps instead of
~700), with the full disturbances."""
REST = TrajectoryConfig(rest_s=0.1)


def test_relative_wings_open_and_close_on_each_envs_own_reference():
    env = FlySquirrelVecEnv(EnvConfig(num_envs=3, maneuvers=SHORT, randomize_coefs=False))
    env.reset(seed=0)
    b, d = env.step_at_b.clone(), step_at_d_table(env.model)[env.maneuver.ref_idx]
    ctrl = relative_wings(env, torch.tensor([0, -10, NEVER]), torch.tensor([NEVER, 5, NEVER]))
    for k in (0, int(b.min()) - 11, int(b.max()), int(d.max()) + 6):
        a = ctrl(None, torch.full((3,), k))
        expect = [float(k >= b[0]), float(b[1] - 10 <= k < d[1] + 5), 0.0]
        assert a.tolist() == expect, k


def test_the_oracle_is_never_below_the_best_fixed_schedule_on_its_own_maneuver():
    found = search_family(SHORT, episodes=4, seed=7, flight=FLIGHT, open_window_s=(-0.1, 0.0), coarse=4,
                          trajectory=REST)
    fixed, oracle = found["fixed"], found["oracle"]
    r_fixed, r_oracle = np.asarray(fixed["returns"]), np.asarray(oracle["returns"])
    # a max over a superset of the same flights: every maneuver, exactly
    assert (r_oracle >= r_fixed).all()
    assert fixed["return"]["mean"] == pytest.approx(r_fixed.mean())
    assert fixed["return"]["mean"] == pytest.approx(max(c["return_mean"] for c in fixed["candidates"]))
    assert -0.1 <= fixed["open_rel_b_s"] <= 0.0
    assert len(oracle["open_rel_b_steps"]) == len(oracle["close_rel_d_steps"]) == 4
    assert set(found["maneuvers"]) == {"duration_s", "decel_pitch_deg", "mass_scale", "servo_rate_scale",
                                       "gust_peak_m_s", "k_L", "k_D"}
    assert set(found["maneuvers"]["duration_s"]) <= set(SHORT.durations_s)
    # replayed in another batch (other block sizes), the oracle's schedules fly the same returns
    env_cfg = EnvConfig(num_envs=4, maneuvers=SHORT, trajectory=REST)
    opens = np.stack([oracle["open_rel_b_steps"], [fixed["open_rel_b_steps"]] * 4])
    closes = np.stack([[NEVER if c is None else c for c in oracle["close_rel_d_steps"]], [NEVER] * 4])
    replay = fly_relative(opens, closes, env_cfg=env_cfg, seed=7, flight=FLIGHT)
    np.testing.assert_allclose(replay[0], r_oracle, rtol=0, atol=1e-4)
    np.testing.assert_allclose(replay[1], r_fixed, rtol=0, atol=1e-4)


def test_fly_relative_blocks_meet_the_same_maneuvers():
    # the same schedule in two blocks: the same flights (the draws repeat per block, coef_repeat)
    env_cfg = EnvConfig(num_envs=3, maneuvers=SHORT, trajectory=REST)
    r = fly_relative(np.zeros((2, 3), dtype=np.int64), np.full((2, 3), NEVER), env_cfg=env_cfg, seed=1,
                     flight=FLIGHT)
    assert np.array_equal(r[0], r[1])
    # and a one-block batch flies them too (episode return of the env's own rollout)
    env = FlySquirrelVecEnv(env_cfg, FLIGHT, seed=1)
    m, _ = fly_episode(env, relative_wings(env, torch.zeros(3, dtype=torch.long), torch.full((3,), NEVER)), seed=1,
                       record=False)
    np.testing.assert_allclose(m.episode_return, r[0], rtol=0, atol=1e-4)


def test_the_generalist_table_and_its_out_folder(tmp_path):
    import json

    from flysquirrel.experiments.generalist import ROWS, run_generalist, write_generalist
    from flysquirrel.learn.policy import WingPolicy, build_actor_mlp
    from flysquirrel.learn.vae import TransformerVae

    torch.manual_seed(0)
    policy = WingPolicy(mode="residual", c_aux=1.0, mlp=build_actor_mlp((8,), "elu", 45), obs_mean=torch.zeros(45),
                        obs_std=torch.ones(45), obs_eps=1e-2, base=TransformerVae(), hidden_dims=(8,), state_dim=15)
    tiny = ManeuverConfig(duration_range_s=(0.8, 0.8), duration_steps=1, decel_pitch_range_deg=(60.0, 80.0),
                          decel_pitch_steps=2)  # the shortest flights: this test flies 5 batches and 2 policies
    table = run_generalist(policy, episodes=2, seed=1, flight=FLIGHT, maneuvers=tiny, coarse=6,
                           open_window_s=(-0.05, 0.0), trajectory=REST)
    data = table["data"]
    assert list(data["controllers"]) == list(ROWS) and len(table["rows"]) == len(ROWS)
    per = {k: np.asarray(v["return"]) for k, v in data["per_episode"].items()}
    # flown side by side with the other rows, the oracle's schedules fly the returns the search found
    assert data["oracle_replay_max_abs_diff"] < 1e-3
    assert (per["oracle"] >= per["best fixed"] - 1e-3).all()
    share = data["controllers"]["oracle"]["oracle_share_pct"]["return"]
    assert share == pytest.approx(100.0)
    assert data["controllers"]["nominal"]["oracle_share_pct"]["return"] == pytest.approx(0.0, abs=1e-9)
    diff = data["controllers"]["generalist"]["vs_best_fixed"]["return"]
    assert diff["mean"] == pytest.approx(float((per["generalist"] - per["best fixed"]).mean()), abs=1e-5)
    files = write_generalist(table, tmp_path / "gen")
    assert sorted(p.name for p in (tmp_path / "gen").iterdir()) == ["generalist.png", "results.json", "table.md"]
    assert json.loads((tmp_path / "gen" / "results.json").read_text())["title"] == table["title"]
    md = (tmp_path / "gen" / "table.md").read_text()
    assert md.count("\n| ") == len(ROWS) + 1 and "oracle (per maneuver)" in md
    assert (tmp_path / "gen" / "generalist.png").read_bytes()[:4] == b"\x89PNG"
    # replaced as a whole: nothing of the old folder is left, no temp folder either
    (tmp_path / "gen" / "stale.txt").write_text("old")
    write_generalist(table, tmp_path / "gen")
    assert not (tmp_path / "gen" / "stale.txt").exists() and len(files) == 3
    assert [p.name for p in tmp_path.iterdir()] == ["gen"]
