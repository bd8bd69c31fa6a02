"""What the env asks of a task: the `Task` protocol, the per-env `Episode` it derives, and two helpers.

The env (env.py) is one step template; a task is a small object it is given (docs/extending.md):

    model          its reference bank: a FlightModel with one reference table per reference, built once
    state_names    the values of one state s_t, in order (the observation layout; `history` states stacked)
    history        states per observation
    streams        names of the seed streams its own draws use (config/seeds.py), besides the env's generator
    bounds()       (low, high) of one state, (state_dim,) each
    first_draw(n, generators)          its per-env draw at construction (None: a task that draws nothing)
    sample(mask, generators, draw)     the per-episode draw: new values where mask (N,), the old ones elsewhere
    episode(draw)                      -> Episode: which reference, state B, end, gust and vehicle of each env
    observe(fs, model, draw, prev_action)  -> the states s_t (N, state_dim)
    reward_terms(...)                  -> the named reward terms of one step, (N,) each
    final_info(draw)                   -> what the env adds to info["final_info"] when episodes end

Per-episode randomization is env state written by mask (`where_fields`), never a rebuilt model: the step is
built and compiled once for every task.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

from flysquirrel.sim.flight import FlightModel, FlightState
from flysquirrel.sim.params import VehicleParams


@dataclass
class Episode:
    """Each env's current episode, derived from the task's draw at reset; (N,) each."""

    ref_idx: Tensor  # long, the reference of the task's bank each env flies (FlightState.dur_idx)
    step_at_b: Tensor  # long, the control step of state B (end of acceleration)
    end_step: Tensor  # long, the control steps of the episode (phases 1-4 and the rest)
    gust: tuple[Tensor, Tensor, Tensor] | None  # (peak m/s, t_B s, t_D s) of the 1-cosine braking gust, or None
    vehicle: VehicleParams | None  # per-env mass and servo rate; None: the model's nominal ones


class Task(Protocol):
    """A task for `FlySquirrelVecEnv` (module docstring)."""

    model: FlightModel
    state_names: tuple[str, ...]
    history: int
    streams: tuple[str, ...]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]: ...

    def first_draw(self, num_envs: int, generators: dict[str, torch.Generator]) -> Any: ...

    def sample(self, mask: Tensor, generators: dict[str, torch.Generator], draw: Any) -> Any: ...

    def episode(self, draw: Any) -> Episode: ...

    def observe(self, fs: FlightState, model: FlightModel, draw: Any, prev_action: Tensor) -> Tensor: ...

    def reward_terms(self, speed_before: Tensor, speed: Tensor, step_before: Tensor, ep: Episode, end: Tensor,
                     speed_at_b: Tensor, action: Tensor, prev_action: Tensor) -> dict[str, Tensor]: ...

    def final_info(self, draw: Any) -> dict: ...


def gust_wind(wind_w: Tensor, gust: tuple[Tensor, Tensor, Tensor] | None, t_s: Tensor) -> Tensor:
    """Air velocity at time t_s (N,), world frame, (N, 3) m/s: the constant wind_w (N, 3) plus the 1-cosine
    braking gust (peak A, t_B, t_D) along x, w_x(t) = A/2 (1 - cos(2 pi (t - t_B) / (t_D - t_B))) for
    t_B <= t <= t_D, else 0; gust None: wind_w itself."""
    if gust is None:
        return wind_w
    peak, t_b, t_d = gust
    s = (t_s - t_b) / (t_d - t_b)
    inside = (s >= 0.0) & (s <= 1.0)
    gust_x = torch.where(inside, 0.5 * peak * (1.0 - torch.cos(2.0 * math.pi * s)), torch.zeros_like(s))
    zero = torch.zeros_like(gust_x)
    return wind_w + torch.stack((gust_x, zero, zero), dim=-1)


def where_fields(mask: Tensor, new, old):
    """Field-wise torch.where over (nested) dataclasses of tensors, mask (N,): new where mask, old elsewhere."""
    if isinstance(new, Tensor):
        m = mask.reshape(-1, *([1] * (new.dim() - 1)))
        return torch.where(m, new, old)
    return type(new)(**{k: where_fields(mask, getattr(new, k), getattr(old, k)) for k in new.__dataclass_fields__})


def uniform_blocks(num_envs: int, repeat: int, width: int, generator: torch.Generator, *, device, dtype) -> Tensor:
    """(num_envs, width) uniforms in [0, 1) where env i gets row i % (num_envs / repeat): blocks of envs that meet
    the same draws (EnvConfig.coef_repeat)."""
    u = torch.rand(num_envs // repeat, width, generator=generator, device=device, dtype=dtype)
    return u.repeat(repeat, 1)
