"""What went wrong when a simulation diverged: one line naming the first non-finite quantity, the env, the
control step and the config fields that feed it (the env's and the fast rollout's SimulationError)."""

from __future__ import annotations

import torch
from torch import Tensor

from flysquirrel.sim.flight import FlightState

NONFINITE_FEEDS = {
    "pos_w": "vehicle.mass_kg, aero.*, sim.control_hz, sim.substeps",
    "vel_w": "vehicle.mass_kg, vehicle.body_drag_cda_m2, aero.air_density_kg_m3, aero.area_factor, sim.substeps",
    "quat_wb": "vehicle.inertia_kg_m2, control.*_gains, sim.control_hz, sim.substeps",
    "ang_vel_b": "vehicle.inertia_kg_m2, control.*_gains, vehicle.arm_*_m, sim.control_hz, sim.substeps",
    "thrust_n": "vehicle.thrust_max_n, vehicle.motor_tau_s, control.*_gains, sim.control_hz",
    "wing_opening": "servo.rate_limit_deg_s, servo.delay_s",
}
"""The config fields that feed each state quantity (the message of a non-finite state names them)."""


def nonfinite_message(fs: FlightState, bad: Tensor) -> str:
    """One line: the first non-finite quantity of the first bad env, its step, the config fields that feed it."""
    ids = bad.nonzero().flatten().tolist()
    env, step = ids[0], int(fs.step[ids[0]])
    quantity, feeds = "the observation", "the config (gains, sim.control_hz, sim.substeps)"
    for part, state in (("vehicle", fs.vehicle), ("ctrl", fs.ctrl)):
        for name, value in vars(state).items():
            if isinstance(value, Tensor) and value.is_floating_point() and not bool(torch.isfinite(value[env]).all()):
                quantity, feeds = f"{part}.{name}", NONFINITE_FEEDS.get(name, feeds)
                break
        else:
            continue
        break
    more = f" and {len(ids) - 20} more" if len(ids) > 20 else ""
    return (f"the simulation diverged: {quantity} is not finite in env {env} at control step {step} (non-finite "
            f"env ids {ids[:20]}{more}); check the config fields that feed it ({feeds})")
