"""Integral backstepping attitude control and the motor mixer (paper §III-A, Eq. 7-9; SPEC §5).

Pure batched functions; the controller memory (the error integrals chi) is an argument and a
return value, never hidden state.

Axes (SPEC §1): roll phi, pitch theta, yaw psi are the ZYX Euler angles of the FRD body in the NED
world, pitch > 0 nose up. Motors: 1 front-left, 2 rear-left, 3 rear-right, 4 front-right; 1 and 3
spin CW seen from above (spin vector +z_b), 2 and 4 CCW.

Law per axis (Bouabdallah & Siegwart 2007, paper Eq. 7 with its typos fixed, SPEC §5), e.g. pitch:
    e1 = theta_d - theta,  chi = int e1 dt (clamped: anti-windup),
    w_d = theta_dot_d + c1 e1 + lam chi,  e2 = w_d - theta_dot,
    U_p = Iyy [ (1 - c1^2 + lam) e1 + (c1 + c2) e2 - c1 lam chi + theta_ddot_d - a_theta ],
with a_theta the model's own (coupling) acceleration, cancelled by the law. The simulator's dynamics
are I dw/dt = tau - w x I w + tau_gyro, tau_gyro = -w_b x (J_R Omega_r e_z) = (-J_R Omega_r q,
+J_R Omega_r p, 0), Omega_r = sum_i s_i Omega_i with s = +1 for the CW rotors 1, 3 and -1 for 2, 4.
With Euler rates standing in for body rates (the paper's small-angle model):
    a_phi   = theta_dot psi_dot (Iyy - Izz)/Ixx - (J_R/Ixx) theta_dot Omega_r
    a_theta = phi_dot psi_dot (Izz - Ixx)/Iyy + (J_R/Iyy) phi_dot Omega_r
    a_psi   = phi_dot theta_dot (Ixx - Iyy)/Izz
(SPEC writes the pitch gyro term with the opposite sign convention for Omega; ours is stated here.)
Substituting e2 = e1_dot + c1 e1 + lam chi shows the law is a PID on e1 with Kp = 1 + c1 c2 + lam,
Kd = c1 + c2, Ki = c2 lam: closed loop s^3 + (c1 + c2) s^2 + (1 + c1 c2 + lam) s + c2 lam.
`ControlConfig.gain_scale` k maps (c1, c2, lam) -> (k c1, k c2, k^2 lam) for roll and pitch: the loop's
coefficients become k (c1 + c2), 1 + k^2 (c1 c2 + lam), k^3 c2 lam, i.e. its poles scale by k (up to the 1).

Saturation (`ControlConfig.mixer`), F_raw = T^-1 U:
- 'clip': each motor clipped to [f_min, f_max] (paper Eq. 9): in saturation the torque that is left is
  whatever the clipping leaves.
- 'attitude-priority' (PX4's control allocation, "airmode" of Betaflight / PX4): F = D_rp + c e + s D_y with
  D_rp = T^-1 (0, U_roll, U_pitch, 0), D_y = T^-1 (0, 0, 0, U_yaw), e = T^-1 (1, 0, 0, 0) = 1/4 per motor:
  1. roll/pitch first: if the spread max D_rp - min D_rp exceeds f_max - f_min, D_rp is scaled down to fit
     (the torque direction kept);
  2. the collective per motor c = U_F / 4 is moved, up or down, into [f_min - min D_rp, f_max - max D_rp],
     the nearest value that keeps every motor in range (collective thrust is given up, not torque);
  3. yaw last: s in [0, 1] the largest fraction of D_y that keeps every motor in range;
  then a clip to [f_min, f_max] that only removes rounding. Requires a mixer whose collective column is
  uniform (symmetric arms), checked in `ControlParams.from_config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from flysquirrel.config import ControlConfig, VehicleConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.margins import lag_compensation
from flysquirrel.sim.params import _column
from flysquirrel.sim.rotation import euler_from_quat_trig, euler_rates_trig, stack_last

# Floor on cos(phi) cos(theta) in U_F = m g / (cos phi cos theta): near (or past) 90 deg of tilt the
# ratio blows up; any floor below m g / (4 f_max) gives the same clipped result (full thrust).
_COS_TILT_FLOOR = 0.05


def closed_loop_polynomial(c1: float, c2: float, lam: float) -> tuple[float, float, float, float]:
    """Coefficients (highest power first) of the closed loop s^3 + (c1+c2) s^2 + (1+c1 c2+lam) s + c2 lam."""
    return (1.0, c1 + c2, 1.0 + c1 * c2 + lam, c2 * lam)


def mixer_matrix(vehicle: VehicleConfig) -> Tensor:
    """T of U = T F (paper Eq. 8, row 3 typo fixed; SPEC §5), (4, 4) float64.

    U = (U_F, U_roll, U_pitch, U_yaw) in (N, N m, N m, N m), F = per-motor thrust (N), motors
    1 FL, 2 RL, 3 RR, 4 FR. Thrust f along -z_b at r = (x, y, 0) gives tau = r x f = (-y f, x f, 0):
    left motors (y < 0) roll right-wing-down (+), front motors (x > 0) pitch nose up (+). The rotor
    drag torque on the body opposes the spin: -ct f about z_b for the CW rotors 1, 3.
    """
    d_fr, d_br = vehicle.arm_roll_front_m, vehicle.arm_roll_rear_m
    d_fp, d_bp = vehicle.arm_pitch_front_m, vehicle.arm_pitch_rear_m
    ct1 = ct2 = vehicle.torque_per_thrust_m
    return torch.tensor(
        [
            [1.0, 1.0, 1.0, 1.0],
            [d_fr, d_br, -d_br, -d_fr],
            [d_fp, -d_bp, -d_bp, d_fp],
            [-ct1, ct2, -ct1, ct2],
        ],
        dtype=torch.float64,
    )


@dataclass
class ControllerState:
    """Controller memory, one row per env."""

    chi: Tensor
    """(N, 3) integral of the (roll, pitch, yaw) angle errors, rad s."""

    @staticmethod
    def zeros(
        num_envs: int, *, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> ControllerState:
        chi = torch.zeros(3, num_envs, device=device, dtype=dtype).T  # (N, 3), component-major
        return ControllerState(chi=chi)


@dataclass(frozen=True, eq=False)
class ControlParams:
    """Controller constants as tensors on the sim device, built once (`from_config`)."""

    gains: Tensor
    """(3, 3) rows roll/pitch/yaw, columns (c1, c2, lam) in 1/s, 1/s, 1/s^2."""
    inertia_kg_m2: Tensor
    """(3,) principal moments (Ixx, Iyy, Izz), kg m^2."""
    rotor_inertia_kg_m2: float
    """J_R of one rotor, kg m^2."""
    chi_limit: float
    """Anti-windup clamp |chi| <= chi_limit, rad s."""
    mixer: Tensor
    """(4, 4) T of U = T F."""
    mixer_inv: Tensor
    """(4, 4) T^-1 (inverted in float64, then cast)."""
    thrust_min_n: float | Tensor
    """Minimum thrust of one motor, N: a number, or a per-env (N,) tensor (calibration ensembles)."""
    thrust_max_n: float | Tensor
    """Maximum thrust of one motor, N: a number, or a per-env (N,) tensor."""
    weight_n: float
    """m g, N."""
    saturation: str = "clip"
    """'clip' or 'attitude-priority' (module docstring, Saturation)."""
    lag_gain: float = 1.0
    """Motor-lag compensation (ControlConfig.design 'tuned', `sim.margins.lag_compensation`): the command sent
    is f + g (f_des - f), f the motors' thrust now, so a first-order lag tau answers in one control period as a
    lag tau_eff would; g = (1 - e^{-h / tau_eff}) / (1 - e^{-h / tau}) >= 1. 1: off (the paper)."""
    # Derived once in __post_init__ so that the 240 Hz step does no setup work.
    _k_e1: Tensor = field(init=False, repr=False)  # (3,) 1 - c1^2 + lam
    _k_e2: Tensor = field(init=False, repr=False)  # (3,) c1 + c2
    _k_chi: Tensor = field(init=False, repr=False)  # (3,) c1 lam
    _c1: Tensor = field(init=False, repr=False)  # (3,)
    _lam: Tensor = field(init=False, repr=False)  # (3,)
    _coupling: tuple[float, float, float, float, float] = field(init=False, repr=False)
    _thrust_min_col: float | Tensor = field(init=False, repr=False)  # f_min as a number or (N, 1)
    _thrust_max_col: float | Tensor = field(init=False, repr=False)  # f_max as a number or (N, 1)

    def __post_init__(self) -> None:
        c1, c2, lam = self.gains.unbind(-1)
        ixx, iyy, izz = (float(v) for v in self.inertia_kg_m2.tolist())
        j_r = self.rotor_inertia_kg_m2
        derived = {
            "_k_e1": 1.0 - c1 * c1 + lam,
            "_k_e2": c1 + c2,
            "_k_chi": c1 * lam,
            "_c1": c1.clone(),
            "_lam": lam.clone(),
            # (Iyy-Izz)/Ixx, J_R/Ixx, (Izz-Ixx)/Iyy, J_R/Iyy, (Ixx-Iyy)/Izz
            "_coupling": ((iyy - izz) / ixx, j_r / ixx, (izz - ixx) / iyy, j_r / iyy, (ixx - iyy) / izz),
            # per-env limits broadcast over the four motors (N, 4) as columns; numbers pass through
            "_thrust_min_col": _column(self.thrust_min_n),
            "_thrust_max_col": _column(self.thrust_max_n),
        }
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @staticmethod
    def from_config(
        vehicle: VehicleConfig,
        control: ControlConfig,
        *,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        control_dt_s: float = 1.0 / 240.0,
    ) -> ControlParams:
        """control_dt_s: the control period (the 'tuned' design accounts for its zero-order hold)."""
        mixer = mixer_matrix(vehicle)
        mixer_inv = torch.linalg.inv(mixer)
        if control.mixer == "attitude-priority" and not torch.allclose(mixer_inv[:, 0], mixer_inv[:1, 0], atol=1e-12):
            raise ConfigError(
                "control.mixer 'attitude-priority' needs a uniform collective column of T^-1 (equal front and rear "
                f"arms), got {mixer_inv[:, 0].tolist()}; use control.mixer 'clip' or symmetric arms"
            )
        k = control.gain_scale
        scale = torch.tensor(((k, k, k * k), (k, k, k * k), (1.0, 1.0, 1.0)), dtype=torch.float64)  # yaw kept
        gains = torch.tensor((control.roll_gains, control.pitch_gains, control.yaw_gains), dtype=torch.float64)
        gains = gains * scale
        lag_gain = 1.0
        if control.design == "tuned":
            lag_gain = lag_compensation(control, tau_s=vehicle.motor_tau_s, dt_s=control_dt_s).gain
        return ControlParams(
            gains=gains.to(device=device, dtype=dtype),
            inertia_kg_m2=torch.tensor(vehicle.inertia_kg_m2, dtype=dtype, device=device),
            rotor_inertia_kg_m2=vehicle.rotor_inertia_kg_m2,
            chi_limit=control.integral_limit_rad_s,
            mixer=mixer.to(device=device, dtype=dtype),
            mixer_inv=mixer_inv.to(device=device, dtype=dtype),
            thrust_min_n=vehicle.thrust_min_n,
            thrust_max_n=vehicle.thrust_max_n,
            weight_n=vehicle.weight_n,
            saturation=control.mixer,
            lag_gain=lag_gain,
        )


def attitude_torque(
    att: Tensor,
    att_rate: Tensor,
    ref: Tensor,
    ref_rate: Tensor,
    ref_acc: Tensor,
    state: ControllerState,
    rotor_momentum_sum: Tensor,
    *,
    params: ControlParams,
    dt: float,
) -> tuple[Tensor, ControllerState]:
    """Integral backstepping torques (paper Eq. 7 fixed, module docstring), one step.

    att, att_rate, ref, ref_rate, ref_acc: (N, 3) Euler angles (roll, pitch, yaw) in rad, their
    rates in rad/s and the reference acceleration in rad/s^2. rotor_momentum_sum: (N,) signed rotor
    speed sum Omega_r = sum_i s_i Omega_i, rad/s (s = +1 for CW rotors 1, 3). dt: control step, s.
    Returns the torque command (N, 3) (U_roll, U_pitch, U_yaw) in N m and the new controller state.
    The integral is updated first and the updated chi is used in the law.
    """
    # e1, wrapped to [-pi, pi) so that a yaw error across +-pi takes the short way.
    e1 = torch.remainder(ref - att + math.pi, 2.0 * math.pi) - math.pi  # (N, 3)
    chi = torch.clamp(state.chi + e1 * dt, -params.chi_limit, params.chi_limit)  # anti-windup
    w_d = ref_rate + params._c1 * e1 + params._lam * chi  # virtual rate command
    e2 = w_d - att_rate
    # Model accelerations (coupling) with Euler rates as body rates.
    k_rp, j_r, k_pp, j_p, k_yp = params._coupling
    phi_dot, theta_dot, psi_dot = att_rate.unbind(-1)
    omega_r = rotor_momentum_sum
    coupling = stack_last(
        theta_dot * (psi_dot * k_rp - j_r * omega_r),
        phi_dot * (psi_dot * k_pp + j_p * omega_r),
        phi_dot * theta_dot * k_yp,
    )  # (N, 3) rad/s^2
    torque = params.inertia_kg_m2 * (
        params._k_e1 * e1 + params._k_e2 * e2 - params._k_chi * chi + ref_acc - coupling
    )
    return torque, ControllerState(chi=chi)


def collective_thrust(roll: Tensor, pitch: Tensor, *, params: ControlParams) -> Tensor:
    """U_F = m g / (cos phi cos theta) (vertical equilibrium, SPEC §5), (N,) N.

    The cosine product is floored at 0.05 and U_F clipped to [4 f_min, 4 f_max]: at +70 deg pitch
    the demand m g / cos 70 deg = 6.229 / 0.342 = 18.2 N exceeds 4 f_max for f_max < 4.55 N per motor
    (the default 2.643 N gives 10.6 N), so the paper's braking saturates the motors.
    """
    return _collective_from_tilt(torch.cos(roll) * torch.cos(pitch), params=params)


def _collective_from_tilt(cos_roll_cos_pitch: Tensor, *, params: ControlParams) -> Tensor:
    tilt = torch.clamp(cos_roll_cos_pitch, min=_COS_TILT_FLOOR)
    return torch.clamp(params.weight_n / tilt, 4.0 * params.thrust_min_n, 4.0 * params.thrust_max_n)


def _unclipped_thrust(collective_n: Tensor, torque: Tensor, params: ControlParams) -> Tensor:
    """F = T^-1 U for row batches: (N,), (N, 3) -> (N, 4) N, before saturation (Eq. 9)."""
    u = stack_last(collective_n, *torque.unbind(-1))  # (N, 4) (U_F, U_roll, U_pitch, U_yaw)
    # (4, 4) @ (4, N): the product of the component-major columns stays component-major
    return (params.mixer_inv @ u.mT).mT


def mix(collective_n: Tensor, torque: Tensor, *, params: ControlParams) -> Tensor:
    """Motor thrusts F = T^-1 U within [f_min, f_max], (N, 4) N, by `params.saturation` (module docstring):
    'clip' clips each motor (paper Eq. 9, the thrust saturation the paper studies); 'attitude-priority'
    keeps roll/pitch torque, then collective, then yaw."""
    if params.saturation == "attitude-priority":
        return _attitude_priority(collective_n, torque, params)
    f = _unclipped_thrust(collective_n, torque, params)
    return torch.clamp(f, params._thrust_min_col, params._thrust_max_col)


def _attitude_priority(collective_n: Tensor, torque: Tensor, params: ControlParams) -> Tensor:
    """'attitude-priority' saturation (module docstring, steps 1-3): (N,), (N, 3) -> (N, 4) N."""
    lo, hi = params._thrust_min_col, params._thrust_max_col  # numbers or (N, 1)
    inv = params.mixer_inv  # (4, 4): columns e (collective), roll, pitch, yaw
    roll, pitch, yaw = torque.unbind(-1)
    d_rp = roll.unsqueeze(-1) * inv[:, 1] + pitch.unsqueeze(-1) * inv[:, 2]  # (N, 4) N
    d_y = yaw.unsqueeze(-1) * inv[:, 3]  # (N, 4) N
    # 1. the roll/pitch spread must fit into the motors' range
    rp_max, rp_min = d_rp.amax(-1, keepdim=True), d_rp.amin(-1, keepdim=True)
    spread = rp_max - rp_min
    fit = torch.clamp((hi - lo) / spread.clamp_min(1e-12), max=1.0)  # (N, 1)
    d_rp, rp_max, rp_min = d_rp * fit, rp_max * fit, rp_min * fit
    # 2. collective per motor (e = 1/4 each): the demand moved into [lo - min d_rp, hi - max d_rp]
    c = (collective_n.unsqueeze(-1) * inv[0, 0]).clamp(min=0.0)  # (N, 1) N per motor
    c = torch.minimum(torch.maximum(c, lo - rp_min), hi - rp_max)
    f = d_rp + c
    # 3. yaw: the largest s in [0, 1] with lo <= f + s d_y <= hi for every motor
    room = torch.where(d_y > 0, (hi - f) / d_y.clamp_min(1e-12), (lo - f) / d_y.clamp_max(-1e-12))
    s = room.amin(-1, keepdim=True).clamp(0.0, 1.0)
    return torch.clamp(f + s * d_y, lo, hi)


def control_step(
    quat_wb: Tensor,
    ang_vel_b: Tensor,
    ref_att: Tensor,
    ref_rate: Tensor,
    ref_acc: Tensor,
    state: ControllerState,
    rotor_momentum_sum: Tensor,
    *,
    params: ControlParams,
    dt: float,
    thrust_n: Tensor | None = None,
) -> tuple[Tensor, ControllerState, dict[str, Tensor]]:
    """One control step: attitude -> torques -> collective -> motor thrust commands.

    quat_wb: (N, 4) body -> world (w, x, y, z); ang_vel_b: (N, 3) body rates (p, q, r), rad/s;
    ref_att, ref_rate, ref_acc: (N, 3) Euler (roll, pitch, yaw) references, rad, rad/s, rad/s^2;
    rotor_momentum_sum: (N,) Omega_r, rad/s; dt: s; thrust_n: (N, 4) the motors' thrust now, N (needed
    only with the motor-lag compensation, `params.lag_gain` > 1).
    Returns the motor thrust commands (N, 4) N, the new state and diagnostics:
    "saturated" (N,) bool (any motor clipped), "torque_cmd" (N, 3) N m (before clipping),
    "collective_n" (N,) N, "attitude" (N, 3) rad (roll, pitch, yaw).
    """
    # angles and their sines/cosines from the rotation matrix: the same values as euler_from_quat,
    # euler_rates and collective_thrust give, without six sin/cos/tan evaluations
    trig = euler_from_quat_trig(quat_wb)
    att = stack_last(trig.roll, trig.pitch, trig.yaw)
    att_rate = euler_rates_trig(trig, ang_vel_b)
    torque, new_state = attitude_torque(
        att, att_rate, ref_att, ref_rate, ref_acc, state, rotor_momentum_sum, params=params, dt=dt
    )
    collective = _collective_from_tilt(trig.cos_roll * trig.cos_pitch, params=params)
    f_raw = _unclipped_thrust(collective, torque, params)
    if params.saturation == "attitude-priority":  # chosen at construction: a constant branch when compiled
        thrust = _attitude_priority(collective, torque, params)
    else:
        thrust = torch.clamp(f_raw, params._thrust_min_col, params._thrust_max_col)
    saturated = (f_raw.amin(-1) < params.thrust_min_n) | (f_raw.amax(-1) > params.thrust_max_n)  # any motor
    if params.lag_gain != 1.0:  # lead the lag towards the wanted thrust, within the motors' range
        thrust = torch.clamp(thrust_n + params.lag_gain * (thrust - thrust_n), params._thrust_min_col,
                             params._thrust_max_col)
    diagnostics = {"saturated": saturated, "torque_cmd": torque, "collective_n": collective, "attitude": att}
    return thrust, new_state, diagnostics
