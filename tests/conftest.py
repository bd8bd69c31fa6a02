"""Shared fixtures."""

from __future__ import annotations

import math

import pytest
import torch

from flysquirrel.config import VehicleConfig
from flysquirrel.sim.dynamics import ROTOR_SPIN, DynamicsParams


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch intra-op thread for a test module (restored after it): batch-1 policies and small
    rollouts are overhead-bound, and a second thread on the shared 2-core CPU made them up to 10x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _dynamics_params(
    *,
    dtype: torch.dtype = torch.float64,
    wing_area_max_m2: float = 0.0,
    wing_centroid_open_b: tuple[float, float, float] = (0.0, 0.0, 0.0),
    **overrides,
) -> DynamicsParams:
    """DynamicsParams of the default vehicle without the linkage (wing.py): the wing table is linear,
    area 0 -> wing_area_max_m2 and centroid 0 -> wing_centroid_open_b over 11 openings (area 0 = no wing).
    Defaults: VehicleConfig numbers with 4 N motors, tau 0.06 s, CdA 0.01 m^2, 240 Hz x 2 substeps, Euler,
    servo 600 deg/s over a 90 deg range (6.667 /s) with 5 steps (0.02 s at 240 Hz) of delay; rotor inflow,
    rotor drag, wing C_D0, post-stall cap and battery sag off.
    overrides: any DynamicsParams field."""
    # the hand-computed examples in the tests use these SPEC §2 values, not the calibrated defaults
    v = VehicleConfig(thrust_max_n=4.0, motor_tau_s=0.06, body_drag_cda_m2=0.01)
    grid = torch.linspace(0.0, 1.0, 11, dtype=dtype)
    fields = dict(
        mass_kg=v.mass_kg,
        gravity_m_s2=v.gravity_m_s2,
        inertia_kg_m2=torch.tensor(v.inertia_kg_m2, dtype=dtype),
        motor_pos_b=torch.tensor(
            [
                (v.arm_pitch_front_m, -v.arm_roll_front_m, 0.0),  # 1 front-left
                (-v.arm_pitch_rear_m, -v.arm_roll_rear_m, 0.0),  # 2 rear-left
                (-v.arm_pitch_rear_m, v.arm_roll_rear_m, 0.0),  # 3 rear-right
                (v.arm_pitch_front_m, v.arm_roll_front_m, 0.0),  # 4 front-right
            ],
            dtype=dtype,
        ),
        rotor_spin=torch.tensor(ROTOR_SPIN, dtype=dtype),
        torque_per_thrust_m=v.torque_per_thrust_m,
        rotor_inertia_kg_m2=v.rotor_inertia_kg_m2,
        rotor_speed_max_rad_s=v.rotor_speed_max_rad_s,
        thrust_max_n=v.thrust_max_n,
        motor_tau_s=v.motor_tau_s,
        body_drag_cda_m2=v.body_drag_cda_m2,
        air_density_kg_m3=1.23,
        cog_shift_m=-v.wing_mass_kg / v.mass_kg * v.wing_cog_shift_m,
        wing_area_m2=wing_area_max_m2 * grid,
        wing_centroid_b=grid.unsqueeze(-1) * torch.tensor(wing_centroid_open_b, dtype=dtype),
        servo_delay_steps=5,
        servo_rate_per_s=math.radians(600.0) / math.radians(90.0),
        wing_area_scale=1.0,
        control_dt_s=1.0 / 240.0,
        substeps=2,
        integrator="euler",
        # the terms added after the paper's model: off unless a test names them
        rotor_radius_m=v.rotor_radius_m,
        rotor_sigma_a=0.0,
        rotor_drag_kg_rad=0.0,
        wing_cd0_per_area=0.0,
        wing_normal_coef_max=0.0,
        battery_sag_per_j=0.0,
        propulsive_efficiency=v.propulsive_efficiency,
        rotor_inflow_model="axial",
        rotor_descent_model="momentum",
        vrs_depth=0.0,
    )
    unknown = set(overrides) - set(fields)
    if unknown:
        raise TypeError(f"not DynamicsParams fields: {sorted(unknown)}")
    fields.update(overrides)
    return DynamicsParams(**fields)


@pytest.fixture(scope="session")
def make_params():
    """Factory: make_params(dtype=..., wing_area_max_m2=..., wing_centroid_open_b=..., **fields)."""
    return _dynamics_params
