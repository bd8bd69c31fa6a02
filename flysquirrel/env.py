"""The batched wing-control task, following gymnasium 1.x's `VectorEnv` contract with torch tensors.

The backstepping controller tracks the reference inside every step; the policy commands only the
wings, a in [0, 1] (0 folded, 1 open). Episodes are the reference's phases 1-4 plus the 0.5 s rest;
the end of the reference ends the task (`terminated`); `truncated` only flags an optional shorter
step limit (a time-out, to bootstrap). Autoreset is SAME_STEP: the returned observation of a
finished env is already its next episode's first one, the last one is in info["final_obs"].

Observation: the paper's 12-dim state s_t (SPEC §7), stacked over the last `history` steps
(oldest first) and flattened: (N, history * 12).
    s_t = [vel_b (3) m/s, ang_vel_b (3) rad/s, gravity_b (3), pitch_ref rad, F_x,ref / (m g), a_{t-1}]

Reward (SPEC §7), three named terms, each logged (info["reward_terms"]):
    speed_at_b      5 v_B
    speed_decrease  10 |v_B - v_E|
    action_rate     -0.275 sum_t |a_t - a_{t-1}|
`form="dense"` (default) pays the first two as increments that telescope to the same sums:
5 (u_{t+1} - u_t) while accelerating (sum = 5 v_B, u_0 = 0) and 10 (u_t - u_{t+1}) after B
(sum = 10 (v_B - v_E)), so the credit reaches early steps under gamma = 0.99. `form="sparse"` pays
5 v_B at B and 10 |v_B - v_E| at the end, as the paper writes it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import Tensor

from flysquirrel.config import FlightConfig, TrajectoryConfig
from flysquirrel.errors import ConfigError, SimulationError
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn, reference_at
from flysquirrel.sim.rotation import gravity_in_body, quat_rotate_inverse

STATE_DIM = 12


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights (paper §III-B: 5, 10, -0.275 'fixed across all tasks') and their form."""

    speed_at_b: float = 5.0
    """Weight on v_B, the forward speed at the end of acceleration, per m/s."""
    speed_decrease: float = 10.0
    """Weight on |v_B - v_E|, the speed lost during deceleration, per m/s."""
    action_rate: float = 0.275
    """Penalty on |a_t - a_{t-1}| per step (subtracted)."""
    form: str = "dense"
    """'dense' (telescoped increments, default) or 'sparse' (paid at B and at the end)."""

    def __post_init__(self) -> None:
        if self.form not in ("dense", "sparse"):
            raise ConfigError(f"reward.form must be 'dense' or 'sparse', got {self.form!r}")


@dataclass(frozen=True)
class EnvConfig:
    """The task: which references, how many envs, randomization, observation history."""

    num_envs: int = 256
    """N, parallel drones."""
    durations_s: tuple[float, ...] = (2.0,)
    """Reference durations T, s; env i flies durations_s[i % len]."""
    randomize_coefs: bool = True
    """Resample k_L, k_D ~ U(aero.coef_scale_range) per episode (paper: 'randomization')."""
    wind_w: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant wind in the world frame, m/s (gust experiments)."""
    history: int = 3
    """States the policy sees: (s_{t-2}, s_{t-1}, s_t) for 3 (paper)."""
    max_episode_steps: int | None = None
    """Optional time-out shorter than the reference (sets `truncated`); None = the reference's end."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {self.num_envs}")
        if not self.durations_s:
            raise ConfigError("durations_s must name at least one duration, e.g. (2.0,)")
        for d in self.durations_s:
            if not d > 0:
                raise ConfigError(f"duration must be > 0 s, got {d}; use e.g. 2.0, 2.3 or 2.6")
        if self.history < 1:
            raise ConfigError(f"history must be >= 1, got {self.history}")


class FlySquirrelVecEnv(gym.vector.VectorEnv):
    """N drones flying the reference; the action is the wing command. Torch tensors in and out."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(
        self,
        cfg: EnvConfig = EnvConfig(),
        flight: FlightConfig = FlightConfig(),
        *,
        model: FlightModel | None = None,
        seed: int = 0,
        compile: bool = False,
    ) -> None:
        self.cfg, self.flight = cfg, flight
        self.device = torch.device(flight.sim.device)
        self.dtype = getattr(torch, flight.sim.dtype)
        self.model = model or FlightModel.build(
            flight, cfg.durations_s, trajectory=cfg.trajectory, device=self.device, dtype=self.dtype
        )
        self.num_envs = cfg.num_envs
        obs_dim = cfg.history * STATE_DIM
        self.single_observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        self.single_action_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self._step_fn = build_step_fn(self.model, compile=compile)  # compile: torch.compile (inductor)
        n = self.num_envs
        self._dur_idx = torch.arange(n, device=self.device) % len(cfg.durations_s)
        self._wind_w = (
            torch.tensor(cfg.wind_w, device=self.device, dtype=self.dtype).expand(n, 3).contiguous()
        )
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(seed)
        self._limit = self.model.num_steps[self._dur_idx]
        if cfg.max_episode_steps is not None:
            self._limit = self._limit.clamp(max=cfg.max_episode_steps)
        self.fs = FlightState.initial(self.model, self._dur_idx)
        self.coef_scale = torch.ones(n, 2, device=self.device, dtype=self.dtype)
        self.prev_action = torch.zeros(n, device=self.device, dtype=self.dtype)
        self.speed_b = torch.zeros(n, device=self.device, dtype=self.dtype)
        self.history_buf = torch.zeros(n, cfg.history, STATE_DIM, device=self.device, dtype=self.dtype)
        self.last_thrust_cmd = torch.zeros(n, 4, device=self.device, dtype=self.dtype)
        self.last_saturated = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._all = torch.ones(n, dtype=torch.bool, device=self.device)
        self.coef_repeat = 1
        """Blocks of envs that draw the same coefficients: env i gets draw i % (N / coef_repeat), so C
        controllers flown side by side in one batch (evaluate.fly_blocks) meet the same drones."""

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Tensor, dict]:
        if seed is not None:
            self._gen.manual_seed(seed)
        return self.reset_envs(self._all), {}

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        """1. clip the action to [0, 1]; 2. fly one control period; 3. reward terms;
        4. terminated / truncated; 5. observation; 6. reset the finished envs (SAME_STEP)."""
        action = torch.as_tensor(actions, device=self.device, dtype=self.dtype).reshape(self.num_envs)
        action = action.clamp(0.0, 1.0)
        speed_before = self.fs.vehicle.vel_w[:, 0]
        step_before = self.fs.step
        self.fs, self.last_thrust_cmd, self.last_saturated = self._step_fn(
            self.fs, action, self.coef_scale, self._wind_w
        )
        speed = self.fs.vehicle.vel_w[:, 0]
        step_b = self.model.step_b[self._dur_idx]
        self.speed_b = torch.where(self.fs.step == step_b, speed, self.speed_b)
        end = self.fs.step >= self.model.num_steps[self._dur_idx]
        truncated = (self.fs.step >= self._limit) & ~end
        terms = self._reward_terms(speed_before, speed, step_before, step_b, action, end)
        reward = terms["speed_at_b"] + terms["speed_decrease"] + terms["action_rate"]
        self.prev_action = action
        obs = self._push_obs()
        self._check_finite(obs)
        done = end | truncated
        info: dict = {"reward_terms": terms}
        if bool(done.any()):
            info["final_obs"] = obs.clone()
            info["_final_obs"] = done
            info["episode"] = {
                "v_B": self.speed_b.clone(),
                "v_E": speed.clone(),
                "decreased_velocity": self.speed_b - speed,
            }
            info["_episode"] = done
            info["final_state"] = self.fs  # FlightState before the autoreset
            obs = self.reset_envs(done)
        return obs, reward, end, truncated, info

    def reset_envs(self, mask: Tensor) -> Tensor:
        """Start a new episode in the envs of `mask` (N,) now; returns the observation of all envs."""
        self._reset_envs(mask)
        return self.history_buf.reshape(self.num_envs, -1).clone()

    def state_dict(self) -> dict:
        """Everything that decides the next steps (flight, coefficients, history, wind, RNG): an exact resume."""
        return {
            "fs": self.fs,
            "coef_scale": self.coef_scale,
            "prev_action": self.prev_action,
            "speed_b": self.speed_b,
            "history_buf": self.history_buf,
            "wind_w": self._wind_w,
            "generator": self._gen.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.fs, self.coef_scale, self.prev_action = state["fs"], state["coef_scale"], state["prev_action"]
        self.speed_b, self.history_buf, self._wind_w = state["speed_b"], state["history_buf"], state["wind_w"]
        self._gen.set_state(state["generator"])

    def set_wind_w(self, wind_w: Tensor) -> None:
        """Wind in the world frame from the next step on, m/s: (3,) for all envs or (N, 3) per env
        (time-varying gusts: call it before each step)."""
        w = torch.as_tensor(wind_w, device=self.device, dtype=self.dtype)
        self._wind_w = w.expand(self.num_envs, 3).contiguous()

    # ------------------------------------------------------------------ internals

    def _reward_terms(
        self, u0: Tensor, u1: Tensor, step0: Tensor, step_b: Tensor, action: Tensor, end: Tensor
    ) -> dict[str, Tensor]:
        w = self.cfg.reward
        if w.form == "dense":
            accelerating = step0 < step_b
            speed_at_b = torch.where(accelerating, w.speed_at_b * (u1 - u0), torch.zeros_like(u1))
            speed_decrease = torch.where(accelerating, torch.zeros_like(u1), w.speed_decrease * (u0 - u1))
        else:
            at_b = (step0 + 1) == step_b
            speed_at_b = torch.where(at_b, w.speed_at_b * u1, torch.zeros_like(u1))
            speed_decrease = torch.where(
                end, w.speed_decrease * (self.speed_b - u1).abs(), torch.zeros_like(u1)
            )
        action_rate = -w.action_rate * (action - self.prev_action).abs()
        return {"speed_at_b": speed_at_b, "speed_decrease": speed_decrease, "action_rate": action_rate}

    def state_vector(self) -> Tensor:
        """The paper's 12-dim s_t for the current state, (N, 12)."""
        v = self.fs.vehicle
        pitch_ref, _, _, force_ref = reference_at(self.model, self.fs.step, self.fs.dur_idx)
        return torch.cat(
            (
                quat_rotate_inverse(v.quat_wb, v.vel_w),
                v.ang_vel_b,
                gravity_in_body(v.quat_wb),
                pitch_ref.unsqueeze(-1),
                force_ref.unsqueeze(-1),
                self.prev_action.unsqueeze(-1),
            ),
            dim=-1,
        )

    def _push_obs(self) -> Tensor:
        """Append s_t to the history and return the flattened stack (N, history * 12)."""
        s = self.state_vector()
        self.history_buf = torch.cat((self.history_buf[:, 1:], s.unsqueeze(1)), dim=1)
        return self.history_buf.reshape(self.num_envs, -1)

    def _reset_envs(self, mask: Tensor) -> None:
        fresh = FlightState.initial(self.model, self._dur_idx)
        self.fs = _where_state(mask, fresh, self.fs)
        lo, hi = self.flight.aero.coef_scale_range
        if self.cfg.randomize_coefs:
            rows = self.num_envs // self.coef_repeat
            u = torch.rand(rows, 2, generator=self._gen, device=self.device, dtype=self.dtype)
            u = u.repeat(self.coef_repeat, 1)
            scale = lo + (hi - lo) * u
        else:
            scale = torch.ones_like(self.coef_scale)
        m = mask.unsqueeze(-1)
        self.coef_scale = torch.where(m, scale, self.coef_scale)
        self.prev_action = torch.where(mask, torch.zeros_like(self.prev_action), self.prev_action)
        self.speed_b = torch.where(mask, torch.zeros_like(self.speed_b), self.speed_b)
        # history at reset: s_0 repeated (the same padding the demonstration windows use)
        s0 = self.state_vector().unsqueeze(1).expand(-1, self.cfg.history, -1)
        self.history_buf = torch.where(m.unsqueeze(-1), s0, self.history_buf)

    def _check_finite(self, obs: Tensor) -> None:
        bad = ~torch.isfinite(obs).all(dim=-1)
        if bool(bad.any()):
            ids = bad.nonzero().flatten().tolist()
            raise SimulationError(
                f"non-finite state in env ids {ids[:20]} at steps "
                f"{self.fs.step[bad][:20].tolist()}; check the config (gains, dt, substeps)"
            )


def _where_state(mask: Tensor, new, old):
    """Field-wise torch.where over (nested) dataclasses of tensors, mask (N,)."""
    if isinstance(new, Tensor):
        m = mask.reshape(-1, *([1] * (new.dim() - 1)))
        return torch.where(m, new, old)
    return type(new)(
        **{k: _where_state(mask, getattr(new, k), getattr(old, k)) for k in new.__dataclass_fields__}
    )


class FlySquirrelEnv(gym.Env):
    """One drone as a plain `gymnasium.Env` (numpy in and out), over a one-env `FlySquirrelVecEnv`.

    For tools that expect the single-env API (and `gymnasium.utils.env_checker.check_env`);
    training uses the batched env directly.
    """

    metadata = {"render_modes": []}

    def __init__(
        self, cfg: EnvConfig = EnvConfig(num_envs=1), flight: FlightConfig = FlightConfig(), *, seed: int = 0
    ) -> None:
        if cfg.num_envs != 1:
            cfg = EnvConfig(**{**cfg.__dict__, "num_envs": 1})
        self.vec = FlySquirrelVecEnv(cfg, flight, seed=seed)
        self.observation_space = self.vec.single_observation_space
        self.action_space = self.vec.single_action_space

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, info = self.vec.reset(seed=seed, options=options)
        return obs[0].cpu().numpy().astype(np.float32), info

    def step(self, action):
        obs, reward, term, trunc, info = self.vec.step(torch.as_tensor(np.asarray(action, dtype=np.float32)))
        if "final_obs" in info:
            obs = info["final_obs"]  # the single-env API returns the terminal observation itself
        terms = {k: float(v[0]) for k, v in info["reward_terms"].items()}
        out_info = {"reward_terms": terms}
        if "episode" in info:
            out_info["episode"] = {k: float(v[0]) for k, v in info["episode"].items()}
        return (
            obs[0].cpu().numpy().astype(np.float32),
            float(reward[0]),
            bool(term[0]),
            bool(trunc[0]),
            out_info,
        )
