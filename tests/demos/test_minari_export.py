"""`flysquirrel demos export --minari`: the demo file as a Minari dataset, loaded back with minari.load_dataset."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from flysquirrel.cli import main
from flysquirrel.config import EnvConfig
from flysquirrel.demos.dataset import DemoTrajectory, write_demos
from flysquirrel.env import STATE_DIM, FlySquirrelEnv
from flysquirrel.errors import ConfigError, DataError

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# T = 1.0 s: the episode is t_end = T + 0.5 s rest = 1.5 s = 360 steps at 240 Hz
END_STEP = 360


def _trajectory(flight: str, copy: int, first: int, last: int) -> DemoTrajectory:
    """Samples at steps first..last; state row = 1000 copy + step + column / 100, a_t = step / 1000."""
    step = np.arange(first, last + 1)
    k = len(step)
    state = 1000.0 * copy + step[:, None] + np.arange(STATE_DIM)[None, :] / 100.0
    state[:, 6:9] = (0.0, 0.0, 1.0)  # level: gravity along body z, inside the observation box
    state[:, 9:11] = (0.1, -0.1)  # pitch_ref, force_ref inside their bounds
    state[:, 11] = np.concatenate(([step[0]], step[:-1])) / 1000.0  # a_{t-1}, in [0, 1]
    return DemoTrajectory(flight=flight, copy=copy, duration_s=1.0, timestamp_s=step / 240.0, state=state,
                          pos_w=np.zeros((k, 3)), quat_wb=np.tile([1.0, 0, 0, 0], (k, 1)), action=step / 1000.0,
                          reward=step / 10.0)


@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    """Two flights of T = 1.0 s: f1 recorded to the episode's end (copies 0, 1), f2 a take cut short."""
    path = tmp_path_factory.mktemp("minari") / "demos.h5"
    trajs = [_trajectory("T1.0_f1", 0, 0, END_STEP), _trajectory("T1.0_f1", 1, 0, END_STEP),
             _trajectory("T1.0_f2", 0, 100, 140)]
    write_demos(path, trajs, noise={}, seed=0, sources={}, diff="central")
    return path


def test_export_loads_back_with_minari(demo_file, tmp_path, monkeypatch):
    minari = pytest.importorskip("minari", reason="minari is an optional extra: pip install -e '.[minari]'")
    from flysquirrel.demos.minari_export import export_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "root"))
    out = export_minari(demo_file, "flysquirrel/pilots-v0")
    # demos (file order T1.0_f1_000, T1.0_f1_001, T1.0_f2_000) of 361, 361, 41 samples: 360 + 360 + 40 steps
    assert out["episodes"] == 3 and out["steps"] == 760
    ds = minari.load_dataset("flysquirrel/pilots-v0")
    assert ds.total_episodes == 3 and ds.total_steps == 760
    env = FlySquirrelEnv(EnvConfig(num_envs=1, durations_s=(1.0,), randomize_coefs=False))
    assert ds.observation_space == env.observation_space and ds.action_space == env.action_space
    first, copy, cut = ds[0], ds[1], ds[2]
    assert first.observations.shape == (361, 36) and first.actions.shape == (360, 1) and len(first) == 360
    # obs_t = (s_{t-2}, s_{t-1}, s_t): t = 0 is s_0 three times; t = 5 is s_3, s_4, s_5 (column 0 = step)
    assert first.observations[0, 0::STATE_DIM].tolist() == [0.0, 0.0, 0.0]
    assert first.observations[5, 0::STATE_DIM].tolist() == [3.0, 4.0, 5.0]
    assert first.observations[5, 12 + 4] == pytest.approx(4.04)  # s_4, column 4
    assert copy.observations[1, 0::STATE_DIM].tolist() == [1000.0, 1000.0, 1001.0]
    assert all(env.observation_space.contains(o) for ep in (first, copy, cut) for o in ep.observations)
    # a_t = step / 1000 and r_t = step / 10 of steps 0..359 (the last sample's action has no next observation)
    np.testing.assert_allclose(first.actions[:, 0], np.arange(360) / 1000.0, rtol=1e-6)
    np.testing.assert_allclose(first.rewards, np.arange(360) / 10.0, rtol=1e-6)
    # the full take's last sample is step 360 = the episode's end: terminated; the cut take is truncated
    assert first.terminations[-1] and not first.truncations.any() and first.terminations.sum() == 1
    assert cut.truncations[-1] and not cut.terminations.any() and cut.truncations.sum() == 1
    assert cut.infos["timestamp_s"][0] == pytest.approx(100 / 240.0) and len(cut.infos["timestamp_s"]) == 41
    meta = list(ds.storage.get_episode_metadata([0, 1, 2]))
    assert [(m["flight"], m["copy"], m["demo"]) for m in meta] == [
        ("T1.0_f1", 0, "demo_0"), ("T1.0_f1", 1, "demo_1"), ("T1.0_f2", 0, "demo_2")]
    # the file's masks: one of the two flights held out, with all its copies
    assert meta[0]["split"] == meta[1]["split"] != meta[2]["split"] and {m["split"] for m in meta} == {"train", "valid"}
    # the env spec: FlySquirrel-v0 with the file's env_kwargs; the recovered env flies the recordings' duration
    recovered = ds.recover_environment()
    assert type(recovered.unwrapped).__name__ == "SideViewEnv" and recovered.unwrapped.vec.cfg.durations_s == (1.0,)
    assert recovered.observation_space == ds.observation_space and recovered.action_space == ds.action_space
    obs, _ = recovered.reset(seed=0)
    obs, reward, terminated, truncated, _ = recovered.step(ds[0].actions[0])
    assert obs.shape == (36,) and np.isfinite(reward) and not (terminated or truncated)
    assert int(recovered.unwrapped.vec.model.num_steps[0]) == END_STEP  # the episode the recordings end with
    info = ds.storage.metadata["flysquirrel"]
    assert info["schema"] == "flysquirrel.demos/2" and info["env_args"]["env_kwargs"]["durations_s"] == [1.0]

    # refuses to overwrite; --force replaces it whole; no staging folder is left behind
    with pytest.raises(DataError, match="already exists; pass --force"):
        export_minari(demo_file, "flysquirrel/pilots-v0")
    root = tmp_path / "other"
    argv = ["demos", "export", "--data", str(demo_file), "--minari", "pilots-v1", "--root", str(root)]
    assert main(argv) == 0
    assert main([*argv, "--force"]) == 0
    assert sorted(p.name for p in root.iterdir()) == ["pilots-v1"]
    assert minari.load_dataset("flysquirrel/pilots-v0").total_episodes == 3  # the env var's root, untouched
    with pytest.raises(ConfigError, match="not a Minari dataset id"):
        export_minari(demo_file, "no version")


def test_no_masks_no_split(tmp_path, monkeypatch):
    minari = pytest.importorskip("minari", reason="minari is an optional extra: pip install -e '.[minari]'")
    from flysquirrel.demos.minari_export import export_minari

    # one flight: holding it out would leave nothing to train on, so the file has no masks
    write_demos(tmp_path / "d.h5", [_trajectory("T1.0_f1", 0, 0, 10)], noise={}, seed=0, sources={}, diff="central")
    export_minari(tmp_path / "d.h5", "one-v0", root=tmp_path / "root")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "root"))
    (meta,) = minari.load_dataset("one-v0").storage.get_episode_metadata([0])
    assert meta["split"] == "none" and meta["total_steps"] == 10


def test_missing_minari_is_one_line(demo_file, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "minari", None)  # import minari -> ImportError
    assert main(["demos", "export", "--data", str(demo_file), "--minari", "x-v0", "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "minari is not installed; pip install -e '.[minari]'" in err
