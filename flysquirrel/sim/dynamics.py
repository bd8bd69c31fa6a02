"""Vehicle state, forces and the 6-DOF rigid body, batched over N drones.

Model (SPEC §2, §4), every force and moment taken about the current CoG:
- Newton-Euler: m dv_w/dt = R f_b + m g e_z;  I dw_b/dt = tau_b - w_b x I w_b.
- Motor i at r_i (body, relative to the folded vehicle's CoG; hubs in the CoG plane): static thrust
  f_i (first-order lag of the command, `actuators.py`) sets the rotor speed Omega_i = Omega_max
  sqrt(f_i / f_max); the rotor gives the thrust T_i = kappa(V_climb / v_h) f_i along -z_b with the
  axial inflow at its hub, and the H-force -k_H Omega_i v_inplane (`rotor.py`); rotor drag torque
  -s_i ct T_i about z_b, s_i = +1 for the CW rotors 1, 3 (spin vector along +z_b), -1 for 2, 4.
- Rotor gyroscopic torque -w_b x (J_R Omega_r e_z), Omega_r = sum_i s_i Omega_i.
- Wing force (flat plate with post-stall cap and parasitic drag, `aero.py`) at the membrane centroid,
  air velocity there including w x r; fuselage drag -1/2 rho CdA |v| v at the CoG.
- CoG shift: the CoG moves back by (m_wing / m) * wing_cog_shift * opening along x_b, so the moment
  arms of thrust and wing force change with the opening. Ignored: the change of inertia with the
  opening and the momentum of the moving membrane (both below 1 %).
- Two wings on their own (params.wings = 'differential', `wing_pair.py`): openings (N, 2), each membrane's
  force at its own centroid with its own air velocity, the CoG shifted in x and y by both openings.
- Time stepping (`integrators.py`): inside a control period the thrust and opening follow their exact
  curves (`actuators.py`); the integrator is looked up by the parameters' name (`DynamicsParams.integrator`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.sim.actuators import (
    ActuatorPath,
    battery_scale,
    electrical_power_w,
    motor_step,
    servo_delay,
    servo_step,
)
from flysquirrel.sim.aero import body_drag_force, flat_plate_force
from flysquirrel.sim.integrators import HELD_STEPS, PERIOD_STEPS
from flysquirrel.sim.params import ROTOR_SPIN, DynamicsParams
from flysquirrel.sim.rotation import component_major, cross, quat_rotate, quat_rotate_inverse, stack_last
from flysquirrel.sim.rotor import rotor_aero
from flysquirrel.sim.tables import grid_cell as _grid_cell
from flysquirrel.sim.tables import interp_uniform
from flysquirrel.sim.tables import lerp_cell as _lerp
from flysquirrel.sim.wing_pair import wing_pair, wing_pair_wrench

__all__ = [
    "ROTOR_SPIN",
    "DynamicsParams",
    "VehicleState",
    "body_wrench",
    "interp_uniform",
    "motor_step",
    "physics_step",
    "rigid_body_accel",
    "rigid_body_step",
    "rotor_momentum_sum",
    "servo_step",
]


@dataclass
class VehicleState:
    """Everything that evolves in the physics. Leading dim N = number of drones.

    The last three fields may be left out (None): they start at zero, which is exact for a drone in
    equilibrium and costs a small first-step error otherwise (`integrators.py`).
    """

    pos_w: Tensor  # (N, 3) m, CoG position, world NED
    vel_w: Tensor  # (N, 3) m/s, world
    quat_wb: Tensor  # (N, 4) w, x, y, z, body -> world
    ang_vel_b: Tensor  # (N, 3) rad/s, body FRD
    thrust_n: Tensor  # (N, 4) N, static thrust of motors 1..4 (after the lag; sets the rotor speed)
    wing_opening: Tensor  # (N,) in [0, 1], actual servo position (0 folded, 1 open); (N, 2) = (left, right)
    wing_cmd_queue: Tensor  # (N, K) pending wing commands, oldest first (K = servo delay steps); (N, 2K) pairs
    energy_j: Tensor | None = None  # (N,) J drawn from the battery in this flight (stays 0 when sag is off)
    acc_w: Tensor | None = None  # (N, 3) m/s^2, acceleration of the last substep (midpoint predictor)
    ang_acc_b: Tensor | None = None  # (N, 3) rad/s^2, angular acceleration of the last substep

    def __post_init__(self) -> None:
        n, like = self.wing_opening.shape[0], self.wing_opening
        if self.energy_j is None:
            self.energy_j = torch.zeros_like(like)
        if self.acc_w is None:
            self.acc_w = _zeros_vec(n, like)
        if self.ang_acc_b is None:
            self.ang_acc_b = _zeros_vec(n, like)

    @staticmethod
    def hover(num_envs: int, params: DynamicsParams, *, device=None, dtype=torch.float32) -> VehicleState:
        """At rest, level, motors at hover thrust, wings folded (vectors stored component-major); two openings
        (N, 2) and a queue of pairs (N, 2K) with params.wings = 'differential'."""

        def zeros(k: int) -> Tensor:
            return torch.zeros(k, num_envs, device=device, dtype=dtype).T  # (N, k), component-major

        quat = zeros(4)
        quat[:, 0] = 1.0
        hover_n = torch.as_tensor(params.mass_kg * params.gravity_m_s2 / 4.0, device=device, dtype=dtype)
        if hover_n.dim() == 1:
            hover_n = hover_n.unsqueeze(-1)
        return VehicleState(
            pos_w=zeros(3),
            vel_w=zeros(3),
            quat_wb=quat,
            ang_vel_b=zeros(3),
            thrust_n=component_major(hover_n.expand(num_envs, 4)),
            wing_opening=zeros(2) if params.differential_on else torch.zeros(num_envs, device=device, dtype=dtype),
            wing_cmd_queue=zeros(params.servo_delay_steps * (2 if params.differential_on else 1)),
            energy_j=torch.zeros(num_envs, device=device, dtype=dtype),
            acc_w=zeros(3),
            ang_acc_b=zeros(3),
        )

    def replace(self, **changes: Tensor) -> VehicleState:
        return dataclasses.replace(self, **changes)


def _zeros_vec(n: int, like: Tensor) -> Tensor:
    return torch.zeros(3, n, device=like.device, dtype=like.dtype).T  # (N, 3), component-major


# ----------------------------------------------------------------------------- forces


def rotor_momentum_sum(thrust_n: Tensor, *, params: DynamicsParams) -> Tensor:
    """Omega_r = sum_i s_i Omega_i, rad/s, (N, 4) static thrust -> (N,)."""
    omega = params.rotor_speed_per_sqrt_n * torch.sqrt(thrust_n.clamp_min(0.0))
    return omega @ params.rotor_spin


def body_wrench(
    vel_w: Tensor,
    quat_wb: Tensor,
    ang_vel_b: Tensor,
    thrust_n: Tensor,
    wing_opening: Tensor,
    coef_scale: Tensor,
    wind_w: Tensor,
    *,
    params: DynamicsParams,
) -> tuple[Tensor, Tensor]:
    """Total force and torque on the vehicle, body frame, about the current CoG.

    thrust_n: (N, 4) static motor thrust, N. coef_scale: (N, 2) per-episode (k_L, k_D).
    wing_opening: (N,) one opening for both wings, or (N, 2) = (left, right) with params.wings = 'differential'.
    wind_w: (N, 3) air velocity, world, m/s.
    Returns force_b (N, 3) N (gravity excluded) and torque_b (N, 3) N m.
    """
    if params.differential_on:  # openings (N, 2): each membrane on its own, CoG shifted in x and y (wing_pair.py)
        pair = wing_pair(wing_opening, params=params)
        cog_x = pair.cog_b[:, 0]
        arm_y = params.motor_pos_b[:, 1] - pair.cog_b[:, 1:2]  # (N, 4) hub y from the current CoG, m
    else:
        pair = None
        cog_x = params.cog_shift_m * wing_opening  # (N,)
        arm_y = params.motor_pos_b[:, 1]  # (4,) m
    arm_x = params.motor_pos_b[:, 0] - cog_x.unsqueeze(-1)  # (N, 4) hub x from the current CoG, m
    vel_air_b = quat_rotate_inverse(quat_wb, vel_w - wind_w)  # at the CoG
    thrust, omega, h_force_x, h_force_y, h_torque_z = _rotors(vel_air_b, ang_vel_b, thrust_n, arm_x, arm_y, params)
    p, q, _ = ang_vel_b.unbind(-1)
    # thrust along -z_b at r_i - cog: tau = (-y_i T_i, (x_i - cog_x) T_i, 0) summed over motors
    tau_x = -(thrust @ arm_y) if pair is None else -(thrust * arm_y).sum(-1)
    tau_y = (thrust * arm_x).sum(-1)
    tau_z = h_torque_z - params.torque_per_thrust_m * (thrust @ params.rotor_spin)
    # gyroscopic: -w x (J_R Omega_r e_z) = J_R Omega_r (-q, p, 0)
    h_rotor = params.rotor_inertia_kg_m2 * (omega @ params.rotor_spin)
    force_b = stack_last(h_force_x, h_force_y, -thrust.sum(-1))
    torque_b = stack_last(tau_x - h_rotor * q, tau_y + h_rotor * p, tau_z)

    force_b = force_b + body_drag_force(
        vel_air_b, cda_m2=params.body_cda_col, air_density_kg_m3=params.air_density_kg_m3
    )
    if pair is not None:
        wing_force_b, wing_moment_b = wing_pair_wrench(vel_air_b, ang_vel_b, pair, coef_scale, params=params)
        return force_b + wing_force_b, torque_b + wing_moment_b
    # wing: flat plate at the membrane centroid r_c (relative to the current CoG)
    # (the tables are sampled on one opening grid: the grid cell is found once)
    cell = _grid_cell(wing_opening, params.wing_area_m2.shape[0])
    area = _lerp(params.wing_area_m2, *cell) * params.wing_area_scale  # (N,)
    cd0_area = area * params.wing_cd0_per_area if params.wing_cd0_on else None  # C_D0 A_geo
    zero = torch.zeros_like(cog_x)
    r_c = _lerp(params.wing_centroid_b, *cell) - stack_last(cog_x, zero, zero)  # (N, 3)
    vel_wing_b = vel_air_b + cross(ang_vel_b, r_c)
    lift_b, drag_b = flat_plate_force(
        vel_wing_b,
        area,
        air_density_kg_m3=params.air_density_kg_m3,
        lift_scale=coef_scale[:, 0],
        drag_scale=coef_scale[:, 1],
        normal_coef_max=params.wing_normal_coef_max,
        parasitic_cda_m2=cd0_area,
    )
    wing_b = lift_b + drag_b
    return force_b + wing_b, torque_b + cross(r_c, wing_b)


def _rotors(
    vel_air_b: Tensor, ang_vel_b: Tensor, thrust_n: Tensor, arm_x: Tensor, arm_y: Tensor, params: DynamicsParams
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """Rotor thrust T_i (N, 4) N, speed Omega_i (N, 4) rad/s, and the H-forces' x, y sums (N,) N and z moment
    (N,) N m (zeros when the rotor terms are off: T = f then, `rotor.py`)."""
    if not params.rotor_aero_on:
        zero = torch.zeros_like(arm_x[:, 0])
        return thrust_n, params.rotor_speed_per_sqrt_n * torch.sqrt(thrust_n.clamp_min(0.0)), zero, zero, zero
    p, q, r = (c.unsqueeze(-1) for c in ang_vel_b.unbind(-1))  # (N, 1) each
    u, v, w = (c.unsqueeze(-1) for c in vel_air_b.unbind(-1))
    # hub velocity v + w x r_i, r_i = (arm_x, arm_y, 0): (u - r y, v + r x, w + p y - q x), (N, 4) each
    hub_vel_b = (u - r * arm_y, v + r * arm_x, w + p * arm_y - q * arm_x)
    thrust, h_x, h_y, omega = rotor_aero(hub_vel_b, thrust_n, params=params)
    # H-force moment about z_b: sum_i x_i F_y,i - y_i F_x,i (hubs in the CoG plane: no roll/pitch moment)
    return thrust, omega, h_x.sum(-1), h_y.sum(-1), (arm_x * h_y - arm_y * h_x).sum(-1)


# ----------------------------------------------------------------------------- rigid body


def rigid_body_accel(
    quat_wb: Tensor, ang_vel_b: Tensor, force_b: Tensor, torque_b: Tensor, *, params: DynamicsParams
) -> tuple[Tensor, Tensor]:
    """Newton-Euler: (acc_w (N,3) m/s^2, ang_acc_b (N,3) rad/s^2)."""
    acc_w = quat_rotate(quat_wb, force_b) * params.inv_mass_col
    acc_w[:, 2] += params.gravity_m_s2  # + g e_z (NED)
    inertia = params.inertia_kg_m2
    gyro = cross(ang_vel_b, ang_vel_b * inertia)  # w x I w
    return acc_w, (torque_b - gyro) / inertia


def body_accel(vel_w: Tensor, quat_wb: Tensor, ang_vel_b: Tensor, thrust_n: Tensor, wing_opening: Tensor,
               coef_scale: Tensor, wind_w: Tensor, params: DynamicsParams) -> tuple[Tensor, Tensor]:
    """f(x, u) of the integrators: the wrench (`body_wrench`) through Newton-Euler (`rigid_body_accel`)."""
    force_b, torque_b = body_wrench(vel_w, quat_wb, ang_vel_b, thrust_n, wing_opening, coef_scale, wind_w,
                                    params=params)
    return rigid_body_accel(quat_wb, ang_vel_b, force_b, torque_b, params=params)


def rigid_body_step(
    state: VehicleState, coef_scale: Tensor, wind_w: Tensor, *, params: DynamicsParams, dt_s: float
) -> VehicleState:
    """Advance position, velocity, attitude and rate by dt with the state's thrust and opening held.

    The params' integrator: 'euler' is MuJoCo's semi-implicit Euler, 'rk4' the classic RK4 (q
    renormalized at the end), 'midpoint' the one-evaluation midpoint scheme (`integrators.py`).
    """
    return HELD_STEPS[params.integrator](state, coef_scale, wind_w, params=params, dt_s=dt_s, accel=body_accel)


def physics_step(
    state: VehicleState,
    thrust_cmd_n: Tensor,
    wing_cmd: Tensor,
    coef_scale: Tensor,
    wind_w: Tensor,
    *,
    params: DynamicsParams,
) -> VehicleState:
    """One control period with the commands held (ZOH):

    1. motor targets: the command capped at the motors' own thrust_max_n (times the battery scale),
    2. servo delay line: the target the servo moves to during this period,
    3. the integrator over the period (`integrators.PERIOD_STEPS[params.integrator]`, `substeps` steps) with
       the exact thrust and opening curves (`actuators.py`); it returns the state at the period's end.
    thrust_cmd_n: (N, 4) N from the mixer. wing_cmd: (N,) in [0, 1]; (N, 2) = (left, right) with
    params.wings = 'differential' (each servo its own delay line and rate limit).
    """
    if wing_cmd.dim() != (2 if params.differential_on else 1):
        raise ValueError(
            f"wing_cmd of shape {tuple(wing_cmd.shape)} does not fit wings={params.wings!r}: give (N,) for "
            "'symmetric', (N, 2) = (left, right) for 'differential' (FlightConfig.servo.wings)"
        )
    target_n = thrust_cmd_n.clamp(max=params.thrust_max_col)
    energy_j = state.energy_j
    if params.battery_on:
        target_n = target_n * battery_scale(energy_j, sag_per_j=params.battery_sag_per_j).unsqueeze(-1)
        energy_j = energy_j + params.control_dt_s * electrical_power_w(state.thrust_n, coef=params.induced_power_coef)
    servo_target, queue = servo_delay(state.wing_cmd_queue, wing_cmd)
    path = ActuatorPath(state.thrust_n, target_n, state.wing_opening, servo_target - state.wing_opening)
    state = state.replace(wing_cmd_queue=queue, energy_j=energy_j)
    return PERIOD_STEPS[params.integrator](state, path, coef_scale, wind_w, params=params, accel=body_accel)
