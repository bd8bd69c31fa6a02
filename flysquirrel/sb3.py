"""The batched env as a stable-baselines3 `VecEnv`: numpy in and out, N drones in one batched step.

    from flysquirrel.sb3 import make_sb3_vec_env
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = VecMonitor(make_sb3_vec_env(1024, durations_s=(2.3,)), info_keywords=("flysquirrel",))
    PPO("MlpPolicy", venv).learn(1_000_000)

stable-baselines3 is an optional extra (`pip install 'flysquirrel[sb3]'`). One `step` of the adapter is one step of
`FlySquirrelVecEnv` (no Python loop over drones) plus the copies to and from numpy and a list of N info dicts,
SB3's format; CleanRL-style code that wants arrays uses `step_wait`'s first three values as they are.

What SB3 reads, from the env's SAME_STEP autoreset (env.py): the returned observation of a finished drone is
already its next episode's first one; `infos[i]["terminal_observation"]` is its last, `infos[i]["TimeLimit.truncated"]`
says the episode was cut by `EnvConfig.max_episode_steps` (PPO bootstraps it), and `infos[i]["flysquirrel"]` holds
the paper's metrics of the finished episode (v_B, v_E, decreased_velocity, m/s; `VecMonitor(..., info_keywords=
("flysquirrel",))` logs them beside SB3's own `infos[i]["episode"]`).

The N drones are one object: `get_attr`, `set_attr` and `env_method` reach the batched env itself (the value or
result once per requested index), and `seed(s)` reseeds the whole batch with s at the next reset.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from flysquirrel.config import EnvConfig, FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.gym import INFO_KEY, SideViewVecEnv, env_config

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - the extra is absent
    raise ImportError("flysquirrel.sb3 needs stable-baselines3: pip install 'flysquirrel[sb3]'") from exc


class SB3VecEnv(VecEnv):
    """A `FlySquirrelVecEnv` (or the rendering `SideViewVecEnv`) seen by stable-baselines3 (module docstring)."""

    def __init__(self, env: SideViewVecEnv) -> None:
        if env.cfg.autoreset != "same-step":  # (it reads SAME_STEP's info["final_info"])
            raise ConfigError(f"the SB3 VecEnv needs autoreset='same-step', got {env.cfg.autoreset!r}")
        self.env = env
        """The batched torch env stepped underneath."""
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: torch.Tensor | None = None

    def reset(self) -> np.ndarray:
        """(N, obs_dim) float32: every drone's first observation."""
        seed = next((s for s in self._seeds if s is not None), None)
        obs, _ = self.env.reset(seed=seed, options=self._options[0] or None)
        self._reset_seeds()
        self._reset_options()
        return _numpy(obs).astype(np.float32, copy=False)

    def step_async(self, actions: np.ndarray) -> None:
        """actions (N,) or (N, 1): the wing commands in [0, 1] (clipped by the env)."""
        self._actions = torch.as_tensor(np.asarray(actions, dtype=np.float32).reshape(self.num_envs))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """(obs (N, obs_dim) float32, rewards (N,) float32, dones (N,) bool, infos: N dicts)."""
        if self._actions is None:
            raise ConfigError("step_wait() without step_async(actions); call step(actions)")
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if "final_obs" in info:
            ended = info["_final_obs"].nonzero().flatten()  # (E,) the drones whose episode ended in this step
            last_obs = _numpy(info["final_obs"][ended]).astype(np.float32, copy=False)  # (E, obs_dim)
            cut = _numpy((truncated & ~terminated)[ended])
            metrics = {k: _numpy(v[ended]) for k, v in info["final_info"][INFO_KEY].items()}
            for j, i in enumerate(ended.tolist()):
                infos[i] = {"terminal_observation": last_obs[j], "TimeLimit.truncated": bool(cut[j]),
                            INFO_KEY: {k: float(v[j]) for k, v in metrics.items()}}
        return (_numpy(obs).astype(np.float32, copy=False), _numpy(reward).astype(np.float32, copy=False),
                _numpy(done), infos)

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.env, attr_name)] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        if indices is not None and len(list(self._get_indices(indices))) != self.num_envs:
            raise ConfigError(f"set_attr({attr_name!r}) on some drones: the {self.num_envs} drones are one batched "
                              "env; set it for all (indices=None)")
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Every drone's side view (drawn when read); None each without render_mode="rgb_array"."""
        frames = self.env.render()
        return [None] * self.num_envs if frames is None else frames


def make_sb3_vec_env(
    num_envs: int,
    *,
    flight: FlightConfig = FlightConfig(),
    seed: int = 0,
    render_mode: str | None = None,
    cfg: EnvConfig = EnvConfig(),
    **fields,
) -> SB3VecEnv:
    """N drones for SB3: `cfg` with num_envs and any other EnvConfig field replaced (as `gymnasium.make_vec`)."""
    if num_envs < 1:
        raise ConfigError(f"num_envs must be >= 1, got {num_envs}")
    cfg = env_config(cfg, {**fields, "num_envs": num_envs})
    return SB3VecEnv(SideViewVecEnv(cfg, flight, seed=seed, render_mode=render_mode))


def _numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().cpu().numpy()
