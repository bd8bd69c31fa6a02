"""The gymnasium face of the task: what `gymnasium.make("FlySquirrel-v0")` and `make_vec` build, and its side view.

    gymnasium.make("FlySquirrel-v0", render_mode="rgb_array")            -> SideViewEnv (one drone, numpy)
    gymnasium.make_vec("FlySquirrel-v0", num_envs=N, render_mode=...)    -> SideViewVecEnv (N drones, torch)

`import flysquirrel` registers the id (flysquirrel/__init__.py); `gymnasium.make("flysquirrel:FlySquirrel-v0")`
imports the package itself first. Both classes are the package's envs (`env.FlySquirrelEnv`, `env.FlySquirrelVecEnv`)
plus `render_mode="rgb_array"`; keyword arguments other than cfg, flight, seed and render_mode replace fields of
the EnvConfig, e.g. `gymnasium.make("FlySquirrel-v0", durations_s=(2.3,), randomize_coefs=False)`;
`gymnasium.make("FlySquirrel-v0", wings="differential")` commands each wing (action Box of shape (2,); the side
view draws each membrane at its own opening).

The frames are `plots/env_frames.py`'s (the GIF's side view, drawn with Pillow; SideView, SideViewFrames).

gymnasium's conventions: the paper's metrics of a finished episode are `info[INFO_KEY]` ("flysquirrel"), not
`info["episode"]` (RecordEpisodeStatistics' and SB3 Monitor's key); a process forked from one that used torch (an
AsyncVectorEnv worker under Linux's default start method) flies with one torch thread (`_one_thread_after_fork`).

The vector env's `render()` follows gymnasium's vector contract, one frame per env, but draws lazily:
it returns `SideViewFrames`, a sequence whose frame i is drawn when read (`frames[0]` costs one frame, also at
N = 4096); the frames describe the state at the `render()` call and refuse to be read after the next step.
After an episode ends the frame shows its last state until the next step (SAME_STEP autoreset has already
started the next episode; a video should end on the finished flight, not on the hover of the next one).
`make_numpy_vec`: the vector env for gymnasium's numpy vector wrappers (NEXT_STEP autoreset, numpy in and out).
"""

from __future__ import annotations

import dataclasses
import difflib
import os

import numpy as np
import torch
from gymnasium.vector import AutoresetMode, VectorWrapper
from torch import Tensor

from flysquirrel import paper
from flysquirrel.config import EnvConfig, FlightConfig
from flysquirrel.env import FlySquirrelEnv, FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.plots.env_frames import FRAME_HEIGHT, FRAME_WIDTH, SideView, SideViewFrames
from flysquirrel.sim.flight import FlightModel

__all__ = ["INFO_KEY", "RENDER_MODES", "FRAME_HEIGHT", "FRAME_WIDTH", "SideViewEnv", "SideViewVecEnv",
           "SideViewFrames", "env_config", "make_numpy_vec"]

INFO_KEY = "flysquirrel"
"""Where the paper's metrics of a finished episode are (v_B, v_E, decreased_velocity, m/s): `info[INFO_KEY]` of the
one-drone env's last step, `info["final_info"][INFO_KEY]` (mask `"_" + INFO_KEY`) of the vector env's (with
`autoreset="next-step"`, `info[INFO_KEY]` of the step that ends the episode). Not
`info["episode"]`: gymnasium's RecordEpisodeStatistics and stable-baselines3's Monitor own that key."""


def _one_thread_after_fork() -> None:
    """A forked process (AsyncVectorEnv's workers under the default start method) flies with one torch thread:
    the OpenMP pool the parent started does not survive the fork, and the first op of a torch with more threads
    waits on it forever. One drone per worker gains nothing from more threads anyway."""
    torch.set_num_threads(1)


os.register_at_fork(after_in_child=_one_thread_after_fork)

RENDER_MODES = ("rgb_array",)


def env_config(cfg: EnvConfig, fields: dict) -> EnvConfig:
    """`cfg` with the given EnvConfig fields replaced; a ConfigError naming the field otherwise."""
    names = [f.name for f in dataclasses.fields(EnvConfig)]
    for key in fields:
        if key not in names:
            close = difflib.get_close_matches(key, names, n=1)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise ConfigError(f"unknown FlySquirrel-v0 argument {key!r}; {hint}pass cfg, flight, seed, render_mode "
                              f"or an EnvConfig field ({', '.join(names)})")
    return dataclasses.replace(cfg, **{key: _as_field(getattr(cfg, key), value) for key, value in fields.items()})


def _as_field(default, value):
    """A JSON value (an env spec's kwargs, e.g. Minari's recover_environment) as the field's type: a dict as the
    field's dataclass (`reward={"form": "sparse"}`), a list as a tuple (`durations_s=[2.3]`)."""
    if dataclasses.is_dataclass(default) and isinstance(value, dict):
        return type(default)(**value)
    if isinstance(default, tuple) and isinstance(value, list):
        return tuple(value)
    return value


def make_numpy_vec(num_envs: int, **kwargs) -> VectorWrapper:
    """The batched env with numpy in and out and NEXT_STEP autoreset, for gymnasium's numpy vector wrappers:

        env = RecordEpisodeStatistics(NormalizeObservation(make_numpy_vec(64)))   # gymnasium.wrappers.vector

    `ArrayConversion(SideViewVecEnv(num_envs=..., autoreset="next-step"), env_xp=torch, target_xp=numpy)`; kwargs
    as `gymnasium.make_vec`'s (cfg, flight, seed, render_mode or EnvConfig fields). The paper's metrics of an
    episode are in info[INFO_KEY] (mask "_" + INFO_KEY) at the step that ends it; the state in
    `env.unwrapped.final_flight_state`."""
    env = SideViewVecEnv(num_envs=num_envs, autoreset="next-step", **kwargs)
    from gymnasium.wrappers.vector.array_conversion import ArrayConversion  # needs array-api-compat

    return ArrayConversion(env, env_xp=torch, target_xp=np)


def _check_render_mode(render_mode: str | None) -> None:
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ConfigError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None "
                          "(gymnasium.make wraps it for 'human' and 'rgb_array_list')")


class SideViewVecEnv(FlySquirrelVecEnv):
    """`FlySquirrelVecEnv` (torch tensors, `EnvConfig.autoreset`: SAME_STEP by default) with
    `render_mode="rgb_array"`: the side view of every env, drawn lazily (module docstring).
    `gymnasium.make_vec("FlySquirrel-v0")` builds it."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": list(RENDER_MODES),
                "render_fps": paper.CONTROL_HZ}

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(),
        flight: FlightConfig = FlightConfig(),
        *,
        seed: int = 0,
        render_mode: str | None = None,
        model: FlightModel | None = None,
        compile: bool = False,
        **fields,
    ) -> None:
        _check_render_mode(render_mode)
        super().__init__(env_config(cfg, fields), flight, model=model, seed=seed, compile=compile)
        self.render_mode = render_mode
        # one frame per control step plays in real time; the instance's metadata keeps its autoreset_mode
        self.metadata = {**self.metadata, "render_fps": flight.sim.control_hz}
        self.view = SideView(self) if render_mode is not None else None
        """The drawing (None without a render_mode)."""

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Tensor, dict]:
        obs, info = super().reset(seed=seed, options=options)
        if self.view is not None:
            self.view.record(self.fs)
        return obs, info

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        out = super().step(actions)
        if self.view is not None:  # the finished envs are drawn at their last state until the next step
            self.view.record(self.final_flight_state)
        return out

    def render(self) -> SideViewFrames | None:
        """One (FRAME_HEIGHT, FRAME_WIDTH, 3) uint8 frame per env, drawn when read; None without a render_mode."""
        return None if self.view is None else self.view.frames()


class SideViewEnv(FlySquirrelEnv):
    """`FlySquirrelEnv` (one drone, numpy, passes `check_env`) with `render_mode="rgb_array"`.
    `gymnasium.make("FlySquirrel-v0")` builds it."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": paper.CONTROL_HZ}

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(num_envs=1),
        flight: FlightConfig = FlightConfig(),
        *,
        seed: int = 0,
        render_mode: str | None = None,
        **fields,
    ) -> None:
        _check_render_mode(render_mode)
        super().__init__(env_config(cfg, fields), flight, seed=seed)
        # FlySquirrelEnv steps self.vec; the drawing one reuses the model it built (the references)
        self.vec = SideViewVecEnv(self.vec.cfg, flight, seed=seed, render_mode=render_mode, model=self.vec.model)
        self.render_mode = render_mode
        self.metadata = {**type(self).metadata, "render_fps": flight.sim.control_hz}

    def render(self) -> np.ndarray | None:
        """The (FRAME_HEIGHT, FRAME_WIDTH, 3) uint8 side view of the current state; None without a render_mode."""
        frames = self.vec.render()
        return None if frames is None else frames[0]
