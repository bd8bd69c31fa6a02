"""The demo file in robomimic's layout (schema flysquirrel.demos/2): keys, masks = pretraining's split, rewards =
the env's, schema 1 refused in one line, and robomimic's own SequenceDataset reading it (when installed)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import torch

from flysquirrel.cli import main
from flysquirrel.config import EnvConfig, RewardConfig, get_preset
from flysquirrel.demos.augment import dense_rewards
from flysquirrel.demos.dataset import (
    OBS_COLUMNS,
    OBS_GROUPS,
    SCHEMA,
    DemoTrajectory,
    load_windows,
    read_masks,
    read_originals,
    read_trajectories,
    split_flights,
    write_demos,
)
from flysquirrel.env import STATE_DIM, STATE_NAMES, FlySquirrelVecEnv
from flysquirrel.errors import DataError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _trajectory(flight: str, copy: int, k: int, duration_s: float = 2.0) -> DemoTrajectory:
    # state row t = 100 * copy + t + column / 100: each sample says where it came from
    state = 100.0 * copy + np.arange(k)[:, None] + np.arange(STATE_DIM)[None, :] / 100.0
    return DemoTrajectory(flight=flight, copy=copy, duration_s=duration_s, timestamp_s=np.arange(k) / 240.0,
                          state=state, pos_w=np.arange(3 * k).reshape(k, 3) / 10.0,
                          quat_wb=np.tile([1.0, 0.0, 0.0, 0.0], (k, 1)),
                          action=np.linspace(0.0, 1.0, k), reward=np.arange(k) - 0.5)


def _write(path, trajectories) -> None:
    write_demos(path, trajectories, noise={}, seed=0, sources={}, diff="central")


def test_obs_groups_are_the_state_in_order():
    # vel_b -> vel_b_x, vel_b_y, vel_b_z; pitch_ref -> pitch_ref: the groups tile STATE_NAMES
    names = [n for key, width in OBS_GROUPS
             for n in ([key] if width == 1 else [f"{key}_{axis}" for axis in "xyz"[:width]])]
    assert names == list(STATE_NAMES)
    assert OBS_COLUMNS["gravity_b"] == slice(6, 9) and OBS_COLUMNS["prev_action"] == slice(11, 12)


def test_write_demos_writes_robomimics_keys(tmp_path):
    # given out of order: demo_<k> follows the labels T2.0_f1_000 < T2.0_f1_001 < T2.0_f2_000 < T2.3_f1_000
    trajs = [_trajectory("T2.3_f1", 0, 3, 2.3), _trajectory("T2.0_f2", 0, 5), _trajectory("T2.0_f1", 1, 4),
             _trajectory("T2.0_f1", 0, 4)]
    _write(tmp_path / "d.h5", trajs)
    with h5py.File(tmp_path / "d.h5") as f:
        data = f["data"]
        assert data.attrs["schema"] == SCHEMA and data.attrs["total"] == 3 + 5 + 4 + 4
        assert [(data[f"demo_{k}"].attrs["flight"], data[f"demo_{k}"].attrs["copy"]) for k in range(4)] == [
            ("T2.0_f1", 0), ("T2.0_f1", 1), ("T2.0_f2", 0), ("T2.3_f1", 0)]
        env_args = json.loads(data.attrs["env_args"])
        assert set(env_args) == {"env_name", "type", "env_kwargs"}
        assert env_args["env_kwargs"]["durations_s"] == [2.0, 2.3]
        assert env_args["env_kwargs"]["reward"] == {"speed_at_b": 5.0, "speed_decrease": 10.0,
                                                    "action_rate": 0.275, "form": "dense"}
        g = data["demo_1"]  # T2.0_f1 copy 1, 4 samples: row t = 100 + t + column / 100
        assert g.attrs["num_samples"] == 4 and g.attrs["duration_s"] == 2.0
        np.testing.assert_allclose(g["obs/ang_vel_b"][2], [102.03, 102.04, 102.05], rtol=1e-6)
        np.testing.assert_allclose(g["obs/prev_action"][:, 0], 100.11 + np.arange(4), rtol=1e-6)
        np.testing.assert_allclose(g["obs/pos_w"][1], [0.3, 0.4, 0.5], rtol=1e-6)
        # next_obs: one sample later, the last repeated
        assert np.array_equal(g["next_obs/vel_b"][...], g["obs/vel_b"][...][[1, 2, 3, 3]])
        assert g["actions"].shape == (4, 1) and g["actions"].dtype == np.float32
        np.testing.assert_allclose(g["actions"][:, 0], [0, 1 / 3, 2 / 3, 1], rtol=1e-6)
        assert g["rewards"][...].tolist() == [-0.5, 0.5, 1.5, 2.5] and g["dones"][...].tolist() == [0, 0, 0, 1]
        assert g["dones"].dtype == np.int64
    # the readers give back what was written
    back = dict(read_trajectories(tmp_path / "d.h5"))
    assert back["demo_1"].label == "T2.0_f1_001"
    np.testing.assert_allclose(back["demo_1"].state, trajs[2].state, rtol=1e-6)
    # T2.0: flights f1 (2 demos) and f2; T2.3: f1 alone, so it is held out and T2.0 keeps one training flight
    masks = read_masks(tmp_path / "d.h5")
    train, val = split_flights(["T2.0_f1", "T2.0_f2", "T2.3_f1"], [2.0, 2.0, 2.3], val_per_duration=1, seed=0)
    want = {"train": [k for k in ("demo_0", "demo_1", "demo_2") if back[k].flight in train],
            "valid": [k for k in ("demo_0", "demo_1", "demo_2", "demo_3") if back[k].flight in val]}
    assert masks == want and "demo_3" in masks["valid"]
    # one flight per duration: holding one out leaves nothing to train on, so no masks
    _write(tmp_path / "one.h5", [_trajectory("T2.0_f1", 0, 3), _trajectory("T2.3_f1", 0, 3, 2.3)])
    assert read_masks(tmp_path / "one.h5") == {}


@pytest.mark.parametrize("preset", ["smoke", "default", "paper"])
def test_masks_are_the_split_pretraining_uses(tmp_path, preset):
    """pretrain's split_flights (seed, val_per_duration of each preset) and the file's masks agree."""
    trajs = [_trajectory(f"T{d}_f{i}", c, 3, d) for d in (2.0, 2.3, 2.6) for i in (1, 2, 3) for c in range(3)]
    _write(tmp_path / "d.h5", trajs)
    cfg = get_preset(preset).pretrain
    ds = load_windows(tmp_path / "d.h5")
    train, val = split_flights(ds.flights, ds.durations_s, val_per_duration=cfg.val_per_duration, seed=cfg.seed)
    flight_of = {key: tr.flight for key, tr in read_trajectories(tmp_path / "d.h5")}
    masks = read_masks(tmp_path / "d.h5")
    assert sorted({flight_of[k] for k in masks["train"]}) == train
    assert sorted({flight_of[k] for k in masks["valid"]}) == val and len(val) == 3
    assert len(masks["train"]) == 6 * 3 and len(masks["valid"]) == 3 * 3  # every copy of a flight on its side
    # the windows pretraining validates on are exactly those of the valid demos
    val_windows = ds.subset(val)
    assert {ds.trajectories[i] for i in val_windows.trajectory_index.unique().tolist()} == set(masks["valid"])


def test_schema_1_file_is_refused_in_one_line(tmp_path, capsys):
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:  # what schema 1 wrote: /data/<flight>_<copy>/obs/state
        f.create_group("data").attrs.update({"schema": "flysquirrel.demos/1", "fps": 240.0, "num_trajectories": 1})
        f["data/T2.0_f1_000/obs/state"] = np.zeros((4, 12), np.float32)
    for reader in (load_windows, read_originals, read_trajectories):
        with pytest.raises(DataError, match=r"re-run `flysquirrel demos generate` or `flysquirrel demos augment`"):
            reader(old)
    assert main(["demos", "show", "--data", str(old), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "'flysquirrel.demos/1'" in err and str(old) in err


def test_dense_rewards_hand_example():
    # u = 0, 1, 3, 4 m/s, B at step 2; a = 0, 0, 1, 1 with a_{t-1} = 0, 0, 0, 1
    #   r_0 = 5 (1 - 0) = 5;  r_1 = 5 (3 - 1) = 10  (accelerating: steps 0, 1 < 2)
    #   r_2 = 10 (3 - 4) - 0.275 |1 - 0| = -10.275;  r_3 = 0 (no u_4) - 0 = 0
    r = dense_rewards(np.array([0.0, 1.0, 3.0, 4.0]), np.array([0.0, 0.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]),
                      np.arange(4), step_at_b=2)
    np.testing.assert_allclose(r, [5.0, 10.0, -10.275, 0.0], atol=1e-12)
    # other weights
    r = dense_rewards(np.array([0.0, 1.0]), np.zeros(2), np.zeros(2), np.array([7, 8]), step_at_b=0,
                      reward=RewardConfig(speed_decrease=2.0))
    np.testing.assert_allclose(r, [-2.0, 0.0])  # after B: 2 (0 - 1); last: 0


def test_dense_rewards_equal_the_envs():
    """Fed the env's own forward speeds, steps and actions, `dense_rewards` gives the env's step rewards."""
    env = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(1.0,), randomize_coefs=False))
    env.reset()
    n = int(env.model.num_steps[0])
    step_at_b = int(env.model.step_at_b[0])
    wings = np.clip((np.arange(n) - (step_at_b - 40)) / 30.0, 0.0, 1.0)  # opens over 30 steps, before B
    speeds, rewards = [float(env.fs.vehicle.vel_w[0, 0])], []
    for a in wings:
        _, reward, _, _, info = env.step(torch.tensor([a]))
        # at the last step the env has reset; its final speed is v_E (the episode metrics)
        done = "final_info" in info
        speeds.append(float(info["final_info"]["flysquirrel"]["v_E"][0] if done else env.fs.vehicle.vel_w[0, 0]))
        rewards.append(float(reward[0]))
    assert done and len(speeds) == n + 1
    prev = np.concatenate(([0.0], wings[:-1]))  # the env's a_{-1} = 0
    mine = dense_rewards(np.array(speeds), np.append(wings, wings[-1]), np.append(prev, wings[-1]),
                         np.arange(n + 1), step_at_b=step_at_b)
    np.testing.assert_allclose(mine[:n], rewards, atol=2e-6)  # float32 env
    assert mine[n] == 0.0  # the last sample: no next speed, no action change
    assert abs(wings[:step_at_b].mean()) > 0.1  # the test does exercise the action-rate term before B


def test_robomimic_sequence_dataset_reads_the_windows(tmp_path):
    """robomimic's SequenceDataset with frame_stack=3 gives exactly load_windows' windows and actions."""
    pytest.importorskip("robomimic", reason="robomimic is an optional extra: pip install -e '.[robomimic]'")
    import robomimic.utils.obs_utils as obs_utils
    from robomimic.utils.dataset import SequenceDataset

    trajs = [_trajectory(f"T2.0_f{i}", c, 3 + i + c, 2.0) for i in (1, 2) for c in range(2)]
    _write(tmp_path / "d.h5", trajs)
    keys = [key for key, _ in OBS_GROUPS]
    obs_utils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": keys + ["pos_w", "quat_wb"]}})
    ds = load_windows(tmp_path / "d.h5")
    seq = SequenceDataset(hdf5_path=str(tmp_path / "d.h5"), obs_keys=keys, dataset_keys=("actions", "rewards", "dones"),
                          frame_stack=3, seq_length=1, pad_frame_stack=True, pad_seq_length=True,
                          hdf5_cache_mode="low_dim", load_next_obs=True)
    assert len(seq) == len(ds) == sum(3 + i + c for i in (1, 2) for c in range(2))
    for i in range(len(seq)):
        item = seq[i]
        window = np.concatenate([item["obs"][k] for k in keys], axis=-1)  # (3, 12): s_{t-2}, s_{t-1}, s_t
        assert np.array_equal(window, ds.windows[i].numpy())
        assert item["actions"].shape == (3, 1) and item["actions"][-1, 0] == ds.actions[i].item()
        assert item["next_obs"]["vel_b"].shape == (3, 3)
    # the filter keys: T2.0_f1 or f2 held out, with both its copies
    train = SequenceDataset(hdf5_path=str(tmp_path / "d.h5"), obs_keys=keys, dataset_keys=("actions",),
                            frame_stack=3, hdf5_cache_mode=None, filter_by_attribute="train", load_next_obs=False)
    _, val = split_flights(ds.flights, ds.durations_s, val_per_duration=1, seed=0)
    assert len(train) == len(ds) - len(ds.subset(val)) and train.n_demos == 2
