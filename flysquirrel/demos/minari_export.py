"""`demos export --minari`: a demo file (schema `dataset.SCHEMA`) as a Minari dataset (Farama's offline-RL format).

These are recordings, not rollouts of the env, so the episodes are built from the file
(`minari.create_dataset_from_buffers`), one per demo, in the file's order (episode i = demo_i):

    observations  (K, 36) float32  the env's observation: (s_{t-2}, s_{t-1}, s_t) flattened, oldest first,
                                   s_0 repeated for t < 2 (`FlySquirrelVecEnv.reset_envs` pads the same way)
    actions       (K-1, 1) float32 a_t; the last sample's action has no next observation and is dropped
    rewards       (K-1,)           the file's rewards (the env's dense reward of each step)
    terminations  (K-1,)           True at the last step when the recording reaches the episode's end
                                   (its last sample is the env's final step, t_end of the reference)
    truncations   (K-1,)           True at the last step otherwise (a take cut short)
    infos         timestamp_s (K,) s since the reference start

The spaces are `FlySquirrelEnv`'s (obs Box (36,), action Box(0, 1, (1,))). The env spec is gymnasium's
`FlySquirrel-v0` (registered by `import flysquirrel`) with the file's env_kwargs (durations_s, history, reward),
so `minari.load_dataset(ID).recover_environment()` makes the env the recordings were scored in: one drone,
numpy, the k_L, k_D randomization of EnvConfig's default on. The metadata's `flysquirrel.env_args` keeps the
file's env_args as they are.
Each episode's metadata holds its flight, copy, duration_s, demo key and split (the file's /mask).

Minari writes into its data root ($MINARI_DATASETS_PATH, else ~/.minari/datasets). The dataset is built in a
hidden staging folder in that root and renamed into place when complete, so a failed export leaves nothing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flysquirrel.config import EnvConfig
from flysquirrel.demos.dataset import FPS, SCHEMA, history_windows, read_env_args, read_masks, read_trajectories
from flysquirrel.env import FlySquirrelEnv
from flysquirrel.errors import ConfigError, DataError, UserError
from flysquirrel.io import disk_full_error, file_sha256, is_disk_full

INSTALL = "pip install -e '.[minari]'"
ID_FORM = "[namespace/]name-v<version>, e.g. flysquirrel/pilots-v0"
# minari's advice on metadata this export has no value for (recordings: no code permalink, no eval env spec)
_QUIET = r"`(code_permalink|author_email|eval_env)` is set to None"


def _minari():
    try:
        import minari
    except ImportError:
        raise UserError(f"minari is not installed; {INSTALL}") from None
    return minari


@contextlib.contextmanager
def _data_root(root: Path) -> Iterator[None]:
    """MINARI_DATASETS_PATH = root inside the block (minari reads it at every call), restored after."""
    old = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def episode_arrays(state: np.ndarray, action: np.ndarray, reward: np.ndarray, *, reaches_end: bool) -> dict:
    """One recording (K samples) as Minari's episode arrays (module docstring); K >= 2."""
    k = state.shape[0]
    last = np.zeros(k - 1, dtype=bool)
    last[-1] = True
    return {
        "observations": history_windows(state).reshape(k, -1).astype(np.float32),  # (K, HISTORY * 12)
        "actions": np.asarray(action[:-1], dtype=np.float32)[:, None],
        "rewards": np.asarray(reward[:-1], dtype=np.float64),
        "terminations": last & reaches_end,
        "truncations": last & (not reaches_end),
    }


def env_spec(env_kwargs: dict):
    """gymnasium's FlySquirrel-v0 spec with the file's env_kwargs (JSON: lists and dicts, as `gym.make` takes them)."""
    import gymnasium

    from flysquirrel import ENV_ID  # importing the package registers it

    return dataclasses.replace(gymnasium.spec(ENV_ID), kwargs=dict(env_kwargs))


def export_minari(data: Path, dataset_id: str, *, root: Path | None = None, force: bool = False) -> dict:
    """Write the demo file `data` as Minari dataset `dataset_id` under `root` (None: Minari's data root);
    refuses an existing dataset unless force. Returns the id, path, episode and step counts."""
    minari = _minari()
    from minari.data_collector import EpisodeBuffer
    from minari.dataset.minari_dataset import parse_dataset_id
    from minari.namespace import create_namespace, list_local_namespaces  # experimental API (minari 0.5)

    try:
        namespace = parse_dataset_id(dataset_id)[0]
    except (ValueError, TypeError):
        raise ConfigError(f"--minari {dataset_id!r} is not a Minari dataset id; use {ID_FORM}") from None
    data = Path(data)
    demos = read_trajectories(data)  # a DataError before anything is written
    split = {key: name for name, keys in read_masks(data).items() for key in keys}
    env_args = {**read_env_args(data), "entry_point": "flysquirrel.env:FlySquirrelEnv"}
    root = Path(root) if root is not None else Path(os.environ.get("MINARI_DATASETS_PATH")
                                                    or Path.home() / ".minari" / "datasets")
    final = root / dataset_id
    if final.exists() and not force:
        raise DataError(f"{final}: Minari dataset {dataset_id} already exists; pass --force to replace it or "
                        "choose another --minari id")
    durations = env_args["env_kwargs"]["durations_s"]
    env = FlySquirrelEnv(EnvConfig(num_envs=1, durations_s=tuple(durations), randomize_coefs=False))
    end_step = dict(zip(durations, env.vec.model.num_steps.tolist(), strict=True))  # the env's episode length
    buffers, metadata = [], []
    for i, (key, tr) in enumerate(demos):
        if len(tr.action) < 2:
            raise DataError(f"{data}: '/data/{key}' has 1 sample; a Minari episode needs at least 2")
        last_step = round(float(tr.timestamp_s[-1]) * FPS)  # the control step of the last sample
        arrays = episode_arrays(tr.state, tr.action, tr.reward, reaches_end=last_step >= end_step[tr.duration_s])
        buffers.append(EpisodeBuffer(id=i, infos={"timestamp_s": np.asarray(tr.timestamp_s)}, **arrays))
        metadata.append({"flight": tr.flight, "copy": tr.copy, "duration_s": tr.duration_s, "demo": key,
                         "split": split.get(key, "none")})
    root.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=root, prefix=".flysquirrel-export-"))  # hidden: minari lists no dot folder
    try:
        with _data_root(stage), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=_QUIET, category=UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id, buffers, env=env_spec(env_args["env_kwargs"]),
                observation_space=env.observation_space, action_space=env.action_space,
                algorithm_name="recorded pilots + noisy copies (flysquirrel demos augment)", author="flysquirrel",
                description=(f"Flying-squirrel drone demonstrations from {data.name} ({SCHEMA}), {len(demos)} "
                             "episodes: observation (s_{t-2}, s_{t-1}, s_t) of the 12-dim state (Kang, Lee, Han, "
                             "IROS 2023), action the wing command in [0, 1] (0 folded, 1 open), at 240 Hz."),
            )
            dataset.storage.update_episode_metadata(metadata, range(len(metadata)))
            dataset.storage.update_metadata({"flysquirrel": {"source": str(data), "sha256": file_sha256(data),
                                                             "schema": SCHEMA, "env_args": env_args}})
        if namespace is not None:
            with _data_root(root):
                if namespace not in list_local_namespaces():
                    create_namespace(namespace)
        final.parent.mkdir(parents=True, exist_ok=True)
        old = stage / "replaced"
        if final.exists():  # --force: the old one out of the way, then the new one in (or the old one back)
            os.replace(final, old)
        try:
            os.replace(stage / dataset_id, final)
        except OSError:
            if old.exists():
                os.replace(old, final)
            raise
    except OSError as err:
        if is_disk_full(err):
            raise disk_full_error(final) from None
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return {"dataset_id": dataset_id, "path": str(final), "episodes": len(buffers),
            "steps": int(sum(len(b.rewards) for b in buffers))}
