"""Demonstration files (HDF5 in robomimic's own layout) and the windows (s_{t-2}, s_{t-1}, s_t) -> a_t the base
policy learns from.

Schema "flysquirrel.demos/2" (this module owns it; the augmentation stage writes it with `write_demos`). It is
robomimic's dataset layout (`robomimic.utils.dataset.SequenceDataset` reads it), with our provenance on top:

    /data                     attrs: total (samples), env_args (json: env_name, type, env_kwargs), fps,
                                     num_trajectories, state_names (json), units (json), frames (str),
                                     noise (json), seed (int), sources (json: file -> sha256), schema, diff
    /data/demo_<k>/           attrs: num_samples (T), flight (e.g. "T2.0_f1"), copy (0 = original), duration_s
        timestamp        (T,)     float64, s since the reference start
        obs/vel_b        (T, 3)   float32 \
        obs/ang_vel_b    (T, 3)            |  s_t in STATE_NAMES order, one dataset per group (OBS_GROUPS);
        obs/gravity_b    (T, 3)            |  their concatenation is the 12-dim state (SPEC §7)
        obs/pitch_ref    (T, 1)            |
        obs/force_ref    (T, 1)            |
        obs/prev_action  (T, 1)           /
        obs/pos_w        (T, 3)   float32, m, the (noisy) positions the states came from
        obs/quat_wb      (T, 4)   float32, (w, x, y, z) body -> world, the (noisy) attitudes
        next_obs/<key>            obs/<key> one sample later, the last sample repeated (robomimic loads it)
        actions          (T, 1)   float32 in [0, 1], a_t
        rewards          (T,)     float32, the env's dense reward of step t (`augment.dense_rewards`)
        dones            (T,)     int64, 1 at the last sample
    /mask/train, /mask/valid  (n,) bytes: demo keys of the flight split `split_flights` makes with pretraining's
                              defaults (attrs: val_per_duration, seed); absent when that split leaves no
                              training flight (e.g. one flight per duration)

The demos are numbered in the order of their labels "<flight>_<copy:03d>" sorted as strings (schema 1's group
names and order), so the windows and everything downstream are those of a schema-1 file of the same data.

Windows: the policy sees (s_{t-2}, s_{t-1}, s_t) (paper §III-B). For t < 2 the missing past is s_0
repeated (the vehicle at rest before the record starts), so every sample t of a trajectory gives one
window and the RL environment pads its first steps the same way (so does robomimic's frame_stack=3).
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import h5py
import numpy as np
import torch
from torch import Tensor

from flysquirrel import paper
from flysquirrel.config import PretrainConfig, RewardConfig
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import write_bytes
from flysquirrel.tasks.brake import STATE_DIM, STATE_NAMES

SCHEMA = "flysquirrel.demos/2"
OLD_SCHEMAS = ("flysquirrel.demos/1",)
"""Earlier layouts of this file (schema 1: /data/<flight>_<copy> groups, obs/state, actions (K,))."""
FPS = paper.CONTROL_HZ
"""Sample rate of demonstrations and policy, Hz (paper: motion capture and control at 240 Hz)."""
ENV_NAME = "FlySquirrel-v0"
"""The task's name in env_args: the gymnasium id `import flysquirrel` registers (`flysquirrel.gym.SideViewEnv`)."""
ROBOMIMIC_GYM_TYPE = 2
"""robomimic's EnvType.GYM_TYPE (robomimic/envs/env_base.py): a gym-API env."""
OBS_GROUPS = (("vel_b", 3), ("ang_vel_b", 3), ("gravity_b", 3), ("pitch_ref", 1), ("force_ref", 1),
              ("prev_action", 1))
"""robomimic obs keys of s_t and their widths, in STATE_NAMES order: obs/<key> is (T, width)."""
POSE_KEYS = (("pos_w", 3), ("quat_wb", 4))
"""The other obs keys: the poses the states were computed from."""
UNITS = {
    "timestamp": "s",
    "vel_b": "m/s",
    "ang_vel_b": "rad/s",
    "gravity_b": "1",
    "pitch_ref": "rad",
    "force_ref": "m g",
    "prev_action": "1",
    "pos_w": "m",
    "quat_wb": "1",
    "actions": "1",
    "rewards": "1",
    "dones": "1",
}
FRAMES = "world NED (x travel, y right, z down); body FRD; quat_wb scalar-first, body -> world"
DATA_ATTRS = (
    "total",
    "env_args",
    "fps",
    "num_trajectories",
    "state_names",
    "units",
    "frames",
    "noise",
    "seed",
    "sources",
    "schema",
    "diff",
)
TRAJ_ATTRS = ("num_samples", "flight", "copy", "duration_s")
_REWRITE = (f"re-create it with `flysquirrel demos generate` or `flysquirrel demos augment` (schema {SCHEMA}, "
            "see flysquirrel.demos.dataset)")


def _group_columns() -> dict[str, slice]:
    """obs key -> its columns of s_t (12,)."""
    columns, start = {}, 0
    for key, width in OBS_GROUPS:
        columns[key] = slice(start, start + width)
        start += width
    assert start == STATE_DIM
    return columns


OBS_COLUMNS = _group_columns()


@dataclass(frozen=True)
class DemoTrajectory:
    """One recorded (or noisy copy of a) flight, K samples at FPS."""

    flight: str
    """Original flight id, e.g. 'T2.0_f1'; all copies of a flight share it."""
    copy: int
    """0 = the original recording, 1.. = noisy copies."""
    duration_s: float
    """Reference duration T of phases 1-4, s."""
    timestamp_s: np.ndarray
    """(K,) sample times, s."""
    state: np.ndarray
    """(K, 12) s_t in STATE_NAMES order."""
    pos_w: np.ndarray
    """(K, 3) positions, m, world."""
    quat_wb: np.ndarray
    """(K, 4) attitudes (w, x, y, z), body -> world."""
    action: np.ndarray
    """(K,) a_t in [0, 1]."""
    reward: np.ndarray
    """(K,) r_t, the env's dense reward of step t (`augment.dense_rewards`)."""

    @property
    def label(self) -> str:
        """'<flight>_<copy:03d>': schema 1's group name, whose string order numbers the demos."""
        return f"{self.flight}_{self.copy:03d}"


def mask_split(
    flights: Sequence[str], durations_s: Sequence[float], *, val_per_duration: int, seed: int
) -> tuple[list[str], list[str]] | None:
    """`split_flights`, or None where it would leave no training flight (every duration has at most
    val_per_duration flights): such a file gets no /mask."""
    if not any(n > val_per_duration for n in Counter(durations_s).values()):
        return None
    return split_flights(flights, durations_s, val_per_duration=val_per_duration, seed=seed)


def _put(group: h5py.Group, name: str, x: np.ndarray) -> None:
    """group[name] = x through h5py's low-level API: half the cost of `group[name] = x` per dataset, which
    dominates writing a file of 909 demos x 20 small datasets (measured: 4.9 s vs 7.4 s of CPU)."""
    x = np.ascontiguousarray(x)
    ds = h5py.h5d.create(group.id, name.encode(), h5py.h5t.py_create(x.dtype), h5py.h5s.create_simple(x.shape))
    ds.write(h5py.h5s.ALL, h5py.h5s.ALL, x)


def write_demos(
    path: Path,
    trajectories: Sequence[DemoTrajectory],
    *,
    noise: dict,
    seed: int,
    sources: dict,
    diff: str,
    units: dict = UNITS,
    frames: str = FRAMES,
    reward: RewardConfig = RewardConfig(),
    val_per_duration: int = PretrainConfig().val_per_duration,
    split_seed: int = PretrainConfig().seed,
) -> None:
    """Write a schema-SCHEMA file atomically: built in memory, then one plain write (io.write_bytes), so that
    a full disk is a one-line DiskFullError (the HDF5 library itself floods the terminal and may crash).

    reward: the weights the trajectories' rewards were computed with (recorded in env_args).
    val_per_duration, split_seed: the flight split written to /mask (pretraining's defaults)."""
    ordered = sorted(trajectories, key=lambda t: t.label)
    keys = [f"demo_{k}" for k in range(len(ordered))]
    durations = sorted({float(t.duration_s) for t in ordered})
    env_args = {
        "env_name": ENV_NAME,
        "type": ROBOMIMIC_GYM_TYPE,
        # EnvConfig fields: FlySquirrelEnv(EnvConfig(num_envs=1, durations_s=..., history=..., reward=...))
        "env_kwargs": {"durations_s": durations, "history": paper.HISTORY, "reward": dataclasses.asdict(reward)},
    }
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as f:
        data = f.create_group("data")
        data.attrs.update({
            "total": int(sum(len(t.action) for t in ordered)),
            "env_args": json.dumps(env_args),
            "fps": FPS,
            "num_trajectories": len(ordered),
            "state_names": json.dumps(list(STATE_NAMES)),
            "units": json.dumps(units),
            "frames": frames,
            "noise": json.dumps(noise),
            "seed": int(seed),
            "sources": json.dumps(sources),
            "schema": SCHEMA,
            "diff": diff,
        })
        for key, tr in zip(keys, ordered, strict=True):
            g = data.create_group(key)
            g.attrs.update({"num_samples": len(tr.action), "flight": tr.flight, "copy": int(tr.copy),
                            "duration_s": float(tr.duration_s)})
            _put(g, "timestamp", np.asarray(tr.timestamp_s, dtype=np.float64))
            state = np.asarray(tr.state, dtype=np.float32)
            obs = {name: state[:, cols] for name, cols in OBS_COLUMNS.items()}
            obs["pos_w"] = np.asarray(tr.pos_w, dtype=np.float32)
            obs["quat_wb"] = np.asarray(tr.quat_wb, dtype=np.float32)
            obs_group, next_group = g.create_group("obs"), g.create_group("next_obs")
            for name, x in obs.items():
                _put(obs_group, name, x)
                _put(next_group, name, np.concatenate((x[1:], x[-1:])))
            _put(g, "actions", np.asarray(tr.action, dtype=np.float32)[:, None])
            _put(g, "rewards", np.asarray(tr.reward, dtype=np.float32))
            dones = np.zeros(len(tr.action), dtype=np.int64)
            dones[-1:] = 1
            _put(g, "dones", dones)
        flights = sorted({t.flight for t in ordered})
        duration_of = {t.flight: float(t.duration_s) for t in ordered}
        split = mask_split(flights, [duration_of[fl] for fl in flights], val_per_duration=val_per_duration,
                           seed=split_seed)
        if split is not None:
            mask = f.create_group("mask")
            mask.attrs.update({"val_per_duration": int(val_per_duration), "seed": int(split_seed)})
            for name, chosen in zip(("train", "valid"), split, strict=True):
                mask[name] = np.array([k for k, t in zip(keys, ordered, strict=True) if t.flight in chosen],
                                      dtype="S")
    write_bytes(Path(path), buffer.getvalue())


@dataclass(frozen=True)
class WindowDataset:
    """All windows of a demo file; window i belongs to flight flights[flight_index[i]]."""

    windows: Tensor
    """(W, history, 12) float32 raw states (s_{t-2}, s_{t-1}, s_t for the paper's history 3)."""
    actions: Tensor
    """(W,) float32 a_t in [0, 1]."""
    flight_index: Tensor
    """(W,) int64 index into `flights` (the split key: never split a flight's windows)."""
    trajectory_index: Tensor
    """(W,) int64 index into `trajectories`."""
    flights: tuple[str, ...]
    """Original flight ids, sorted."""
    durations_s: tuple[float, ...]
    """Reference duration T of each flight, s."""
    trajectories: tuple[str, ...]
    """HDF5 group names (demo_<k>), in file order."""

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def subset(self, flights: Sequence[str]) -> WindowDataset:
        """The windows of these flights (all their copies); indices into the same `flights` tuple."""
        unknown = sorted(set(flights) - set(self.flights))
        if unknown:
            raise ConfigError(f"flights {unknown} are not in the dataset; choose from {list(self.flights)}")
        wanted = torch.tensor([self.flights.index(f) for f in flights], dtype=torch.int64)
        mask = torch.isin(self.flight_index, wanted)
        return replace(
            self,
            windows=self.windows[mask],
            actions=self.actions[mask],
            flight_index=self.flight_index[mask],
            trajectory_index=self.trajectory_index[mask],
        )


def split_flights(
    flights: Sequence[str], durations_s: Sequence[float], *, val_per_duration: int, seed: int
) -> tuple[list[str], list[str]]:
    """(train, val) flight ids: hold out `val_per_duration` whole flights of each duration, chosen by seed.

    Copies of a flight are near-duplicates of it, so a random split of windows would leak; holding out
    whole flights measures how the policy does on a flight it has not seen.
    """
    gen = torch.Generator().manual_seed(int(seed))
    train, val = [], []
    for duration in sorted(set(durations_s)):
        group = sorted(f for f, d in zip(flights, durations_s, strict=True) if d == duration)
        order = torch.randperm(len(group), generator=gen).tolist()
        val += [group[i] for i in order[:val_per_duration]]
        train += [group[i] for i in order[val_per_duration:]]
    if not train:
        raise ConfigError(
            f"holding out {val_per_duration} flight(s) per duration leaves no training flight "
            f"among {list(flights)}; lower val_per_duration"
        )
    return sorted(train), sorted(val)


# ------------------------------------------------------------------ reading


def _fail(path: Path, what: str, fix: str = _REWRITE) -> DataError:
    return DataError(f"{path}: {what}; {fix}")


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _read(path: Path, group: h5py.Group, key: str, shape: tuple[int, ...], num_samples: int) -> np.ndarray:
    """group/key read whole, checked to be (num_samples, *shape). h5py's low-level API, as `_put`: 2x faster
    per dataset than `group[key][...]`, and a file holds 909 demos x 7 datasets to read."""
    try:
        ds = h5py.h5d.open(group.id, key.encode())
    except KeyError:  # absent, or a group
        raise _fail(path, f"missing dataset '{group.name}/{key}'") from None
    want = (num_samples, *shape)
    if ds.shape != want:
        raise _fail(path, f"dataset '{group.name}/{key}' has shape {ds.shape}, expected {want} "
                          f"(num_samples {num_samples})")
    out = np.empty(want, dtype=ds.dtype)
    ds.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
    return out


def _check_header(path: Path, f: h5py.File) -> list[tuple[str, h5py.Group, int]]:
    """Check the file's header and demo attributes; (key, group, num_samples) of demo_0, demo_1, ... in
    numeric order (the file's order)."""
    if "data" not in f or not isinstance(f["data"], h5py.Group):
        raise _fail(path, "missing group '/data'")
    data = f["data"]
    schema = _text(data.attrs.get("schema", ""))
    if schema in OLD_SCHEMAS:
        raise DataError(f"{path}: schema {schema!r} is the layout before {SCHEMA!r} (robomimic's demo_<k> "
                        f"groups); re-run `flysquirrel demos generate` or `flysquirrel demos augment` to rewrite it")
    for key in DATA_ATTRS:
        if key not in data.attrs:
            raise _fail(path, f"missing attribute '/data.{key}'")
    if schema != SCHEMA:
        raise _fail(path, f"schema is {schema!r}, expected {SCHEMA!r}")
    names = json.loads(data.attrs["state_names"])
    if list(names) != list(STATE_NAMES):
        raise _fail(
            path, f"'/data.state_names' is {names} ({len(names)} states), expected {list(STATE_NAMES)}"
        )
    if not np.isclose(float(data.attrs["fps"]), FPS):
        raise _fail(
            path,
            f"'/data.fps' is {data.attrs['fps']}, expected {FPS} (the policy rate)",
            "resample the demonstrations to 240 Hz before augmentation",
        )
    if int(data.attrs["num_trajectories"]) != len(data):
        raise _fail(
            path,
            f"'/data.num_trajectories' is {data.attrs['num_trajectories']} but /data holds "
            f"{len(data)} groups",
        )
    if len(data) == 0:
        raise _fail(path, "'/data' holds no trajectories")
    expected = {f"demo_{k}" for k in range(len(data))}
    if set(data) != expected:
        odd = sorted(set(data) - expected)[:3]
        raise _fail(path, f"'/data' holds {odd}; robomimic's layout names the groups demo_0..demo_{len(data) - 1}")
    demos = []
    for k in range(len(data)):
        g = data[f"demo_{k}"]
        for key in TRAJ_ATTRS:
            if not isinstance(g, h5py.Group) or key not in g.attrs:
                raise _fail(path, f"missing attribute '/data/demo_{k}.{key}'")
        demos.append((f"demo_{k}", g, int(g.attrs["num_samples"])))
    total = sum(n for _, _, n in demos)
    if int(data.attrs["total"]) != total:
        raise _fail(path, f"'/data.total' is {data.attrs['total']} but the demos hold {total} samples")
    return demos


def _open(path: Path) -> h5py.File:
    """The demo file opened read-only; DataError when it is missing or not HDF5 (e.g. truncated)."""
    if path.is_dir():
        raise DataError(f"{path}: is a folder; pass the demo file (demos.h5) written by `flysquirrel demos generate`")
    try:
        return h5py.File(path, "r")
    except FileNotFoundError:
        raise DataError(f"{path}: no such demo file; fix the path or run `flysquirrel demos generate`") from None
    except OSError as err:
        raise _fail(path, f"not a readable HDF5 file ({err.__class__.__name__}, e.g. truncated)") from None


def read_originals(path: Path) -> dict[float, list[tuple[str, np.ndarray, np.ndarray]]]:
    """duration -> [(flight, timestamp (K,) s, action (K,))] of the copy-0 trajectories (the recordings
    themselves), flights sorted, durations ascending. DataError if the file is not a demo file."""
    path = Path(path)
    out: dict[float, list[tuple[str, np.ndarray, np.ndarray]]] = {}
    with _open(path) as f:
        for _, g, n in _check_header(path, f):
            if int(g.attrs["copy"]) != 0:
                continue
            action = _read(path, g, "actions", (1,), n)[:, 0].astype(np.float64)
            stamps = _read(path, g, "timestamp", (), n)
            out.setdefault(float(g.attrs["duration_s"]), []).append((_text(g.attrs["flight"]), stamps, action))
    if not out:
        raise _fail(path, "no original (copy 0) trajectories; the file holds no recording")
    return {d: sorted(v, key=lambda r: r[0]) for d, v in sorted(out.items())}


def _checked(path: Path, key: str, g: h5py.Group, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(state (T, 12), action (T,)) of one demo, float32, T = n >= 1, finite, actions in [0, 1]; s_t is the
    obs groups side by side (only what is read is checked: h5py's per-dataset cost dominates the reading)."""
    if n < 1:
        raise _fail(path, f"'/data/{key}' has num_samples {n}, expected >= 1")
    groups = [_read(path, g, f"obs/{name}", (width,), n) for name, width in OBS_GROUPS]
    state = np.concatenate(groups, axis=1).astype(np.float32, copy=False)
    action = _read(path, g, "actions", (1,), n)[:, 0].astype(np.float32)
    if not (np.isfinite(state).all() and np.isfinite(action).all()):
        raise _fail(path, f"'/data/{key}' holds non-finite states or actions")
    if action.min() < 0.0 or action.max() > 1.0:
        raise _fail(
            path,
            f"'/data/{key}/actions' leaves [0, 1] (range {action.min():.3g}..{action.max():.3g})",
        )
    return state, action


def history_windows(states: np.ndarray, history: int = paper.HISTORY) -> np.ndarray:
    """(K, 12) -> (K, H, 12): window t = (s_{t-H+1}, ..., s_t) with s_0 repeated for t < H - 1 (H = history)."""
    t = np.arange(states.shape[0])
    idx = np.maximum(t[:, None] - np.arange(history - 1, -1, -1)[None, :], 0)  # (K, H)
    return states[idx]


def load_windows(path: Path, *, flights: list[str] | None = None) -> WindowDataset:
    """Read and check a demo file; all windows of all (or the given) flights. DataError if malformed."""
    path = Path(path)
    with _open(path) as f:
        records = []  # (key, flight, duration, windows, actions)
        for key, g, n in _check_header(path, f):
            flight = _text(g.attrs["flight"])
            if flights is not None and flight not in flights:
                continue
            state, action = _checked(path, key, g, n)
            records.append((key, flight, float(g.attrs["duration_s"]), history_windows(state), action))
    found = {r[1] for r in records}
    if flights is not None and (set(flights) - found or not flights):
        raise DataError(
            f"{path}: flights {sorted(set(flights) - found)} not in the file; "
            f"pick flights that the file holds"
        )
    names = sorted(found)
    duration = {r[1]: r[2] for r in records}
    return WindowDataset(
        windows=torch.from_numpy(np.concatenate([r[3] for r in records])),
        actions=torch.from_numpy(np.concatenate([r[4] for r in records])),
        flight_index=torch.cat(
            [torch.full((len(r[4]),), names.index(r[1]), dtype=torch.int64) for r in records]
        ),
        trajectory_index=torch.cat(
            [torch.full((len(r[4]),), i, dtype=torch.int64) for i, r in enumerate(records)]
        ),
        flights=tuple(names),
        durations_s=tuple(duration[n] for n in names),
        trajectories=tuple(r[0] for r in records),
    )


def read_trajectories(path: Path) -> list[tuple[str, DemoTrajectory]]:
    """Every demo of a checked file as (demo key, DemoTrajectory), in file order (what `write_demos` wrote;
    the exporters read this)."""
    path = Path(path)
    out = []
    with _open(path) as f:
        for key, g, n in _check_header(path, f):
            state, action = _checked(path, key, g, n)
            poses = {name: _read(path, g, f"obs/{name}", (width,), n) for name, width in POSE_KEYS}
            out.append((key, DemoTrajectory(
                flight=_text(g.attrs["flight"]), copy=int(g.attrs["copy"]), duration_s=float(g.attrs["duration_s"]),
                timestamp_s=_read(path, g, "timestamp", (), n), state=state, **poses, action=action,
                reward=_read(path, g, "rewards", (), n))))
    return out


def read_env_args(path: Path) -> dict:
    """/data.env_args of a checked file: {"env_name", "type", "env_kwargs": {durations_s, history, reward}}."""
    path = Path(path)
    with _open(path) as f:
        _check_header(path, f)
        return json.loads(f["data"].attrs["env_args"])


def read_masks(path: Path) -> dict[str, list[str]]:
    """robomimic filter key -> demo keys (/mask/train, /mask/valid); {} when the file has no /mask."""
    path = Path(path)
    with _open(path) as f:
        _check_header(path, f)
        if "mask" not in f:
            return {}
        return {name: [_text(k) for k in ds[...]] for name, ds in f["mask"].items()}
