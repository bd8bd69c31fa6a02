"""The paper's task: fly the four-phase reference of one of a few durations and brake with the wings.

Reference bank: one table per duration of `EnvConfig.durations_s`; env i flies durations_s[i % len] in
every episode. Per episode only k_L, k_D ~ U(aero.coef_scale_range) are drawn (the env's generator, paper
'randomization'); the optional gusts of `EnvConfig.gust_peak_m_s` are fixed per block of envs.

State (SPEC §7, STATE_NAMES), stacked over the last `history` steps (oldest first):
    s_t = [vel_b (3) m/s, ang_vel_b (3) rad/s, gravity_b (3), pitch_ref rad, F_x,ref / (m g), a_{t-1}]

Reward (SPEC §7), three named terms:
    speed_at_b      5 v_B
    speed_decrease  10 |v_B - v_E|
    action_rate     -0.275 sum_t |a_t - a_{t-1}|
`form="dense"` (default) pays the first two as increments that telescope to the same sums:
5 (u_{t+1} - u_t) while accelerating (sum = 5 v_B, u_0 = 0) and 10 (u_t - u_{t+1}) after B
(sum = 10 (v_B - v_E)), so the credit reaches early steps under gamma = 0.99. `form="sparse"` pays
5 v_B at B and 10 |v_B - v_E| at the end, as the paper writes it. The form is chosen at construction.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import EnvConfig, FlightConfig, RewardConfig, TrajectoryConfig
from flysquirrel.sim.flight import FlightModel, FlightState, reference_at
from flysquirrel.sim.rotation import gravity_in_body, quat_rotate_inverse
from flysquirrel.tasks.base import Episode, uniform_blocks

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
DIFFERENTIAL_ACTION_NAMES = ("prev_action_left", "prev_action_right")
"""a_{t-1} of the two wings (EnvConfig.wings = 'differential'), in place of prev_action, in [0, 1] each."""
STATE_DIM = len(STATE_NAMES)
GRAVITY_X = STATE_NAMES.index("gravity_b_x")
PREV_ACTION = STATE_NAMES.index("prev_action")
TERMS = ("speed_at_b", "speed_decrease", "action_rate")
"""The reward terms, in the order of info["reward_terms"]."""


def state_names(wings: str = "symmetric") -> tuple[str, ...]:
    """The state's layout for the action layout: STATE_NAMES, its last entry (a_{t-1}) one per wing when
    'differential' (13 values: ..., prev_action_left, prev_action_right)."""
    return STATE_NAMES if wings == "symmetric" else (*STATE_NAMES[:-1], *DIFFERENTIAL_ACTION_NAMES)


def state_bounds(trajectory: TrajectoryConfig, wings: str = "symmetric") -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of s_t (12,), (13,) for two wings: finite where the physics bounds it (gravity direction,
    the references, the action), +-inf for the velocities and rates."""
    lo = np.full(STATE_DIM, -np.inf, dtype=np.float32)
    hi = np.full(STATE_DIM, np.inf, dtype=np.float32)
    lo[GRAVITY_X : GRAVITY_X + 3], hi[GRAVITY_X : GRAVITY_X + 3] = -1.0, 1.0
    i = STATE_NAMES.index("pitch_ref")
    lo[i], hi[i] = math.radians(trajectory.accel_pitch_deg), math.radians(trajectory.decel_pitch_deg)
    i = STATE_NAMES.index("force_ref")  # F_x / (m g) = -tan(theta_ref)
    lo[i] = -math.tan(math.radians(trajectory.decel_pitch_deg))
    hi[i] = -math.tan(math.radians(trajectory.accel_pitch_deg))
    lo[PREV_ACTION], hi[PREV_ACTION] = 0.0, 1.0
    if wings != "symmetric":  # the right wing's a_{t-1}, after the left one's
        lo, hi = np.append(lo, np.float32(0.0)), np.append(hi, np.float32(1.0))
    return lo, hi


def paper_state(fs: FlightState, model: FlightModel, prev_action: Tensor) -> Tensor:
    """The paper's s_t of the current state, (N, 12) in STATE_NAMES order; prev_action (N,), or (N, 2) for two
    wings: (N, 13), `state_names('differential')`."""
    v = fs.vehicle
    pitch_ref, _, _, force_ref = reference_at(model, fs.step, fs.dur_idx)
    return torch.cat((
        quat_rotate_inverse(v.quat_wb, v.vel_w),
        v.ang_vel_b,
        gravity_in_body(v.quat_wb),
        pitch_ref.unsqueeze(-1),
        force_ref.unsqueeze(-1),
        prev_action.unsqueeze(-1) if prev_action.dim() == 1 else prev_action,
    ), dim=-1)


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


def reward_terms(w: RewardConfig, speed_before: Tensor, speed: Tensor, step_before: Tensor, ep: Episode,
                 end: Tensor, speed_at_b: Tensor, action: Tensor, prev_action: Tensor) -> dict[str, Tensor]:
    """The three named terms of one step (module docstring), (N,) each; u = forward speed vel_w_x, m/s.
    Two wings' actions (N, 2): the action rate takes the mean of the wings' changes, -0.275 (|da_L| + |da_R|) / 2,
    so equal commands score as the one command of the paper (a symmetric schedule keeps its reward)."""
    form = dense_terms if w.form == "dense" else sparse_terms
    speed_at_b_term, decrease_term = form(w, speed_before, speed, step_before < ep.step_at_b,
                                          step_before + 1 == ep.step_at_b, end, speed_at_b)
    return {"speed_at_b": speed_at_b_term, "speed_decrease": decrease_term,
            "action_rate": -w.action_rate * _action_change(action, prev_action)}


def _action_change(action: Tensor, prev_action: Tensor) -> Tensor:
    """|a_t - a_{t-1}| (N,); its mean over the wings for (N, 2) actions."""
    change = (action - prev_action).abs()
    return change if change.dim() == 1 else change.mean(-1)


def coef_scale_draw(cfg: EnvConfig, flight: FlightConfig, generator: torch.Generator, like: Tensor) -> Tensor:
    """k_L, k_D of a new episode per env (N, 2): U(aero.coef_scale_range) in blocks of coef_repeat envs, or 1."""
    if not cfg.randomize_coefs:
        return torch.ones_like(like)
    lo, hi = flight.aero.coef_scale_range
    return lo + (hi - lo) * uniform_blocks(cfg.num_envs, cfg.coef_repeat, 2, generator, device=like.device,
                                           dtype=like.dtype)


class BrakeTask:
    """The paper's task (module docstring) for an `EnvConfig` without maneuvers."""

    streams: tuple[str, ...] = ()

    def __init__(self, cfg: EnvConfig, flight: FlightConfig, *, model: FlightModel | None = None, device=None,
                 dtype=torch.float32) -> None:
        self.cfg, self.history = cfg, cfg.history
        self.model = model or FlightModel.build(flight, cfg.durations_s, trajectory=cfg.trajectory, device=device,
                                                dtype=dtype)
        n, kw = cfg.num_envs, {"device": device, "dtype": dtype}
        ref_idx = torch.arange(n, device=device) % len(cfg.durations_s)
        gust = None
        if cfg.gust_peak_m_s:  # (peak (N,), t_B (N,), t_D (N,)): the 1-cosine gust of EnvConfig, per block
            times = self.model.times
            gust = (torch.tensor(cfg.gust_peak_m_s, **kw).repeat_interleave(n // len(cfg.gust_peak_m_s)),
                    torch.tensor([t.t_b for t in times], **kw)[ref_idx],
                    torch.tensor([t.t_d for t in times], **kw)[ref_idx])
        self._episode = Episode(ref_idx=ref_idx, step_at_b=self.model.step_at_b[ref_idx],
                                end_step=self.model.num_steps[ref_idx], gust=gust, vehicle=None)

    @property
    def state_names(self) -> tuple[str, ...]:
        """STATE_NAMES, with a_{t-1} one per wing for EnvConfig.wings = 'differential' (a subclass may set its own)."""
        return state_names(self.cfg.wings)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return state_bounds(self.cfg.trajectory, self.cfg.wings)

    def first_draw(self, num_envs: int, generators: dict[str, torch.Generator]) -> None:
        return None  # every episode of an env flies the same reference: nothing to draw but k_L, k_D

    def sample(self, mask: Tensor, generators: dict[str, torch.Generator], draw: None) -> None:
        return None

    def episode(self, draw: None) -> Episode:
        return self._episode

    def observe(self, fs: FlightState, model: FlightModel, draw: None, prev_action: Tensor) -> Tensor:
        return paper_state(fs, model, prev_action)

    def reward_terms(self, *args, **kwargs) -> dict[str, Tensor]:
        return reward_terms(self.cfg.reward, *args, **kwargs)

    def final_info(self, draw: None) -> dict:
        return {}
