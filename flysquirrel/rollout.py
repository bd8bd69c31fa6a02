"""Fly one episode in every env of a `FlySquirrelVecEnv` with a wing controller, and measure it.

A wing controller is any callable (obs (N, D), step (N,) long) -> wing command (N,) in [0, 1]:
fixed modes, an open-loop schedule (the paper's real-flight protocol) or a policy.
The metrics are the paper's: v_B (forward speed at the end of acceleration), v_E (at the end),
decreased_velocity = v_B - v_E (Table III), plus saturation and tracking.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import DataError
from flysquirrel.sim.flight import FlightState, reference_at
from flysquirrel.sim.rotation import euler_from_quat

WingController = Callable[[Tensor, Tensor], Tensor]


@dataclass
class FlightLog:
    """Time series of the first episode of each env, numpy, K control steps, K + 1 states."""

    time_s: np.ndarray  # (K + 1,)
    pos_w: np.ndarray  # (N, K + 1, 3) m
    vel_w: np.ndarray  # (N, K + 1, 3) m/s
    quat_wb: np.ndarray  # (N, K + 1, 4)
    pitch: np.ndarray  # (N, K + 1) rad
    pitch_ref: np.ndarray  # (N, K + 1) rad
    thrust_n: np.ndarray  # (N, K + 1, 4) N, actual motor thrust
    opening: np.ndarray  # (N, K + 1) actual wing opening
    wing_cmd: np.ndarray  # (N, K) commanded action a_t
    saturated: np.ndarray  # (N, K) bool, a motor command was clipped


def fixed_wings(mode: str, env: FlySquirrelVecEnv) -> WingController:
    """'folded' (0), 'open' (1) or 'after-b' (0 until t_B, then 1)."""
    if mode == "folded":
        return lambda obs, step: torch.zeros(env.num_envs, device=env.device, dtype=env.dtype)
    if mode == "open":
        return lambda obs, step: torch.ones(env.num_envs, device=env.device, dtype=env.dtype)
    if mode == "after-b":
        step_b = env.model.step_b[env.fs.dur_idx]
        return lambda obs, step: (step >= step_b).to(env.dtype)
    raise DataError(f"unknown wing mode {mode!r}; use folded, open, after-b, schedule:FILE or policy:PATH")


def schedule_wings(schedule: np.ndarray, env: FlySquirrelVecEnv) -> WingController:
    """Open-loop replay of an action sequence (K,) or (N, K), one value per control step."""
    sched = torch.as_tensor(np.asarray(schedule), device=env.device, dtype=env.dtype)
    if sched.dim() == 1:
        sched = sched.expand(env.num_envs, -1)
    k = sched.shape[1]

    def ctrl(obs: Tensor, step: Tensor) -> Tensor:
        idx = step.clamp(max=k - 1).unsqueeze(-1)
        return sched.gather(1, idx).squeeze(-1)

    return ctrl


def policy_wings(policy, env: FlySquirrelVecEnv) -> WingController:
    """Closed loop: a policy maps the stacked observation (N, history, 12) -> action (N,) in [0, 1].

    The policy sees its own previous actions (a_{t-1} is part of s_t), as at deployment.
    """
    history = env.cfg.history

    def ctrl(obs: Tensor, step: Tensor) -> Tensor:
        with torch.inference_mode():
            return policy.act(obs.reshape(env.num_envs, history, -1)).reshape(env.num_envs).to(env.dtype)

    return ctrl


def fly_episode(
    env: FlySquirrelVecEnv, wings: WingController, *, seed: int | None = None, record: bool = True
) -> tuple[dict[str, np.ndarray], FlightLog | None]:
    """Reset, fly until every env finished its first episode, return per-env metrics and the log."""
    obs, _ = env.reset(seed=seed)
    n = env.num_envs
    steps = int(env.model.num_steps[env.fs.dur_idx].max())
    done = torch.zeros(n, dtype=torch.bool, device=env.device)
    metrics = {
        k: torch.full((n,), math.nan, device=env.device, dtype=env.dtype)
        for k in ("v_B", "v_E", "decreased_velocity")
    }
    sat_count = torch.zeros(n, device=env.device, dtype=env.dtype)
    sq_err = torch.zeros(n, device=env.device, dtype=env.dtype)
    n_steps = torch.zeros(n, device=env.device, dtype=env.dtype)
    step_b = env.model.step_b[env.fs.dur_idx]
    accel_action_sum = torch.zeros(n, device=env.device, dtype=env.dtype)
    first_open = torch.full((n,), -1, dtype=torch.long, device=env.device)  # first step with a_t >= 0.5
    frames: list[dict[str, Tensor]] = []
    if record:
        frames.append(_frame(env, env.fs))
    for _ in range(steps):
        step_now = env.fs.step.clone()
        action = wings(obs, step_now).reshape(n)
        obs, _, term, trunc, info = env.step(action)
        alive = (~done).to(env.dtype)
        a = action.clamp(0.0, 1.0)
        accel_action_sum += a * alive * (step_now < step_b).to(env.dtype)
        first_open = torch.where((first_open < 0) & (a >= 0.5) & ~done, step_now, first_open)
        sat_count += env.last_saturated.to(env.dtype) * alive
        n_steps += alive
        if record:
            frames[-1]["wing_cmd"] = action.clamp(0.0, 1.0)
            frames[-1]["saturated"] = env.last_saturated
        if "episode" in info:
            first = info["_episode"] & ~done
            for key in metrics:
                metrics[key] = torch.where(first, info["episode"][key], metrics[key])
            done = done | info["_episode"]
        fs = info.get("final_state", env.fs)  # the state before any autoreset
        if record:
            frames.append(_frame(env, fs))
        err = _pitch_error(env, fs)
        sq_err += err * err * alive
        if bool(done.all()):
            break
    out = {k: v.cpu().numpy() for k, v in metrics.items()}
    out["saturation_fraction"] = (sat_count / n_steps).cpu().numpy()
    out["pitch_rmse_deg"] = np.degrees(torch.sqrt(sq_err / n_steps).cpu().numpy())
    out["t_B"] = np.array([env.model.times[int(i)].t_b for i in env.fs.dur_idx.cpu()])
    out["mean_action_accel"] = (accel_action_sum / step_b.to(env.dtype)).cpu().numpy()
    # opening time relative to t_B (s): first a_t >= 0.5; NaN when the wings never open
    opened = first_open.cpu().numpy()
    t_open = np.where(opened >= 0, opened * env.model.dt_s, np.nan)
    out["opening_time_rel_b_s"] = t_open - out["t_B"]
    return out, (_stack(frames, env.model.dt_s) if record else None)


def _pitch_error(env: FlySquirrelVecEnv, fs: FlightState) -> Tensor:
    _, pitch, _ = euler_from_quat(fs.vehicle.quat_wb)
    ref, _, _, _ = reference_at(env.model, fs.step, fs.dur_idx)
    return pitch - ref


def _frame(env: FlySquirrelVecEnv, fs: FlightState) -> dict[str, Tensor]:
    v = fs.vehicle
    _, pitch, _ = euler_from_quat(v.quat_wb)
    ref, _, _, _ = reference_at(env.model, fs.step, fs.dur_idx)
    return {
        "pos_w": v.pos_w,
        "vel_w": v.vel_w,
        "quat_wb": v.quat_wb,
        "pitch": pitch,
        "pitch_ref": ref,
        "thrust_n": v.thrust_n,
        "opening": v.wing_opening,
    }


def _stack(frames: list[dict[str, Tensor]], dt_s: float) -> FlightLog:
    """Frames of states (K + 1) with the per-step entries (K) stored on the first K frames."""

    def states(key: str) -> np.ndarray:
        return torch.stack([f[key] for f in frames], dim=1).cpu().numpy()

    def steps(key: str) -> np.ndarray:
        return torch.stack([f[key] for f in frames[:-1]], dim=1).cpu().numpy()

    return FlightLog(
        time_s=np.arange(len(frames)) * dt_s,
        pos_w=states("pos_w"),
        vel_w=states("vel_w"),
        quat_wb=states("quat_wb"),
        pitch=states("pitch"),
        pitch_ref=states("pitch_ref"),
        thrust_n=states("thrust_n"),
        opening=states("opening"),
        wing_cmd=steps("wing_cmd"),
        saturated=steps("saturated"),
    )
