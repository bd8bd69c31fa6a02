"""The maneuver family (`EnvConfig.maneuvers`, the generalist's task; docs/generalist.md).

Reference bank: one table per (T, peak deceleration pitch) of the family's grid (`ManeuverConfig.references`,
duration-major). Every episode of every env draws (its own generator, seed stream `config.seeds.MANEUVERS`)
the reference, a mass scale and a servo-rate scale (the vehicle's per-env parameters, written by mask; the
controller keeps the nominal mass, as in the reality-gap experiment) and the peak of a 1-cosine braking gust;
then k_L, k_D as the paper's task. Blocks of `coef_repeat` envs share draws as the coefficients do.

With `observe_reference` each state gets the reference appended, s_t = [the paper's 12, t - t_B s, T s,
peak pitch rad] (MANEUVER_NAMES): 15 per state. The reward is the paper's (tasks/brake.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrajectoryConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.flight import FlightModel, FlightState
from flysquirrel.sim.params import VehicleParams
from flysquirrel.sim.trajectory import reference_table
from flysquirrel.tasks.base import Episode, uniform_blocks, where_fields
from flysquirrel.tasks.brake import paper_state, reward_terms, state_bounds, state_names

MANEUVER_NAMES = (
    "time_rel_b_s",  # s, t - t_B of the episode's reference (< 0 while accelerating)
    "ref_duration_s",  # s, its T (phases 1-4)
    "ref_decel_pitch",  # rad, its peak deceleration pitch (state C)
)
"""What a state gains with `ManeuverConfig.observe_reference`, appended after STATE_NAMES."""
STREAM = "maneuver"
"""The name of the family's seed stream (its generator's key in the env's state_dict: maneuver_generator)."""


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


class FamilyTask:
    """The maneuver family (module docstring) of `cfg.maneuvers`."""

    streams = (STREAM,)
    draw_name = "maneuver"
    """The env exposes the draw as env.maneuver too."""

    def __init__(self, cfg: EnvConfig, flight: FlightConfig, *, model: FlightModel | None = None, device=None,
                 dtype=torch.float32) -> None:
        if cfg.maneuvers is None:
            raise ConfigError("the family task needs EnvConfig.maneuvers (a ManeuverConfig)")
        self.cfg, self.family, self.history = cfg, cfg.maneuvers, cfg.history
        self.model = model or maneuver_model(flight, self.family, trajectory=cfg.trajectory, device=device,
                                             dtype=dtype)
        if len(self.model.times) != len(self.family.references):
            raise ConfigError(f"the model has {len(self.model.times)} references, the maneuver family "
                              f"{len(self.family.references)}; build it with tasks.family.maneuver_model")
        self.observe_reference = self.family.observe_reference
        names = state_names(cfg.wings)
        self.state_names = (*names, *MANEUVER_NAMES) if self.observe_reference else names
        self.device, self.dtype = device, dtype
        kw = {"device": device, "dtype": dtype}
        times = self.model.times
        self._ref_t_b = torch.tensor([t.t_b for t in times], **kw)
        self._ref_t_d = torch.tensor([t.t_d for t in times], **kw)
        self._ref_pitch = torch.tensor([math.radians(p) for _, p in self.family.references], **kw)

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The paper's bounds over the family's pitch range, with the reference's entries when they are observed."""
        mc = self.family
        lo, hi = state_bounds(dataclasses.replace(self.cfg.trajectory, decel_pitch_deg=mc.decel_pitch_range_deg[1]),
                              self.cfg.wings)
        if not self.observe_reference:
            return lo, hi
        extra_lo = np.array([-np.inf, mc.duration_range_s[0], math.radians(mc.decel_pitch_range_deg[0])], np.float32)
        extra_hi = np.array([np.inf, mc.duration_range_s[1], math.radians(mc.decel_pitch_range_deg[1])], np.float32)
        return np.concatenate((lo, extra_lo)), np.concatenate((hi, extra_hi))

    def first_draw(self, num_envs: int, generators: dict[str, torch.Generator]) -> ManeuverDraw:
        """A fresh maneuver for every env (N,), env i gets draw i % (num_envs / coef_repeat) (as the coefficients)."""
        mc = self.family
        u = uniform_blocks(num_envs, self.cfg.coef_repeat, 5, generators[STREAM], device=self.device,
                           dtype=self.dtype)
        i_dur = (u[:, 0] * mc.duration_steps).long().clamp(max=mc.duration_steps - 1)
        i_pitch = (u[:, 1] * mc.decel_pitch_steps).long().clamp(max=mc.decel_pitch_steps - 1)
        (m_lo, m_hi), (s_lo, s_hi) = mc.mass_scale_range, mc.servo_rate_scale_range
        return ManeuverDraw(
            ref_idx=i_dur * mc.decel_pitch_steps + i_pitch,  # duration-major, as ManeuverConfig.references
            mass_scale=m_lo + (m_hi - m_lo) * u[:, 2],
            servo_rate_scale=s_lo + (s_hi - s_lo) * u[:, 3],
            gust_peak_m_s=mc.gust_peak_max_m_s * (2.0 * u[:, 4] - 1.0),
        )

    def sample(self, mask: Tensor, generators: dict[str, torch.Generator], draw: ManeuverDraw) -> ManeuverDraw:
        return where_fields(mask, self.first_draw(mask.shape[0], generators), draw)

    def episode(self, draw: ManeuverDraw) -> Episode:
        """Each env's reference, state B, end and gust of its draw; its mass and servo rate as per-env tensors."""
        i = draw.ref_idx
        return Episode(ref_idx=i, step_at_b=self.model.step_at_b[i], end_step=self.model.num_steps[i],
                       gust=(draw.gust_peak_m_s, self._ref_t_b[i], self._ref_t_d[i]),
                       vehicle=VehicleParams.scaled(self.model.dyn, draw.mass_scale, draw.servo_rate_scale))

    def observe(self, fs: FlightState, model: FlightModel, draw: ManeuverDraw, prev_action: Tensor) -> Tensor:
        s = paper_state(fs, model, prev_action)
        if not self.observe_reference:
            return s
        idx = fs.dur_idx  # (N, 3): t - t_B s, T s, peak pitch rad of each env's reference (MANEUVER_NAMES)
        t_s = fs.step.to(s.dtype) * model.dt_s
        extra = torch.stack((t_s - self._ref_t_b[idx], self._ref_t_d[idx], self._ref_pitch[idx]), dim=-1)
        return torch.cat((s, extra), dim=-1)

    def reward_terms(self, *args, **kwargs) -> dict[str, Tensor]:
        return reward_terms(self.cfg.reward, *args, **kwargs)

    def final_info(self, draw: ManeuverDraw) -> dict:
        return {"maneuver": draw}  # the finished episodes' draws (the reset replaces them)
