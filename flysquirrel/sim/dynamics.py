"""Vehicle state, motors, servos and the 6-DOF rigid body, batched over N drones.

Model (SPEC §2, §4), every force and moment taken about the current CoG:
- Newton-Euler: m dv_w/dt = R f_b + m g e_z;  I dw_b/dt = tau_b - w_b x I w_b.
- Motor i at r_i (body, relative to the folded vehicle's CoG), thrust f_i along -z_b; rotor drag
  torque -s_i ct f_i about z_b, s_i = +1 for the CW rotors 1, 3 (spin vector along +z_b), -1 for 2, 4.
- Rotor gyroscopic torque -w_b x (J_R Omega_r e_z), Omega_r = sum_i s_i Omega_i, with
  Omega_i = Omega_max sqrt(f_i / f_max) (thrust ~ Omega^2).
- First-order motor lag, exact discretization: f <- f + (f_cmd - f)(1 - exp(-dt/tau)).
- Servo: a K-step delay line (K = round(delay / dt_control)) then a rate limit on the opening.
- Wing force (flat plate, `aero.py`) at the membrane centroid, air velocity there including w x r;
  fuselage drag -1/2 rho CdA |v| v at the CoG.
- CoG shift: the CoG moves back by (m_wing / m) * wing_cog_shift * opening along x_b, so the moment
  arms of thrust and wing force change with the opening. Ignored: the change of inertia with the
  opening and the momentum of the moving membrane (both below 1 %).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.aero import body_drag_force, flat_plate_force
from flysquirrel.sim.rotation import (
    as_column,
    component_major,
    cross,
    norm_last,
    quat_integrate,
    quat_mul,
    quat_rotate,
    quat_rotate_inverse,
    stack_last,
)

# Rotor spin directions s_i (+1: spin vector along +z_b, i.e. CW seen from above), motors 1..4 =
# front-left, rear-left, rear-right, front-right (SPEC §5).
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)


@dataclass
class VehicleState:
    """Everything that evolves in the physics. Leading dim N = number of drones."""

    pos_w: Tensor  # (N, 3) m, CoG position, world NED
    vel_w: Tensor  # (N, 3) m/s, world
    quat_wb: Tensor  # (N, 4) w, x, y, z, body -> world
    ang_vel_b: Tensor  # (N, 3) rad/s, body FRD
    thrust_n: Tensor  # (N, 4) N, actual thrust of motors 1..4 (after the lag)
    wing_opening: Tensor  # (N,) in [0, 1], actual servo position (0 folded, 1 open)
    wing_cmd_queue: Tensor  # (N, K) pending wing commands, oldest first (K = servo delay steps)

    @staticmethod
    def hover(num_envs: int, params: DynamicsParams, *, device=None, dtype=torch.float32) -> VehicleState:
        """At rest, level, motors at hover thrust, wings folded (vectors stored component-major)."""

        def zeros(k: int) -> Tensor:
            return torch.zeros(k, num_envs, device=device, dtype=dtype).T  # (N, k), component-major

        quat = zeros(4)
        quat[:, 0] = 1.0
        hover_n = torch.as_tensor(params.mass_kg * params.gravity_m_s2 / 4.0, device=device, dtype=dtype)
        return VehicleState(
            pos_w=zeros(3),
            vel_w=zeros(3),
            quat_wb=quat,
            ang_vel_b=zeros(3),
            thrust_n=component_major(as_column(hover_n).expand(num_envs, 4)),
            wing_opening=torch.zeros(num_envs, device=device, dtype=dtype),
            wing_cmd_queue=zeros(params.servo_delay_steps),
        )

    def replace(self, **changes: Tensor) -> VehicleState:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class DynamicsParams:
    """Physical parameters as numbers and small tensors, built once from the config.

    The fields typed `float | Tensor` may be per-env tensors of shape (N,) (calibration sweeps,
    reality-gap experiments); everything else is shared by all envs.
    """

    mass_kg: float | Tensor
    gravity_m_s2: float
    inertia_kg_m2: Tensor  # (3,)
    motor_pos_b: Tensor  # (4, 3) m, relative to the folded CoG
    rotor_spin: Tensor  # (4,) s_i
    torque_per_thrust_m: float
    rotor_inertia_kg_m2: float
    rotor_speed_max_rad_s: float
    thrust_max_n: float | Tensor
    motor_tau_s: float | Tensor
    body_drag_cda_m2: float | Tensor
    air_density_kg_m3: float
    cog_shift_m: float  # CoG x shift at full opening, m (negative: rearward)
    wing_area_m2: Tensor  # (M,) effective total area (area factor applied) on a uniform opening grid
    wing_centroid_b: Tensor  # (M, 3) m, membrane centroid relative to the folded CoG
    servo_delay_steps: int
    servo_rate_per_s: float | Tensor  # max opening change per second (1/s)
    wing_area_scale: float | Tensor  # multiplies wing_area_m2 (1 by default)
    control_dt_s: float
    substeps: int
    integrator: str

    def __post_init__(self) -> None:
        if self.wing_centroid_b.shape[0] != self.wing_area_m2.shape[0]:
            raise ConfigError(
                f"wing_area_m2 ({self.wing_area_m2.shape[0]} openings) and wing_centroid_b "
                f"({self.wing_centroid_b.shape[0]}) must be sampled on the same opening grid"
            )

    @staticmethod
    def from_config(cfg: FlightConfig, *, device=None, dtype=torch.float32) -> DynamicsParams:
        from flysquirrel.sim.wing import membrane_table  # the linkage runs once, here

        v = cfg.vehicle
        table = membrane_table(cfg.wing)

        def t(x):
            return torch.as_tensor(x, device=device, dtype=dtype)

        motor_pos = (
            (v.arm_pitch_front_m, -v.arm_roll_front_m, 0.0),  # 1 front-left
            (-v.arm_pitch_rear_m, -v.arm_roll_rear_m, 0.0),  # 2 rear-left
            (-v.arm_pitch_rear_m, v.arm_roll_rear_m, 0.0),  # 3 rear-right
            (v.arm_pitch_front_m, v.arm_roll_front_m, 0.0),  # 4 front-right
        )
        return DynamicsParams(
            mass_kg=v.mass_kg,
            gravity_m_s2=v.gravity_m_s2,
            inertia_kg_m2=t(v.inertia_kg_m2),
            motor_pos_b=t(motor_pos),
            rotor_spin=t(ROTOR_SPIN),
            torque_per_thrust_m=v.torque_per_thrust_m,
            rotor_inertia_kg_m2=v.rotor_inertia_kg_m2,
            rotor_speed_max_rad_s=v.rotor_speed_max_rad_s,
            thrust_max_n=v.thrust_max_n,
            motor_tau_s=v.motor_tau_s,
            body_drag_cda_m2=v.body_drag_cda_m2,
            air_density_kg_m3=cfg.aero.air_density_kg_m3,
            cog_shift_m=-v.wing_mass_kg / v.mass_kg * v.wing_cog_shift_m,
            wing_area_m2=t(table.area_m2 * cfg.aero.area_factor),
            wing_centroid_b=t(table.centroid_b_m),
            servo_delay_steps=round(cfg.servo.delay_s * cfg.sim.control_hz),
            servo_rate_per_s=cfg.servo.rate_limit_rad_s / cfg.wing.servo_range_rad,
            wing_area_scale=1.0,
            control_dt_s=cfg.sim.control_dt_s,
            substeps=cfg.sim.substeps,
            integrator=cfg.sim.integrator,
        )


# ----------------------------------------------------------------------------- actuators


def motor_step(thrust_n: Tensor, thrust_cmd_n: Tensor, *, tau_s: float | Tensor, dt_s: float) -> Tensor:
    """First-order lag, exact for a command held over dt: f + (f_cmd - f)(1 - e^{-dt/tau})."""
    if isinstance(tau_s, Tensor):
        gain = as_column(-torch.expm1(-dt_s / tau_s))
    else:
        gain = -math.expm1(-dt_s / tau_s)
    return thrust_n + (thrust_cmd_n - thrust_n) * gain


def servo_step(
    opening: Tensor, cmd_queue: Tensor, wing_cmd: Tensor, *, rate_per_s: float | Tensor, dt_s: float
) -> tuple[Tensor, Tensor]:
    """One control period of the servo: delay line, then rate limit. Returns (opening, queue).

    A command blip shorter than the time the servo needs to travel is mostly filtered out
    (paper §IV-B: 'this fast action sequence can't be followed by our servo').
    """
    if cmd_queue.shape[1] == 0:
        target = wing_cmd
    else:
        pending = cmd_queue.unbind(1)
        target = pending[0]
        cmd_queue = stack_last(*pending[1:], wing_cmd)  # shift the delay line by one step
    max_step = rate_per_s * dt_s
    return opening + torch.clamp(target - opening, -max_step, max_step), cmd_queue


def interp_uniform(table: Tensor, x: Tensor) -> Tensor:
    """Linear interpolation of table (M,) or (M, k) sampled uniformly on [0, 1], at x (N,) -> (N,), (N, k).

    An (M, k) table gives a component-major (N, k) result (rotation.py, layout).
    """
    return _lerp(table, *_grid_cell(x, table.shape[0]))


def _grid_cell(x: Tensor, size: int) -> tuple[Tensor, Tensor]:
    """Cell i0 in [0, size - 2] of x (N,) on a uniform grid of `size` points over [0, 1], and frac in it."""
    m = size - 1
    pos = x.clamp(0.0, 1.0) * m
    i0 = pos.floor().long().clamp(max=m - 1)
    return i0, pos - i0.to(pos.dtype)


def _lerp(table: Tensor, i0: Tensor, frac: Tensor) -> Tensor:
    """table[i0] + (table[i0 + 1] - table[i0]) frac for a table (M,) or (M, k), -> (N,) or (N, k).

    Gathers along the contiguous grid axis: the (M, k) table is read as k rows (k, M), which gives
    the component-major result directly.
    """
    rows = table.mT.contiguous() if table.dim() > 1 else table  # (k, M) or (M,)
    lo, hi = rows.index_select(-1, i0), rows.index_select(-1, i0 + 1)
    value = lo + (hi - lo) * frac
    return value.mT if table.dim() > 1 else value


# ----------------------------------------------------------------------------- forces


def rotor_momentum_sum(thrust_n: Tensor, *, params: DynamicsParams) -> Tensor:
    """Omega_r = sum_i s_i Omega_i, rad/s, (N, 4) -> (N,)."""
    omega = params.rotor_speed_max_rad_s * torch.sqrt(thrust_n.clamp_min(0.0) / as_column(params.thrust_max_n))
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

    coef_scale: (N, 2) per-episode (k_L, k_D). wind_w: (N, 3) air velocity, world, m/s.
    Returns force_b (N, 3) N (gravity excluded) and torque_b (N, 3) N m.
    """
    cog_x = params.cog_shift_m * wing_opening  # (N,)
    # thrust along -z_b at r_i - cog: tau = (-y_i f_i, (x_i - cog_x) f_i, 0) summed over motors
    arm_x = params.motor_pos_b[:, 0] - cog_x.unsqueeze(-1)  # (N, 4)
    thrust_total = thrust_n.sum(-1)
    tau_x = -(thrust_n @ params.motor_pos_b[:, 1])
    tau_y = (thrust_n * arm_x).sum(-1)
    tau_z = -params.torque_per_thrust_m * (thrust_n @ params.rotor_spin)
    # gyroscopic: -w x (J_R Omega_r e_z) = J_R Omega_r (-q, p, 0)
    h_rotor = params.rotor_inertia_kg_m2 * rotor_momentum_sum(thrust_n, params=params)
    tau_x = tau_x - h_rotor * ang_vel_b[:, 1]
    tau_y = tau_y + h_rotor * ang_vel_b[:, 0]
    zero = torch.zeros_like(thrust_total)
    force_b = stack_last(zero, zero, -thrust_total)
    torque_b = stack_last(tau_x, tau_y, tau_z)

    vel_air_b = quat_rotate_inverse(quat_wb, vel_w - wind_w)  # at the CoG
    force_b = force_b + body_drag_force(
        vel_air_b, cda_m2=as_column(params.body_drag_cda_m2), air_density_kg_m3=params.air_density_kg_m3
    )
    # wing: flat plate at the membrane centroid r_c (relative to the current CoG)
    # (both tables are sampled on one opening grid: the grid cell is found once)
    cell = _grid_cell(wing_opening, params.wing_area_m2.shape[0])
    area = _lerp(params.wing_area_m2, *cell) * params.wing_area_scale  # (N,)
    r_c = _lerp(params.wing_centroid_b, *cell) - stack_last(cog_x, zero, zero)  # (N, 3)
    vel_wing_b = vel_air_b + cross(ang_vel_b, r_c)
    lift_b, drag_b = flat_plate_force(
        vel_wing_b,
        area,
        air_density_kg_m3=params.air_density_kg_m3,
        lift_scale=coef_scale[:, 0],
        drag_scale=coef_scale[:, 1],
    )
    wing_b = lift_b + drag_b
    return force_b + wing_b, torque_b + cross(r_c, wing_b)


# ----------------------------------------------------------------------------- rigid body


def rigid_body_accel(
    quat_wb: Tensor, ang_vel_b: Tensor, force_b: Tensor, torque_b: Tensor, *, params: DynamicsParams
) -> tuple[Tensor, Tensor]:
    """Newton-Euler: (acc_w (N,3) m/s^2, ang_acc_b (N,3) rad/s^2)."""
    acc_w = quat_rotate(quat_wb, force_b) / as_column(params.mass_kg)
    acc_w[:, 2] += params.gravity_m_s2  # + g e_z (NED)
    inertia = params.inertia_kg_m2
    gyro = cross(ang_vel_b, ang_vel_b * inertia)  # w x I w
    return acc_w, (torque_b - gyro) / inertia


def _quat_dot(quat_wb: Tensor, ang_vel_b: Tensor) -> Tensor:
    """dq/dt = 1/2 q * (0, w_b)."""
    p, q, r = ang_vel_b.unbind(-1)
    return 0.5 * quat_mul(quat_wb, stack_last(torch.zeros_like(p), p, q, r))


def rigid_body_step(
    state: VehicleState, coef_scale: Tensor, wind_w: Tensor, *, params: DynamicsParams, dt_s: float
) -> VehicleState:
    """Advance position, velocity, attitude and rate by dt with the motor thrust held constant."""

    def accel(vel_w, quat_wb, ang_vel_b):
        force_b, torque_b = body_wrench(
            vel_w, quat_wb, ang_vel_b, state.thrust_n, state.wing_opening, coef_scale, wind_w, params=params
        )
        return rigid_body_accel(quat_wb, ang_vel_b, force_b, torque_b, params=params)

    p, v, q, w = state.pos_w, state.vel_w, state.quat_wb, state.ang_vel_b
    if params.integrator == "euler":
        # semi-implicit (symplectic) Euler, as MuJoCo's Euler: velocities first, then positions with
        # the new velocities, the attitude by the exponential map of the new body rate.
        acc_w, ang_acc_b = accel(v, q, w)
        v_new = v + dt_s * acc_w
        w_new = w + dt_s * ang_acc_b
        return state.replace(
            pos_w=p + dt_s * v_new, vel_w=v_new, quat_wb=quat_integrate(q, w_new, dt_s), ang_vel_b=w_new
        )
    # classic RK4 on (p, v, q, w); q renormalized at the end
    a1, al1 = accel(v, q, w)
    k1 = (v, a1, _quat_dot(q, w), al1)
    h = 0.5 * dt_s
    v2, q2, w2 = v + h * a1, q + h * k1[2], w + h * al1
    a2, al2 = accel(v2, q2, w2)
    k2 = (v2, a2, _quat_dot(q2, w2), al2)
    v3, q3, w3 = v + h * a2, q + h * k2[2], w + h * al2
    a3, al3 = accel(v3, q3, w3)
    k3 = (v3, a3, _quat_dot(q3, w3), al3)
    v4, q4, w4 = v + dt_s * a3, q + dt_s * k3[2], w + dt_s * al3
    a4, al4 = accel(v4, q4, w4)
    k4 = (v4, a4, _quat_dot(q4, w4), al4)

    def comb(i: int) -> Tensor:
        return (dt_s / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])

    q_new = q + comb(2)
    q_new = q_new / norm_last(q_new).unsqueeze(-1)
    return state.replace(pos_w=p + comb(0), vel_w=v + comb(1), quat_wb=q_new, ang_vel_b=w + comb(3))


def physics_step(
    state: VehicleState,
    thrust_cmd_n: Tensor,
    wing_cmd: Tensor,
    coef_scale: Tensor,
    wind_w: Tensor,
    *,
    params: DynamicsParams,
) -> VehicleState:
    """One control period: servo update, then `substeps` x (motor lag, rigid body).

    thrust_cmd_n: (N, 4) N from the mixer; the motors cannot exceed their own thrust_max_n.
    wing_cmd: (N,) in [0, 1].
    """
    if isinstance(params.thrust_max_n, Tensor):
        thrust_cmd_n = torch.minimum(thrust_cmd_n, as_column(params.thrust_max_n))
    else:
        thrust_cmd_n = thrust_cmd_n.clamp(max=params.thrust_max_n)
    opening, queue = servo_step(
        state.wing_opening,
        state.wing_cmd_queue,
        wing_cmd,
        rate_per_s=params.servo_rate_per_s,
        dt_s=params.control_dt_s,
    )
    state = state.replace(wing_opening=opening, wing_cmd_queue=queue)
    dt_s = params.control_dt_s / params.substeps
    for _ in range(params.substeps):
        thrust = motor_step(state.thrust_n, thrust_cmd_n, tau_s=params.motor_tau_s, dt_s=dt_s)
        state = rigid_body_step(state.replace(thrust_n=thrust), coef_scale, wind_w, params=params, dt_s=dt_s)
    return state
