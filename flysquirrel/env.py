"""The batched wing-control task, following gymnasium 1.x's `VectorEnv` contract with torch tensors.

The backstepping controller tracks the reference inside every step; the policy commands only the
wings, a in [0, 1] (0 folded, 1 open). Episodes are the reference's phases 1-4 plus the 0.5 s rest;
the end of the reference ends the task (`terminated`); `truncated` only flags an optional shorter
step limit (a time-out, to bootstrap). Autoreset is SAME_STEP, as gymnasium's own vector envs: the
returned observation of a finished env is already its next episode's first one; the last one is in
info["final_obs"] and its episode in info["final_info"], each with its mask ("_final_obs", "_final_info").

Observation: the paper's 12-dim state s_t (SPEC §7, STATE_NAMES), stacked over the last `history`
steps (oldest first) and flattened: (N, history * 12).
    s_t = [vel_b (3) m/s, ang_vel_b (3) rad/s, gravity_b (3), pitch_ref rad, F_x,ref / (m g), a_{t-1}]

Maneuver family (`EnvConfig.maneuvers`, the generalist's task; docs/generalist.md): every episode of every
env draws its reference (T, peak deceleration pitch) from a grid of precomputed references, its mass and
servo-rate scale and the peak of a braking gust; k_L, k_D as always. With `observe_reference` each state
gets the reference appended, s_t = [the 12 above, t - t_B s, T s, peak pitch rad] (MANEUVER_NAMES): 15 per
state. Off (None), the env is the paper's, bit for bit.

Reward (SPEC §7), three named terms, each logged (info["reward_terms"]):
    speed_at_b      5 v_B
    speed_decrease  10 |v_B - v_E|
    action_rate     -0.275 sum_t |a_t - a_{t-1}|
`form="dense"` (default) pays the first two as increments that telescope to the same sums:
5 (u_{t+1} - u_t) while accelerating (sum = 5 v_B, u_0 = 0) and 10 (u_t - u_{t+1}) after B
(sum = 10 (v_B - v_E)), so the credit reaches early steps under gamma = 0.99. `form="sparse"` pays
5 v_B at B and 10 |v_B - v_E| at the end, as the paper writes it. The form is chosen at construction.

Host syncs: one per step (whether an episode ended or the state went non-finite, read together), as
Isaac Lab's reset check; everything else stays on the device.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode
from torch import Tensor

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, RewardConfig, TrajectoryConfig
from flysquirrel.errors import ConfigError, SimulationError
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn, reference_at
from flysquirrel.sim.rotation import gravity_in_body, quat_rotate_inverse
from flysquirrel.sim.trajectory import reference_table

STATE_NAMES = (
    "vel_b_x",
    "vel_b_y",
    "vel_b_z",  # m/s, body FRD
    "ang_vel_b_x",
    "ang_vel_b_y",
    "ang_vel_b_z",  # rad/s, body FRD
    "gravity_b_x",
    "gravity_b_y",
    "gravity_b_z",  # unit vector, world +z (down) in the body frame
    "pitch_ref",  # rad, theta_ref = -atan(F_x,ref / (m g))
    "force_ref",  # 1, F_x,ref / (m g)
    "prev_action",  # 1, a_{t-1} in [0, 1]
)
"""The paper's state s_t (SPEC §7), in order: the one definition of the observation layout."""
STATE_DIM = len(STATE_NAMES)
HISTORY = 3
"""States per observation: s_{t-2}, s_{t-1}, s_t (paper §III-B)."""
GRAVITY_X = STATE_NAMES.index("gravity_b_x")
PREV_ACTION = STATE_NAMES.index("prev_action")
MANEUVER_NAMES = (
    "time_rel_b_s",  # s, t - t_B of the episode's reference (< 0 while accelerating)
    "ref_duration_s",  # s, its T (phases 1-4)
    "ref_decel_pitch",  # rad, its peak deceleration pitch (state C)
)
"""What a state gains with `ManeuverConfig.observe_reference`, appended after STATE_NAMES."""
MANEUVER_SEED_OFFSET = 0x6D616E
"""The maneuver draws have their own generator, seeded seed + this: the lift/drag draws of a seed are the same
with and without the family."""


@dataclass
class ManeuverDraw:
    """Each env's maneuver in its current episode (EnvConfig.maneuvers), (N,) each."""

    ref_idx: Tensor  # long, index into ManeuverConfig.references (the flight model's dur_idx)
    mass_scale: Tensor  # simulated mass / nominal mass
    servo_rate_scale: Tensor  # servo rate limit / nominal
    gust_peak_m_s: Tensor  # peak A of the 1-cosine braking gust, m/s (< 0: head wind)


def maneuver_model(
    flight: FlightConfig, maneuvers: ManeuverConfig, *, trajectory: TrajectoryConfig | None = None, device=None,
    dtype=torch.float32,
) -> FlightModel:
    """The flight model with one reference table per (T, peak pitch) of the family's grid, in the order of
    `maneuvers.references` (FlightModel.build varies T only)."""
    base = trajectory or TrajectoryConfig()
    weight_n = flight.vehicle.weight_n
    tables = [
        reference_table(dataclasses.replace(base, duration_s=d, decel_pitch_deg=p), weight_n=weight_n,
                        dt_s=flight.sim.control_dt_s, device=device, dtype=dtype)
        for d, p in maneuvers.references
    ]
    return FlightModel.from_rows(
        flight, durations_s=[d for d, _ in maneuvers.references], times=[t.times for t in tables],
        pitch=[t.pitch for t in tables], pitch_rate=[t.pitch_rate for t in tables],
        pitch_acc=[t.pitch_acc for t in tables], force_ref=[t.force_x_n / weight_n for t in tables],
        step_at_b=[t.step_at_b for t in tables], device=device, dtype=dtype,
    )


def state_bounds(trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of s_t (12,): finite where the physics bounds it (gravity direction, the references,
    the action), +-inf for the velocities and rates."""
    lo = np.full(STATE_DIM, -np.inf, dtype=np.float32)
    hi = np.full(STATE_DIM, np.inf, dtype=np.float32)
    lo[GRAVITY_X : GRAVITY_X + 3], hi[GRAVITY_X : GRAVITY_X + 3] = -1.0, 1.0
    i = STATE_NAMES.index("pitch_ref")
    lo[i], hi[i] = math.radians(trajectory.accel_pitch_deg), math.radians(trajectory.decel_pitch_deg)
    i = STATE_NAMES.index("force_ref")  # F_x / (m g) = -tan(theta_ref)
    lo[i] = -math.tan(math.radians(trajectory.decel_pitch_deg))
    hi[i] = -math.tan(math.radians(trajectory.accel_pitch_deg))
    lo[PREV_ACTION], hi[PREV_ACTION] = 0.0, 1.0
    return lo, hi


def dense_terms(w: RewardConfig, u0, u1, accelerating, at_b, end, speed_at_b) -> tuple[Tensor, Tensor]:
    """5 (u1 - u0) while accelerating, 10 (u0 - u1) after: they telescope to 5 v_B and 10 (v_B - v_E)."""
    zero = torch.zeros_like(u1)
    return (torch.where(accelerating, w.speed_at_b * (u1 - u0), zero),
            torch.where(accelerating, zero, w.speed_decrease * (u0 - u1)))


def sparse_terms(w: RewardConfig, u0, u1, accelerating, at_b, end, speed_at_b) -> tuple[Tensor, Tensor]:
    """5 v_B at B, 10 |v_B - v_E| at the end (the paper's form)."""
    zero = torch.zeros_like(u1)
    return (torch.where(at_b, w.speed_at_b * u1, zero),
            torch.where(end, w.speed_decrease * (speed_at_b - u1).abs(), zero))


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
        self.maneuvers = cfg.maneuvers
        if self.maneuvers is None:
            self.model = model or FlightModel.build(
                flight, cfg.durations_s, trajectory=cfg.trajectory, device=self.device, dtype=self.dtype
            )
        else:
            self.model = model or maneuver_model(flight, self.maneuvers, trajectory=cfg.trajectory,
                                                 device=self.device, dtype=self.dtype)
            if len(self.model.times) != len(self.maneuvers.references):
                raise ConfigError(f"the model has {len(self.model.times)} references, the maneuver family "
                                  f"{len(self.maneuvers.references)}; build it with env.maneuver_model")
            if compile:
                raise ConfigError("compile=True with maneuvers: the per-episode physics would recompile; use eager")
        self.num_envs = n = cfg.num_envs
        self._observe_maneuver = self.maneuvers is not None and self.maneuvers.observe_reference
        self.state_dim = STATE_DIM + (len(MANEUVER_NAMES) if self._observe_maneuver else 0)
        """Values per state of the observation: 12, or 15 with the maneuver's reference observed."""
        low, high = state_bounds(cfg.trajectory) if self.maneuvers is None else _maneuver_bounds(cfg, self.state_dim)
        self.single_observation_space = gym.spaces.Box(
            np.tile(low, cfg.history), np.tile(high, cfg.history), (cfg.history * self.state_dim,), np.float32
        )
        self.single_action_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)
        self._step_fn = build_step_fn(self.model, compile=compile)  # compile: torch.compile (inductor)
        self._reward_fn = dense_terms if cfg.reward.form == "dense" else sparse_terms
        kw = {"device": self.device, "dtype": self.dtype}
        self._dur_idx = torch.arange(n, device=self.device) % len(cfg.durations_s)
        self._step_at_b = self.model.step_at_b[self._dur_idx]  # (N,) long
        self._end_step = self.model.num_steps[self._dur_idx]
        self._limit = self._end_step
        if cfg.max_episode_steps is not None:
            self._limit = self._limit.clamp(max=cfg.max_episode_steps)
        self._wind_w = torch.tensor(cfg.wind_w, **kw).expand(n, 3).contiguous()
        self._gust = None
        if cfg.gust_peak_m_s:  # (peak (N,), t_B (N,), t_D (N,)): the 1-cosine gust of EnvConfig
            block = n // len(cfg.gust_peak_m_s)
            times = self.model.times
            self._gust = (
                torch.tensor(cfg.gust_peak_m_s, **kw).repeat_interleave(block),
                torch.tensor([t.t_b for t in times], **kw)[self._dur_idx],
                torch.tensor([t.t_d for t in times], **kw)[self._dur_idx],
            )
        self._gen = torch.Generator(device=self.device)
        self._gen.manual_seed(seed)
        if self.maneuvers is not None:  # the nominal physics and the reference's knots per reference
            self._maneuver_gen = torch.Generator(device=self.device)
            self._maneuver_gen.manual_seed(seed + MANEUVER_SEED_OFFSET)
            self._nominal_model = self.model
            times = self.model.times
            self._ref_t_b = torch.tensor([t.t_b for t in times], **kw)
            self._ref_t_d = torch.tensor([t.t_d for t in times], **kw)
            self._ref_pitch = torch.tensor([math.radians(p) for _, p in self.maneuvers.references], **kw)
            self.maneuver = self._draw_maneuvers()
            self._apply_maneuvers()
        self.fs = FlightState.initial(self.model, self._dur_idx)
        self.coef_scale = torch.ones(n, 2, **kw)
        self.prev_action = torch.zeros(n, **kw)
        self.speed_at_b = torch.zeros(n, **kw)
        self.history_buf = torch.zeros(n, cfg.history, self.state_dim, **kw)
        self.last_thrust_cmd = torch.zeros(n, 4, **kw)
        self.last_saturated = torch.zeros(n, dtype=torch.bool, device=self.device)
        self._all = torch.ones(n, dtype=torch.bool, device=self.device)

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Tensor, dict]:
        if seed is not None:
            self._gen.manual_seed(seed)
            if self.maneuvers is not None:
                self._maneuver_gen.manual_seed(seed + MANEUVER_SEED_OFFSET)
        return self.reset_envs(self._all), {}

    def step(self, actions: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor, dict]:
        """1. clip the action to [0, 1]; 2. fly one control period; 3. reward terms;
        4. terminated / truncated; 5. observation; 6. reset the finished envs (SAME_STEP)."""
        action = torch.as_tensor(actions, device=self.device, dtype=self.dtype).reshape(self.num_envs)
        action = action.clamp(0.0, 1.0)
        speed_before = self.fs.vehicle.vel_w[:, 0]
        step_before = self.fs.step
        self.fs, self.last_thrust_cmd, self.last_saturated = self._step_fn(
            self.fs, action, self.coef_scale, self.wind_at(step_before)
        )
        speed = self.fs.vehicle.vel_w[:, 0]
        self.speed_at_b = torch.where(self.fs.step == self._step_at_b, speed, self.speed_at_b)
        end = self.fs.step >= self._end_step
        truncated = (self.fs.step >= self._limit) & ~end
        speed_at_b_term, decrease_term = self._reward_fn(
            self.cfg.reward, speed_before, speed, step_before < self._step_at_b,
            step_before + 1 == self._step_at_b, end, self.speed_at_b,
        )
        terms = {
            "speed_at_b": speed_at_b_term,
            "speed_decrease": decrease_term,
            "action_rate": -self.cfg.reward.action_rate * (action - self.prev_action).abs(),
        }
        reward = terms["speed_at_b"] + terms["speed_decrease"] + terms["action_rate"]
        self.prev_action = action
        obs = self._push_obs()
        done = end | truncated
        bad = ~torch.isfinite(obs).all(dim=-1)
        any_done, any_bad = torch.stack((done.any(), bad.any())).tolist()  # the step's one host sync
        if any_bad:
            self._raise_nonfinite(bad)
        info: dict = {"reward_terms": terms}
        if any_done:
            episode = {"v_B": self.speed_at_b.clone(), "v_E": speed.clone(),
                       "decreased_velocity": self.speed_at_b - speed}
            info.update({
                "final_obs": obs, "_final_obs": done,
                "final_info": {"episode": episode, "_episode": done, "flight_state": self.fs}, "_final_info": done,
            })
            if self.maneuvers is not None:
                info["final_info"]["maneuver"] = self.maneuver  # the finished episodes' draws (reset replaces it)
            obs = self.reset_envs(done)
        return obs, reward, end, truncated, info

    def wind_at(self, step: Tensor) -> Tensor:
        """Air velocity over the control period starting at `step`, world frame, (N, 3) m/s: the constant
        wind plus the gust of EnvConfig.gust_peak_m_s (evaluated at the period's start)."""
        if self._gust is None:
            return self._wind_w
        peak, t_b, t_d = self._gust
        s = (step.to(self.dtype) * self.model.dt_s - t_b) / (t_d - t_b)
        inside = (s >= 0.0) & (s <= 1.0)
        gust_x = torch.where(inside, 0.5 * peak * (1.0 - torch.cos(2.0 * math.pi * s)), torch.zeros_like(s))
        zero = torch.zeros_like(gust_x)
        return self._wind_w + torch.stack((gust_x, zero, zero), dim=-1)

    def reset_envs(self, mask: Tensor) -> Tensor:
        """Start a new episode in the envs of `mask` (N,) now; returns the observation of all envs."""
        if self.maneuvers is not None:  # a new maneuver first: it sets the reference and the hover thrust
            self.maneuver = _where_state(mask, self._draw_maneuvers(), self.maneuver)
            self._apply_maneuvers()
        fresh = FlightState.initial(self.model, self._dur_idx)
        self.fs = _where_state(mask, fresh, self.fs)
        lo, hi = self.flight.aero.coef_scale_range
        if self.cfg.randomize_coefs:
            rows = self.num_envs // self.cfg.coef_repeat
            u = torch.rand(rows, 2, generator=self._gen, device=self.device, dtype=self.dtype)
            scale = lo + (hi - lo) * u.repeat(self.cfg.coef_repeat, 1)
        else:
            scale = torch.ones_like(self.coef_scale)
        m = mask.unsqueeze(-1)
        self.coef_scale = torch.where(m, scale, self.coef_scale)
        self.prev_action = torch.where(mask, torch.zeros_like(self.prev_action), self.prev_action)
        self.speed_at_b = torch.where(mask, torch.zeros_like(self.speed_at_b), self.speed_at_b)
        # history at reset: s_0 repeated (the same padding the demonstration windows use)
        s0 = self.state_vector().unsqueeze(1).expand(-1, self.cfg.history, -1)
        self.history_buf = torch.where(m.unsqueeze(-1), s0, self.history_buf)
        return self.history_buf.reshape(self.num_envs, -1).clone()

    def state_dict(self) -> dict:
        """Everything that decides the next steps (flight, coefficients, history, RNG): an exact resume."""
        state = {
            "fs": self.fs,
            "coef_scale": self.coef_scale,
            "prev_action": self.prev_action,
            "speed_at_b": self.speed_at_b,
            "history_buf": self.history_buf,
            "generator": self._gen.get_state(),
        }
        if self.maneuvers is not None:
            state["maneuver"], state["maneuver_generator"] = self.maneuver, self._maneuver_gen.get_state()
        return state

    def load_state_dict(self, state: dict) -> None:
        self.fs, self.coef_scale, self.prev_action = state["fs"], state["coef_scale"], state["prev_action"]
        self.speed_at_b, self.history_buf = state["speed_at_b"], state["history_buf"]
        self._gen.set_state(state["generator"])
        if self.maneuvers is not None:
            self.maneuver = state["maneuver"]
            self._maneuver_gen.set_state(state["maneuver_generator"])
            self._apply_maneuvers()

    @property
    def step_at_b(self) -> Tensor:
        """(N,) long: the control step of state B in each env's current episode."""
        return self._step_at_b

    @property
    def end_step(self) -> Tensor:
        """(N,) long: the control steps of each env's current episode (phases 1-4 and the rest)."""
        return self._end_step

    def state_vector(self) -> Tensor:
        """The paper's 12-dim s_t for the current state, (N, 12), in STATE_NAMES order; (N, 15) with the
        maneuver's reference observed (MANEUVER_NAMES appended)."""
        v = self.fs.vehicle
        pitch_ref, _, _, force_ref = reference_at(self.model, self.fs.step, self.fs.dur_idx)
        parts = (
            quat_rotate_inverse(v.quat_wb, v.vel_w),
            v.ang_vel_b,
            gravity_in_body(v.quat_wb),
            pitch_ref.unsqueeze(-1),
            force_ref.unsqueeze(-1),
            self.prev_action.unsqueeze(-1),
        )
        if self._observe_maneuver:
            parts = (*parts, self._maneuver_state())
        return torch.cat(parts, dim=-1)

    # ------------------------------------------------------------------ internals

    def _draw_maneuvers(self) -> ManeuverDraw:
        """A fresh maneuver for every env (N,), env i gets draw i % (num_envs / coef_repeat) (as the coefficients)."""
        mc, rep = self.maneuvers, self.cfg.coef_repeat
        u = torch.rand(self.num_envs // rep, 5, generator=self._maneuver_gen, device=self.device, dtype=self.dtype)
        u = u.repeat(rep, 1)
        i_dur = (u[:, 0] * mc.duration_steps).long().clamp(max=mc.duration_steps - 1)
        i_pitch = (u[:, 1] * mc.decel_pitch_steps).long().clamp(max=mc.decel_pitch_steps - 1)
        (m_lo, m_hi), (s_lo, s_hi) = mc.mass_scale_range, mc.servo_rate_scale_range
        return ManeuverDraw(
            ref_idx=i_dur * mc.decel_pitch_steps + i_pitch,  # duration-major, as ManeuverConfig.references
            mass_scale=m_lo + (m_hi - m_lo) * u[:, 2],
            servo_rate_scale=s_lo + (s_hi - s_lo) * u[:, 3],
            gust_peak_m_s=mc.gust_peak_max_m_s * (2.0 * u[:, 4] - 1.0),
        )

    def _apply_maneuvers(self) -> None:
        """Set the per-env physics, reference and gust of self.maneuver. The controller keeps the nominal
        parameters (FlightModel.ctrl), as in the reality-gap experiment; the step is rebuilt (eager)."""
        m, dyn = self.maneuver, self._nominal_model.dyn
        self.model = dataclasses.replace(self._nominal_model, dyn=dataclasses.replace(
            dyn, mass_kg=dyn.mass_kg * m.mass_scale, servo_rate_per_s=dyn.servo_rate_per_s * m.servo_rate_scale))
        self._step_fn = build_step_fn(self.model)
        self._dur_idx = m.ref_idx
        self._step_at_b = self.model.step_at_b[m.ref_idx]
        self._end_step = self.model.num_steps[m.ref_idx]
        self._limit = self._end_step
        if self.cfg.max_episode_steps is not None:
            self._limit = self._limit.clamp(max=self.cfg.max_episode_steps)
        self._gust = (m.gust_peak_m_s, self._ref_t_b[m.ref_idx], self._ref_t_d[m.ref_idx])

    def _maneuver_state(self) -> Tensor:
        """(N, 3): t - t_B s, T s, peak pitch rad of each env's reference (MANEUVER_NAMES)."""
        idx = self.fs.dur_idx
        t_s = self.fs.step.to(self.dtype) * self.model.dt_s
        return torch.stack((t_s - self._ref_t_b[idx], self._ref_t_d[idx], self._ref_pitch[idx]), dim=-1)

    def _push_obs(self) -> Tensor:
        """Append s_t to the history and return the flattened stack (N, history * 12)."""
        s = self.state_vector()
        self.history_buf = torch.cat((self.history_buf[:, 1:], s.unsqueeze(1)), dim=1)
        return self.history_buf.reshape(self.num_envs, -1)

    def _raise_nonfinite(self, bad: Tensor) -> None:
        ids = bad.nonzero().flatten().tolist()
        raise SimulationError(
            f"non-finite state in env ids {ids[:20]} at steps {self.fs.step[bad][:20].tolist()}; "
            "check the config (gains, dt, substeps)"
        )


def _maneuver_bounds(cfg: EnvConfig, state_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """state_bounds over the family's pitch range, with the reference's entries when they are observed."""
    mc = cfg.maneuvers
    lo, hi = state_bounds(dataclasses.replace(cfg.trajectory, decel_pitch_deg=mc.decel_pitch_range_deg[1]))
    if state_dim == STATE_DIM:
        return lo, hi
    extra_lo = np.array([-np.inf, mc.duration_range_s[0], math.radians(mc.decel_pitch_range_deg[0])], np.float32)
    extra_hi = np.array([np.inf, mc.duration_range_s[1], math.radians(mc.decel_pitch_range_deg[1])], np.float32)
    return np.concatenate((lo, extra_lo)), np.concatenate((hi, extra_hi))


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
    training uses the batched env directly. compile=True: the fast path for one drone, the compiled step
    (~45 s to compile on 2 cores, then ~3x less CPU per step; `flysquirrel bench rollout --workloads gym`).
    """

    metadata = {"render_modes": []}

    def __init__(
        self, cfg: EnvConfig = EnvConfig(num_envs=1), flight: FlightConfig = FlightConfig(), *, seed: int = 0,
        compile: bool = False,
    ) -> None:
        if cfg.num_envs != 1:
            cfg = dataclasses.replace(cfg, num_envs=1)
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
            out_info["episode"] = {k: float(v[0]) for k, v in info["final_info"]["episode"].items()}
        return (
            obs[0].cpu().numpy().astype(np.float32),
            float(reward[0]),
            bool(term[0]),
            bool(trunc[0]),
            out_info,
        )
