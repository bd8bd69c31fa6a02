"""The batched wing-control env, following gymnasium 1.x's `VectorEnv` contract with torch tensors.

The backstepping controller tracks the reference inside every step; the policy commands only the
wings, a in [0, 1] (0 folded, 1 open): one command for both (action shape (1,), the paper) or, with
`EnvConfig.wings = "differential"`, one per wing (left, right), action shape (2,), and the state's a_{t-1}
one per wing (`tasks.brake.state_names`). Episodes are the reference's phases 1-4 plus the 0.5 s rest;
the end of the reference ends the task (`terminated`); `truncated` only flags an optional shorter
step limit (a time-out, to bootstrap). Autoreset, `EnvConfig.autoreset` (chosen at construction, in `metadata`):
"same-step" (default), SAME_STEP as gymnasium's own vector envs: a finished env returns its next episode's first
observation, its last one in info["final_obs"], its episode in info["final_info"], each with its mask; "next-step",
NEXT_STEP (gymnasium's vector observation wrappers need it): the step that ends an episode returns its last
observation, its episode in info["flysquirrel"] (mask "_flysquirrel"); the next step resets those envs (their action
discarded, reward 0, not done). `final_flight_state`: the state the last step ended in, before a SAME_STEP reset.

The env is one template over a task (`flysquirrel.tasks`, docs/extending.md): the task gives the reference
bank, the per-episode draw, the states and the reward terms; the env holds the per-env state (flight, k_L and
k_D, the task's draw, the history), writes it by mask at reset and steps one step function built once at
construction (eager or compiled, whatever the task). By default the task follows the config
(`tasks.from_config`).

Observation: the task's state s_t (`state_names`; the paper's 12, STATE_NAMES), stacked over the last
`history` steps (oldest first) and flattened: (N, history * state_dim). Reward: the task's named terms, each
logged (info["reward_terms"]), summed.

Host syncs: one per step (whether an episode ended or the state went non-finite, read together), as
Isaac Lab's reset check; everything else stays on the device.
"""

from __future__ import annotations

import dataclasses
import functools
import operator

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import Tensor

from flysquirrel import paper, tasks
from flysquirrel.config import EnvConfig, FlightConfig, seeds
from flysquirrel.config.task import flight_with_wings  # noqa: F401  (re-exported)
from flysquirrel.errors import ConfigError, SimulationError
from flysquirrel.sim.diagnostics import NONFINITE_FEEDS, nonfinite_message  # noqa: F401  (re-exported)
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn
from flysquirrel.tasks.base import Task, gust_wind, where_fields
from flysquirrel.tasks.brake import (  # noqa: F401  (the paper's layout and reward, re-exported)
    GRAVITY_X,
    PREV_ACTION,
    STATE_DIM,
    STATE_NAMES,
    dense_terms,
    sparse_terms,
    state_bounds,
)

AUTORESET = {"same-step": AutoresetMode.SAME_STEP, "next-step": AutoresetMode.NEXT_STEP}  # EnvConfig.autoreset

HISTORY = paper.HISTORY
"""The paper's default history (3 states). Read a run's own from `env.history` (its task) or the policy file."""


class FlySquirrelVecEnv(gym.vector.VectorEnv):
    """N drones flying the task's references; the action is the wing command. Torch tensors in and out."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, cfg: EnvConfig = EnvConfig(), flight: FlightConfig = FlightConfig(), *,
                 model: FlightModel | None = None, seed: int = 0, compile: bool = False,
                 task: Task | None = None) -> None:
        flight = flight_with_wings(cfg, flight)
        self.cfg, self.flight = cfg, flight
        self.device = torch.device(flight.sim.device)
        self.dtype = getattr(torch, flight.sim.dtype)
        self.task = task or tasks.from_config(cfg, flight, model=model, device=self.device, dtype=self.dtype)
        self._nominal_model = self.model = self.task.model  # the reference bank; `model` has the per-env vehicle
        if self.model.dyn.wings != cfg.wings:
            raise ConfigError(f"the flight model flies wings={self.model.dyn.wings!r}, the env wants "
                              f"{cfg.wings!r}; build the model from a FlightConfig with servo.wings={cfg.wings!r}")
        self.num_envs = n = cfg.num_envs
        self.history = self.task.history
        """States per observation (the task's)."""
        self.state_dim = len(self.task.state_names)
        """Values per state of the observation (the task's state_names: 12 for the paper's)."""
        low, high = self.task.bounds()
        self.single_observation_space = gym.spaces.Box(
            np.tile(low, self.history), np.tile(high, self.history), (self.history * self.state_dim,), np.float32
        )
        # EnvConfig.wings: one command for both wings (N,), or (left, right) (N, 2)
        self._action_shape = (n,) if cfg.wings == "symmetric" else (n, 2)
        self.single_action_space = gym.spaces.Box(0.0, 1.0, self._action_shape[1:] or (1,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        self._step_fn = build_step_fn(self._nominal_model, compile=compile)  # once, whatever the task
        kw = {"device": self.device, "dtype": self.dtype}
        self._wind_w = torch.tensor(cfg.wind_w, **kw).expand(n, 3).contiguous()
        self._gen = torch.Generator(device=self.device)  # k_L, k_D: the run's seed itself
        self._streams = {name: torch.Generator(device=self.device) for name in self.task.streams}
        self._seed(seed)
        self.draw = self.task.first_draw(n, self._streams)
        """The task's draw of each env's current episode (None: a task that draws nothing but k_L, k_D)."""
        self._set_episode()
        self.fs = FlightState.initial(self.model, self.episode.ref_idx)
        self.coef_scale = torch.ones(n, 2, **kw)
        self.prev_action = torch.zeros(self._action_shape, **kw)
        self.speed_at_b = torch.zeros(n, **kw)
        self.history_buf = torch.zeros(n, self.history, self.state_dim, **kw)
        self.last_thrust_cmd = torch.zeros(n, 4, **kw)
        self.last_saturated = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._all = torch.ones(n, dtype=torch.bool, device=self.device)
        self.metadata = {**self.metadata, "autoreset_mode": AUTORESET[cfg.autoreset]}  # per instance
        self._autoreset = self._reset_same_step if cfg.autoreset == "same-step" else self._reset_next_step
        self._ended, self._any_ended, self.final_flight_state = ~self._all, False, self.fs  # NEXT_STEP's pending

    def __getattr__(self, name: str):
        # the task's own name of its draw (`Task.draw_name`, optional); only reached for unknown attributes
        if name != "task" and name == getattr(self.__dict__.get("task"), "draw_name", None):
            return self.draw
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Tensor, dict]:
        if seed is not None:
            self._seed(seed)
        self._ended, self._any_ended = ~self._all, False
        return self.reset_envs(self._all), {}

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        """1. clip the action to [0, 1]; 2. fly one control period; 3. reward terms; 4. terminated / truncated;
        5. observation; 6. autoreset (the mode chosen at construction: `_reset_same_step`, `_reset_next_step`)."""
        action = torch.as_tensor(actions, device=self.device, dtype=self.dtype).reshape(self._action_shape)
        action = action.clamp(0.0, 1.0)
        speed_before = self.fs.vehicle.vel_w[:, 0]
        step_before = self.fs.step
        self.fs, self.last_thrust_cmd, self.last_saturated = self._step_fn(
            self.fs, action, self.coef_scale, self.wind_at(step_before), *self._vehicle
        )
        ep = self.episode
        speed = self.fs.vehicle.vel_w[:, 0]
        self.speed_at_b = torch.where(self.fs.step == ep.step_at_b, speed, self.speed_at_b)
        end = self.fs.step >= ep.end_step
        truncated = (self.fs.step >= self._limit) & ~end
        terms = self.task.reward_terms(speed_before, speed, step_before, ep, end, self.speed_at_b, action,
                                       self.prev_action)
        self.prev_action = action
        obs = self._push_obs()
        return self._autoreset(obs, terms, end, truncated, speed)

    def _reset_same_step(self, obs: Tensor, terms: dict, end: Tensor, truncated: Tensor, speed: Tensor):
        """SAME_STEP: the envs that end now start their next episode now; their last step is in info["final_*"]."""
        done = end | truncated
        any_done = self._sync(obs, done)
        info: dict = {"reward_terms": terms}
        self.final_flight_state = self.fs
        if any_done:
            info.update({"final_obs": obs, "_final_obs": done, "_final_info": done,
                         "final_info": {**self._episode_info(done, speed), **self.task.final_info(self.draw)}})
            obs = self.reset_envs(done)
        return obs, functools.reduce(operator.add, terms.values()), end, truncated, info

    def _reset_next_step(self, obs: Tensor, terms: dict, end: Tensor, truncated: Tensor, speed: Tensor):
        """NEXT_STEP: the envs that ended at the previous step start their next episode now (the step they flew is
        overwritten: reward 0, not done); the envs that end now return their last observation, the episode in info."""
        if self._any_ended:
            obs, keep = self.reset_envs(self._ended), ~self._ended
            terms = {k: torch.where(keep, v, torch.zeros_like(v)) for k, v in terms.items()}
            end, truncated = end & keep, truncated & keep
        done = end | truncated
        any_done = self._sync(obs, done)
        info: dict = {"reward_terms": terms}
        if any_done:
            final = self.task.final_info(self.draw)
            info.update({**self._episode_info(done, speed), **final, **{f"_{k}": done for k in final}})
        self._ended, self._any_ended, self.final_flight_state = done, any_done, self.fs
        return obs, functools.reduce(operator.add, terms.values()), end, truncated, info

    def _sync(self, obs: Tensor, done: Tensor) -> bool:
        """The step's one host sync: whether an episode ended; a SimulationError if the state went non-finite."""
        bad = ~torch.isfinite(obs).all(dim=-1)
        any_done, any_bad = torch.stack((done.any(), bad.any())).tolist()
        if any_bad:
            raise SimulationError(nonfinite_message(self.fs, bad))
        return any_done

    def _episode_info(self, done: Tensor, speed: Tensor) -> dict:
        """The paper's metrics of the episodes ending now (m/s), under INFO_KEY with its mask."""
        return {"flysquirrel": {"v_B": self.speed_at_b.clone(), "v_E": speed.clone(),
                                "decreased_velocity": self.speed_at_b - speed}, "_flysquirrel": done}

    def wind_at(self, step: Tensor) -> Tensor:
        """Air velocity over the control period starting at `step`, world frame, (N, 3) m/s: the constant wind
        plus the episode's 1-cosine braking gust, if any, at the period's start (`tasks.base.gust_wind`)."""
        return gust_wind(self._wind_w, self.episode.gust, step.to(self.dtype) * self.model.dt_s)

    def reset_envs(self, mask: Tensor) -> Tensor:
        """Start a new episode in the envs of `mask` (N,) now; returns the observation of all envs."""
        self.draw = self.task.sample(mask, self._streams, self.draw)  # first: it sets the reference and vehicle
        self._set_episode()
        fresh = FlightState.initial(self.model, self.episode.ref_idx)
        self.fs = where_fields(mask, fresh, self.fs)
        m = mask.unsqueeze(-1)
        self.coef_scale = torch.where(m, tasks.brake.coef_scale_draw(self.cfg, self.flight, self._gen,
                                                                     self.coef_scale), self.coef_scale)
        self.prev_action = where_fields(mask, torch.zeros_like(self.prev_action), self.prev_action)
        self.speed_at_b = torch.where(mask, torch.zeros_like(self.speed_at_b), self.speed_at_b)
        # history at reset: s_0 repeated (the same padding the demonstration windows use)
        s0 = self.state_vector().unsqueeze(1).expand(-1, self.history, -1)
        self.history_buf = torch.where(m.unsqueeze(-1), s0, self.history_buf)
        return self.history_buf.reshape(self.num_envs, -1).clone()

    def state_dict(self) -> dict:
        """Everything that decides the next steps (flight, coefficients, draws, history, RNG): an exact resume."""
        state = {"fs": self.fs, "coef_scale": self.coef_scale, "prev_action": self.prev_action,
                 "speed_at_b": self.speed_at_b, "history_buf": self.history_buf, "generator": self._gen.get_state()}
        state.update({f"{name}_generator": g.get_state() for name, g in self._streams.items()})
        if self.draw is not None:
            state["draw"] = self.draw
        return {**state, "ended": self._ended}  # NEXT_STEP: the envs the next step resets

    def load_state_dict(self, state: dict) -> None:
        self.fs, self.coef_scale, self.prev_action = state["fs"], state["coef_scale"], state["prev_action"]
        self.speed_at_b, self.history_buf = state["speed_at_b"], state["history_buf"]
        self._gen.set_state(state["generator"])
        self._ended = state.get("ended", ~self._all)  # (a state saved before NEXT_STEP: none pending)
        self._any_ended = bool(self._ended.any())
        for name, g in self._streams.items():
            g.set_state(state[f"{name}_generator"])
        if self.draw is not None:
            self.draw = state["draw"] if "draw" in state else state[self.task.draw_name]  # (earlier key: draw_name)
            self._set_episode()

    @property
    def step_at_b(self) -> Tensor:
        """(N,) long: the control step of state B in each env's current episode."""
        return self.episode.step_at_b

    @property
    def end_step(self) -> Tensor:
        """(N,) long: the control steps of each env's current episode (phases 1-4 and the rest)."""
        return self.episode.end_step

    def state_vector(self) -> Tensor:
        """The task's s_t for the current state, (N, state_dim), in its state_names order."""
        return self.task.observe(self.fs, self.model, self.draw, self.prev_action)

    # ------------------------------------------------------------------ internals

    def _seed(self, seed: int) -> None:
        self._gen.manual_seed(seed)
        for name, g in self._streams.items():
            g.manual_seed(seeds.stream(seed, seeds.OFFSETS[name]))

    def _set_episode(self) -> None:
        """The per-env episode of the task's draw: reference, B, end, gust, vehicle (a model view for readers)."""
        self.episode = ep = self.task.episode(self.draw)
        self._vehicle = () if ep.vehicle is None else (ep.vehicle,)
        if ep.vehicle is not None:  # what the step flies; the controller keeps the nominal parameters
            self.model = dataclasses.replace(self._nominal_model, dyn=ep.vehicle.apply(self._nominal_model.dyn))
        self._limit = ep.end_step
        if self.cfg.max_episode_steps is not None:
            self._limit = self._limit.clamp(max=self.cfg.max_episode_steps)

    def _push_obs(self) -> Tensor:
        """Append s_t to the history and return the flattened stack (N, history * state_dim)."""
        s = self.state_vector()
        self.history_buf = torch.cat((self.history_buf[:, 1:], s.unsqueeze(1)), dim=1)
        return self.history_buf.reshape(self.num_envs, -1)


class FlySquirrelEnv(gym.Env):
    """One drone as a plain `gymnasium.Env` (numpy in and out), over a one-env `FlySquirrelVecEnv`.

    For tools that expect the single-env API (and `gymnasium.utils.env_checker.check_env`);
    training uses the batched env directly. compile=True: the fast path for one drone, the compiled step
    (~45 s to compile on 2 cores, then ~3x less CPU per step; `flysquirrel bench rollout --workloads gym`).
    """

    metadata = {"render_modes": []}

    def __init__(self, cfg: EnvConfig = EnvConfig(num_envs=1), flight: FlightConfig = FlightConfig(), *,
                 seed: int = 0, compile: bool = False) -> None:
        cfg = dataclasses.replace(cfg, num_envs=1, autoreset="same-step")  # one drone: SAME_STEP, final_obs read
        self.vec = FlySquirrelVecEnv(cfg, flight, seed=seed, compile=compile)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed, options=options)
        return obs[0].cpu().numpy().astype(np.float32), info

    def step(self, action):
        obs, reward, term, trunc, info = self.vec.step(torch.as_tensor(np.asarray(action, dtype=np.float32)))
        out_info = {"reward_terms": {k: float(v[0]) for k, v in info["reward_terms"].items()}}
        if "final_obs" in info:
            obs = info["final_obs"]  # the single-env API returns the terminal observation itself
            out_info["flysquirrel"] = {k: float(v[0]) for k, v in info["final_info"]["flysquirrel"].items()}
        return obs[0].cpu().numpy().astype(np.float32), float(reward[0]), bool(term[0]), bool(trunc[0]), out_info
