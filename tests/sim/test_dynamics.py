"""Vehicle dynamics (SPEC §2, §4, §5): equilibria, exact solutions, invariants, signs, batching, order.

Parameters come from the `make_params` fixture (conftest.py): the default vehicle with a linear wing table
instead of the linkage; wing_area_max_m2 = 0 turns the wing off. Everything runs in float64.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from flysquirrel.config import AeroConfig, FlightConfig, SimConfig, VehicleConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.actuators import ActuatorPath, opening_at, opening_mean, thrust_at, thrust_mean
from flysquirrel.sim.dynamics import (
    DynamicsParams,
    VehicleState,
    body_wrench,
    interp_uniform,
    motor_step,
    physics_step,
    rigid_body_accel,
    rigid_body_step,
    servo_step,
)
from flysquirrel.sim.integrators import PERIOD_STEPS
from flysquirrel.sim.rotation import (
    euler_from_quat,
    euler_from_quat_trig,
    euler_rates,
    euler_rates_trig,
    quat_exp,
    quat_exp_small,
    quat_from_euler,
    quat_rotate,
)

D = torch.float64
# every aerodynamic term after the paper's model on (DynamicsParams fields), battery sag exaggerated
ALL_TERMS = dict(
    rotor_sigma_a=0.6,
    rotor_drag_kg_rad=1.1e-5,
    wing_cd0_per_area=0.2,
    wing_normal_coef_max=1.17,
    battery_sag_per_j=1e-3,
)
MASS, G = 0.635, 9.81
INERTIA = (0.005328198, 0.008677313, 0.013775190)
SHIFT_M = 0.046 / 0.635 * 0.0276  # CoG moves back by 0.0019994 m at full opening


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=D)


def zeros(n: int, k: int = 3) -> torch.Tensor:
    return torch.zeros(n, k, dtype=D)


def no_scale(n: int) -> torch.Tensor:
    return torch.ones(n, 2, dtype=D)


def flat(s: VehicleState) -> torch.Tensor:
    """(N, 13): position, velocity, quaternion, body rate."""
    return torch.cat((s.pos_w, s.vel_w, s.quat_wb, s.ang_vel_b), dim=-1)


def wrench(params, *, thrust, vel_w=None, quat=None, ang_vel_b=None, opening=0.0, wind_w=None):
    thrust = t(thrust).reshape(-1, 4)
    n = thrust.shape[0]
    quat = t([[1.0, 0.0, 0.0, 0.0]] * n) if quat is None else quat
    return body_wrench(
        zeros(n) if vel_w is None else vel_w,
        quat,
        zeros(n) if ang_vel_b is None else ang_vel_b,
        thrust,
        torch.full((n,), opening, dtype=D),
        no_scale(n),
        zeros(n) if wind_w is None else wind_w,
        params=params,
    )


# ------------------------------------------------------------------ equilibria and exact solutions


@pytest.mark.parametrize("integrator", ["euler", "rk4", "midpoint"])
def test_hover_stays_put(make_params, integrator):
    # thrust m g / 4 = 1.5573375 N per motor, level, at rest, wings folded with zero area: nothing moves
    p = make_params(integrator=integrator)
    s = VehicleState.hover(1, p, dtype=D)
    torch.testing.assert_close(s.thrust_n, torch.full((1, 4), MASS * G / 4, dtype=D), atol=1e-15, rtol=0)
    start = flat(s)
    cmd = s.thrust_n.clone()
    for _ in range(240):  # 1 s at 240 Hz, 2 substeps each
        s = physics_step(s, cmd, torch.zeros(1, dtype=D), no_scale(1), zeros(1), params=p)
    torch.testing.assert_close(flat(s), start, atol=1e-9, rtol=0)
    torch.testing.assert_close(s.thrust_n, cmd, atol=1e-12, rtol=0)


def test_free_fall_semi_implicit_euler_is_exact(make_params):
    # zero thrust, no drag: v_k = g dt k, z_k = dt sum_{j<=k} v_j = g dt^2 k (k + 1) / 2 (semi-implicit Euler)
    p = make_params(body_drag_cda_m2=0.0)
    dt = 1.0 / 480.0
    s = VehicleState.hover(1, p, dtype=D).replace(thrust_n=zeros(1, 4))
    for k in range(1, 481):
        s = rigid_body_step(s, no_scale(1), zeros(1), params=p, dt_s=dt)
        z_exact = G * dt * dt * k * (k + 1) / 2.0
        assert abs(s.pos_w[0, 2].item() - z_exact) <= 1e-12 * max(1.0, z_exact)
        assert abs(s.vel_w[0, 2].item() - G * dt * k) <= 1e-12
    # after 1 s: z = 9.81 * 481 / 480 / 2 = 4.9152188 m (vs g t^2 / 2 = 4.905 m: the O(dt) bias of Euler)
    assert s.pos_w[0, 2].item() == pytest.approx(4.91521875, abs=1e-10)
    assert torch.equal(s.pos_w[:, :2], zeros(1, 2)) and torch.equal(
        flat(s)[:, 6:], t([[1.0, 0, 0, 0, 0, 0, 0]])
    )


def test_free_fall_rk4_is_exact(make_params):
    # RK4 integrates the constant acceleration exactly: z = g t^2 / 2 = 4.905 m after 1 s
    p = make_params(body_drag_cda_m2=0.0, integrator="rk4")
    s = VehicleState.hover(1, p, dtype=D).replace(thrust_n=zeros(1, 4))
    for _ in range(60):
        s = rigid_body_step(s, no_scale(1), zeros(1), params=p, dt_s=1.0 / 60.0)
    assert s.pos_w[0, 2].item() == pytest.approx(4.905, abs=1e-12)
    assert s.vel_w[0, 2].item() == pytest.approx(9.81, abs=1e-12)


# ------------------------------------------------------------------ invariants of the rigid body


def _spin(params, ang_vel_b, thrust, dt, duration):
    """Max relative drift of E = 1/2 w.I w and of the world angular momentum R (I w + h e_z) over the run."""
    inertia = params.inertia_kg_m2
    thrust = t([thrust])
    # rotor momentum along +z_b: J_R sum_i s_i Omega_max sqrt(f_i / f_max) (0 without thrust)
    h = (
        params.rotor_inertia_kg_m2
        * params.rotor_speed_max_rad_s
        * (torch.sqrt(thrust / params.thrust_max_n) @ params.rotor_spin)
    )
    s = VehicleState.hover(1, params, dtype=D).replace(thrust_n=thrust, ang_vel_b=t([ang_vel_b]))

    def invariants(s):
        w = s.ang_vel_b
        momentum_b = w * inertia + torch.stack((0 * h, 0 * h, h), dim=-1)
        return 0.5 * (w * w * inertia).sum(-1), quat_rotate(s.quat_wb, momentum_b)

    e0, l0 = invariants(s)
    e_drift = l_drift = 0.0
    for _ in range(round(duration / dt)):
        s = rigid_body_step(s, no_scale(1), zeros(1), params=params, dt_s=dt)
        e, l_w = invariants(s)
        e_drift = max(e_drift, abs(e.item() / e0.item() - 1.0))
        l_drift = max(l_drift, ((l_w - l0).norm() / l0.norm()).item())
    return e_drift, l_drift, s


def test_torque_free_spin_rk4_conserves_energy_and_world_momentum(make_params):
    # Asymmetric body tumbling about its intermediate axis (Iyy): w_b changes a lot (w_y 4 -> -4 rad/s in
    # 3 s) while E and L_w = R I w stay put; a sign error in w x I w or a world/body mix-up breaks L_w.
    p = make_params(integrator="rk4", body_drag_cda_m2=0.0)
    e_drift, l_drift, s = _spin(p, (0.3, 4.0, 0.5), (0.0, 0.0, 0.0, 0.0), dt=1.0 / 120.0, duration=3.0)
    assert s.ang_vel_b[0, 1].item() < -3.9  # it did flip
    assert e_drift < 1e-6 and l_drift < 1e-6  # measured 3.7e-10 and 6.8e-9 at dt = 1/120 s


def test_torque_free_spin_euler_drift_is_bounded_and_first_order(make_params):
    # Semi-implicit Euler with the exponential map does not conserve E or L_w exactly; the drift stays small
    # and halves with dt. Measured over 3 s: dt = 1/240 -> E 1.7 %, L 0.84 %; dt = 1/480 -> 0.84 %, 0.42 %.
    p = make_params(body_drag_cda_m2=0.0)
    e1, l1, _ = _spin(p, (0.3, 4.0, 0.5), (0.0, 0.0, 0.0, 0.0), dt=1.0 / 240.0, duration=3.0)
    e2, l2, _ = _spin(p, (0.3, 4.0, 0.5), (0.0, 0.0, 0.0, 0.0), dt=1.0 / 480.0, duration=3.0)
    assert e1 < 0.025 and l1 < 0.0125 and e2 < 0.0125 and l2 < 0.00625
    assert 1.8 < e1 / e2 < 2.2 and 1.8 < l1 / l2 < 2.2


def test_rotor_gyroscopic_torque_conserves_total_momentum(make_params):
    # Motors 1 and 3 (diagonal, both CW) at f_max = 4 N: their thrust makes no moment about the CoG
    # (0.145*4 - 0.145*4 = 0, -(-0.18*4 + 0.18*4) = 0) and with ct = 0 no drag torque either, so the only
    # torque is the gyroscopic -w x h e_z, h = J_R (Omega_1 + Omega_3) = 5e-6 * 7200 = 0.036 N m s. Body +
    # rotors are then torque-free: R (I w + h e_z) is constant (a wrong gyroscopic sign breaks it).
    p = make_params(integrator="rk4", body_drag_cda_m2=0.0, torque_per_thrust_m=0.0)
    _, l_drift, s = _spin(p, (2.0, -1.0, 0.5), (4.0, 0.0, 4.0, 0.0), dt=1.0 / 120.0, duration=1.0)
    assert l_drift < 1e-7  # measured 5.2e-9


# ------------------------------------------------------------------ actuators


def test_motor_lag_step_response_is_exact():
    # f_k = 1 - exp(-k dt / tau) for a unit step from 0: tau = 0.06 s, dt = 1/480 s
    f = zeros(1, 4)
    for k in range(1, 101):
        f = motor_step(f, torch.ones(1, 4, dtype=D), tau_s=0.06, dt_s=1.0 / 480.0)
        torch.testing.assert_close(
            f, torch.full((1, 4), -math.expm1(-k / 480.0 / 0.06), dtype=D), atol=1e-14, rtol=0
        )
    # k = 1: 1 - exp(-0.0347222) = 0.0341263
    f1 = motor_step(zeros(1, 4), torch.ones(1, 4, dtype=D), tau_s=0.06, dt_s=1.0 / 480.0)
    assert f1[0, 0].item() == pytest.approx(0.034126, abs=1e-6)
    # per-env tau (N,): each row lags with its own tau
    f2 = motor_step(zeros(2, 4), torch.ones(2, 4, dtype=D), tau_s=t([0.06, 0.03]), dt_s=0.01)
    torch.testing.assert_close(
        f2[:, 0], t([-math.expm1(-0.01 / 0.06), -math.expm1(-0.01 / 0.03)]), atol=1e-15, rtol=0
    )


def test_physics_step_motor_lag_and_thrust_ceiling(make_params):
    # 2 substeps of dt/2 compose exactly: after n control periods f = f_cmd (1 - exp(-n / 240 / 0.06));
    # a 10 N command is capped at f_max = 4 N.
    p = make_params(wing_area_max_m2=0.0)
    s = VehicleState.hover(1, p, dtype=D).replace(thrust_n=zeros(1, 4))
    cmd = t([[1.0, 2.0, 3.0, 10.0]])
    for _ in range(12):
        s = physics_step(s, cmd, torch.zeros(1, dtype=D), no_scale(1), zeros(1), params=p)
    gain = -math.expm1(-12 / 240 / 0.06)  # 1 - exp(-0.8333) = 0.5654
    torch.testing.assert_close(s.thrust_n, t([[1.0, 2.0, 3.0, 4.0]]) * gain, atol=1e-12, rtol=0)


def test_servo_delay_then_rate_limit():
    # K = 2 steps of delay, rate 6.6667 /s (600 deg/s over a 90 deg range), dt = 1/240 s: 0.0277778 per step.
    # A constant command 1 from step 1 on: steps 1, 2 see the queued zeros; step j >= 3 moves to (j - 2)/36.
    rate, dt = 600.0 / 90.0, 1.0 / 240.0
    opening, queue = torch.zeros(1, dtype=D), torch.zeros(1, 2, dtype=D)
    history = []
    for _ in range(40):
        opening, queue = servo_step(opening, queue, torch.ones(1, dtype=D), rate_per_s=rate, dt_s=dt)
        history.append(opening.item())
    expected = [min(1.0, max(0, j - 2) / 36.0) for j in range(1, 41)]
    np.testing.assert_allclose(history, expected, atol=1e-12, rtol=0)
    assert history[37] == pytest.approx(1.0, abs=1e-12)  # fully open 38 steps = 0.158 s after the command


@pytest.mark.parametrize("delay_steps", [0, 5])
def test_servo_filters_a_one_step_blip(delay_steps):
    # a command of 1 for a single step among zeros moves the opening by at most rate * dt = 0.0277778
    rate, dt = 600.0 / 90.0, 1.0 / 240.0
    opening, queue = torch.zeros(1, dtype=D), torch.zeros(1, delay_steps, dtype=D)
    peak = 0.0
    for k in range(20):
        cmd = torch.full((1,), 1.0 if k == 3 else 0.0, dtype=D)
        opening, queue = servo_step(opening, queue, cmd, rate_per_s=rate, dt_s=dt)
        peak = max(peak, opening.item())
    assert peak == pytest.approx(rate * dt, abs=1e-12)
    assert opening.item() == 0.0


def test_interp_uniform_hand_example():
    # table on the grid 0, 1/3, 2/3, 1: x = 0.5 -> position 1.5 -> 10 + 0.5 * 10 = 15;
    # x = 0.9 -> 2.7 -> 20 + 0.7 * 20 = 34; x = 1 -> 40 (last interval, frac 1); outside [0, 1] clamps.
    table = t([0.0, 10.0, 20.0, 40.0])
    x = t([0.0, 1.0 / 3.0, 0.5, 0.9, 1.0, -0.2, 1.3])
    torch.testing.assert_close(
        interp_uniform(table, x), t([0.0, 10.0, 15.0, 34.0, 40.0, 0.0, 40.0]), atol=1e-12, rtol=0
    )
    # (M, 3) table: each column interpolated alike
    table3 = torch.stack((table, -table, 2 * table), dim=-1)
    torch.testing.assert_close(
        interp_uniform(table3, t([0.5, 0.9])),
        t([[15.0, -15.0, 30.0], [34.0, -34.0, 68.0]]),
        atol=1e-12,
        rtol=0,
    )


# ------------------------------------------------------------------ forces and moments: signs and hand values


def test_thrust_torque_signs(make_params):
    p = make_params()
    # front motors (1, 4) harder: tau_y = 0.145 (2 - 1 - 1 + 2) = 0.29 N m > 0 (nose up), 33.42 rad/s^2
    _, tau = wrench(p, thrust=[2.0, 1.0, 1.0, 2.0])
    torch.testing.assert_close(tau, t([[0.0, 0.29, 0.0]]), atol=1e-12, rtol=0)
    _, ang_acc = rigid_body_accel(t([[1.0, 0, 0, 0]]), zeros(1), zeros(1), tau, params=p)
    assert ang_acc[0, 1].item() == pytest.approx(0.29 / INERTIA[1], abs=1e-9)  # 33.4205
    # left motors (1, 2) harder: tau_x = -sum y_i f_i = 0.18 (2 + 2 - 1 - 1) = 0.36 N m > 0 (right side down)
    _, tau = wrench(p, thrust=[2.0, 2.0, 1.0, 1.0])
    torch.testing.assert_close(tau, t([[0.36, 0.0, 0.0]]), atol=1e-12, rtol=0)
    # CW motors 1, 3 harder: reaction torque -ct (2 - 1 + 2 - 1) = -0.016 * 2 = -0.032 N m (yaw left)
    # (their gyroscopic term is zero at zero body rate)
    _, tau = wrench(p, thrust=[2.0, 1.0, 2.0, 1.0])
    torch.testing.assert_close(tau, t([[0.0, 0.0, -0.032]]), atol=1e-12, rtol=0)
    # total thrust along -z_b
    force, _ = wrench(p, thrust=[2.0, 1.0, 2.0, 1.0])
    torch.testing.assert_close(force, t([[0.0, 0.0, -6.0]]), atol=1e-12, rtol=0)


def test_gyroscopic_torque_hand_value(make_params):
    # thrust (4, 0, 4, 0) N at f_max 4 N: Omega_r = 3600 + 3600 rad/s, h = 5e-6 * 7200 = 0.036 N m s (+z_b).
    # -w x (h e_z) = h (-q, p, 0): w = (1, 0, 0) -> (0, 0.036, 0); w = (0, 1, 0) -> (-0.036, 0, 0);
    # plus the rotor drag torque -0.016 * 8 = -0.128 N m about z_b.
    p = make_params()
    _, tau = wrench(p, thrust=[[4.0, 0.0, 4.0, 0.0]] * 2, ang_vel_b=t([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]))
    torch.testing.assert_close(tau, t([[0.0, 0.036, -0.128], [-0.036, 0.0, -0.128]]), atol=1e-12, rtol=0)


def test_pitched_equilibrium_acceleration(make_params):
    # pitch -40 deg (nose down) with total thrust m g / cos 40 = 8.1319 N: vertical balance,
    # a_x = -g tan(theta) = 9.81 * 0.8390996 = 8.2316 m/s^2 forward (SPEC §1: "-40 deg accelerates")
    p = make_params()
    theta = math.radians(-40.0)
    q = quat_from_euler(t([0.0]), t([theta]), t([0.0]))
    force, tau = wrench(p, thrust=[MASS * G / math.cos(theta) / 4] * 4, quat=q)
    acc_w, ang_acc = rigid_body_accel(q, zeros(1), force, tau, params=p)
    torch.testing.assert_close(acc_w, t([[8.231567, 0.0, 0.0]]), atol=1e-6, rtol=0)
    torch.testing.assert_close(ang_acc, zeros(1), atol=1e-12, rtol=0)


def test_cog_shift_pitch_moment(make_params):
    # Wings open: the CoG moves back by 0.046 / 0.635 * 0.0276 = 0.0019994 m, so equal thrusts (acting at
    # the folded CoG) sit in front of it: tau_y = +f_total * 0.0019994 = 6.22935 * 0.0019994 = 0.012455 N m
    # (nose up; = -f_total * cog_shift_m, cog_shift_m = -0.0019994). At zero airspeed the wing adds nothing.
    p = make_params(wing_area_max_m2=0.1, wing_centroid_open_b=(-0.03, 0.0, 0.0))
    assert p.cog_shift_m == pytest.approx(-SHIFT_M, abs=1e-15)
    hover = [MASS * G / 4] * 4
    _, tau = wrench(p, thrust=[hover] * 3, opening=1.0)
    assert tau[0, 1].item() == pytest.approx(MASS * G * SHIFT_M, abs=1e-12)
    assert tau[0, 1].item() == pytest.approx(0.0124548, abs=1e-7)
    _, tau_half = wrench(p, thrust=hover, opening=0.5)
    assert tau_half[0, 1].item() == pytest.approx(0.5 * MASS * G * SHIFT_M, abs=1e-12)
    _, tau_folded = wrench(p, thrust=hover, opening=0.0)
    torch.testing.assert_close(tau_folded, zeros(1), atol=1e-15, rtol=0)


def test_wing_force_and_moment_at_the_centroid(make_params):
    # Level body sinking forward at 5 m/s, 30 deg below the horizon (v_b = (4.3301, 0, 2.5)): alpha = 30 deg.
    # Wing fully open, A = 0.1 m^2: lift + drag is the normal force -rho A |v| (v . n) n
    # = 1.23 * 0.1 * 5 * 2.5 = 1.5375 N along -z_b (lift 1.3315 N, drag 0.76875 N). Its point: centroid
    # (-0.03, 0, 0) minus the CoG shift (-0.0019994) -> r = (-0.0280006, 0, 0);
    # torque r x F = (0, -r_x F_z, 0) = (0, -0.0430509, 0) (nose down).
    p = make_params(wing_area_max_m2=0.1, wing_centroid_open_b=(-0.03, 0.0, 0.0), body_drag_cda_m2=0.0)
    vel = t([[5.0 * math.cos(math.radians(30)), 0.0, 2.5]])
    force, tau = wrench(p, thrust=[0.0] * 4, vel_w=vel, opening=1.0)
    torch.testing.assert_close(force, t([[0.0, 0.0, -1.5375]]), atol=1e-12, rtol=0)
    r_x = -0.03 + SHIFT_M
    torch.testing.assert_close(tau, t([[0.0, r_x * 1.5375, 0.0]]), atol=1e-12, rtol=0)
    # the same airspeed from a tail wind of the opposite sign gives the same wrench (air-relative velocity)
    force_w, tau_w = wrench(p, thrust=[0.0] * 4, vel_w=zeros(1), wind_w=-vel, opening=1.0)
    torch.testing.assert_close((force_w, tau_w), (force, tau), atol=1e-15, rtol=0)


def test_wing_damps_pitch_rate(make_params):
    # At rest with a pitch rate q = 2 rad/s the rear wing (r_x = -0.0280006 m) moves down at 0.0560012 m/s
    # (w x r = (0, 0, -q r_x)): the air pushes it up with rho A v^2 = 1.23 * 0.1 * 0.0560012^2 = 3.8574e-4 N,
    # a nose-down moment r_x F_z = -1.0801e-5 N m that opposes q.
    p = make_params(wing_area_max_m2=0.1, wing_centroid_open_b=(-0.03, 0.0, 0.0))
    force, tau = wrench(p, thrust=[0.0] * 4, ang_vel_b=t([[0.0, 2.0, 0.0]]), opening=1.0)
    v_z = 2.0 * (0.03 - SHIFT_M)
    torch.testing.assert_close(force, t([[0.0, 0.0, -1.23 * 0.1 * v_z**2]]), atol=1e-15, rtol=0)
    torch.testing.assert_close(
        tau, t([[0.0, (-0.03 + SHIFT_M) * 1.23 * 0.1 * v_z**2, 0.0]]), atol=1e-15, rtol=0
    )


def test_body_drag_uses_air_relative_velocity(make_params):
    # moving with the wind: no drag; at rest in a 5 m/s head wind (wind_w = (-5, 0, 0)):
    # 1/2 rho CdA v^2 = 0.15375 N pushing backward (world -x), the same as flying at 5 m/s in still air
    p = make_params()
    vel = t([[5.0, 0.0, 0.0]])
    force, _ = wrench(p, thrust=[0.0] * 4, vel_w=vel, wind_w=vel)
    torch.testing.assert_close(force, zeros(1), atol=1e-15, rtol=0)
    force, _ = wrench(p, thrust=[0.0] * 4, vel_w=zeros(1), wind_w=-vel)
    torch.testing.assert_close(force, t([[-0.15375, 0.0, 0.0]]), atol=1e-14, rtol=0)


# ------------------------------------------------------------------ batching


def _batch_inputs(n=5, seed=0):
    g = torch.Generator().manual_seed(seed)

    def r(*shape, scale=1.0):
        return scale * torch.randn(*shape, generator=g, dtype=D)

    quat = quat_exp(r(n, 3, scale=0.5))
    return dict(
        pos_w=r(n, 3),
        vel_w=r(n, 3, scale=3.0),
        quat_wb=quat,
        ang_vel_b=r(n, 3),
        thrust_n=1.5 + r(n, 4, scale=0.3),
        wing_opening=torch.rand(n, generator=g, dtype=D),
        wing_cmd_queue=torch.rand(n, 5, generator=g, dtype=D),
        thrust_cmd=1.5 + r(n, 4, scale=0.5),
        coef=0.5 + torch.rand(n, 2, generator=g, dtype=D),
        wind=r(n, 3),
        wing_cmd=torch.rand(24, n, generator=g, dtype=D),
    )


def _run(params, inp, idx):
    s = VehicleState(
        **{
            k: inp[k][idx]
            for k in ("pos_w", "vel_w", "quat_wb", "ang_vel_b", "thrust_n", "wing_opening", "wing_cmd_queue")
        }
    )  # energy_j and the stored accelerations start at zero
    for k in range(24):
        s = physics_step(
            s,
            inp["thrust_cmd"][idx],
            inp["wing_cmd"][k, idx],
            inp["coef"][idx],
            inp["wind"][idx],
            params=params,
        )
    return torch.cat(
        (flat(s), s.thrust_n, s.wing_opening.unsqueeze(-1), s.wing_cmd_queue, s.energy_j.unsqueeze(-1), s.acc_w,
         s.ang_acc_b),
        dim=-1,
    )


@pytest.mark.parametrize("integrator", ["euler", "rk4", "midpoint"])
def test_batched_equals_one_by_one(make_params, integrator):
    # 5 different envs (state, servo queue, commands, coefficient scales, wind) for 24 control periods (0.1 s),
    # every aerodynamic term on
    p = make_params(
        integrator=integrator, wing_area_max_m2=0.08, wing_centroid_open_b=(-0.03, 0.0, -0.01), **ALL_TERMS
    )
    inp = _batch_inputs()
    batch = _run(p, inp, slice(0, 5))
    for i in range(5):
        torch.testing.assert_close(_run(p, inp, slice(i, i + 1)), batch[i : i + 1], atol=1e-12, rtol=0)


@pytest.mark.parametrize("integrator", ["euler", "rk4", "midpoint"])
def test_per_env_parameters_equal_one_by_one(make_params, integrator):
    # per-env parameter tensors (N,) give the same result as running each env with its own float parameters
    per_env = dict(
        mass_kg=t([0.6, 0.635, 0.7, 0.65, 0.62]),
        thrust_max_n=t([3.5, 4.0, 4.5, 5.0, 3.0]),
        motor_tau_s=t([0.03, 0.04, 0.06, 0.05, 0.02]),
        body_drag_cda_m2=t([0.0, 0.01, 0.02, 0.005, 0.015]),
        servo_rate_per_s=t([3.0, 6.0, 6.6667, 10.0, 1.0]),
        wing_area_scale=t([0.5, 1.0, 1.5, 0.2, 0.8]),
        rotor_drag_kg_rad=t([1e-5, 0.0, 2e-5, 1.1e-5, 5e-6]),
    )
    terms = {k: v for k, v in ALL_TERMS.items() if k != "rotor_drag_kg_rad"}
    kw = dict(integrator=integrator, wing_area_max_m2=0.08, wing_centroid_open_b=(-0.03, 0.0, -0.01), **terms)
    inp = _batch_inputs(seed=1)
    batch = _run(make_params(**kw, **per_env), inp, slice(0, 5))
    for i in range(5):
        single = make_params(**kw, **{k: v[i].item() for k, v in per_env.items()})
        torch.testing.assert_close(_run(single, inp, slice(i, i + 1)), batch[i : i + 1], atol=1e-12, rtol=0)


# ------------------------------------------------------------------ convergence order


def _trajectory(params, dt, duration=0.5):
    """Spinning, tumbling vehicle with an open wing in a side wind: the wing force depends on v, q and w."""
    s = VehicleState.hover(1, params, dtype=D).replace(
        vel_w=t([[6.0, 0.5, -1.0]]),
        ang_vel_b=t([[1.0, -2.0, 3.0]]),
        thrust_n=t([[2.0, 1.0, 1.8, 1.2]]),
        wing_opening=t([1.0]),
    )
    for _ in range(round(duration / dt)):
        s = rigid_body_step(s, t([[1.2, 0.8]]), t([[0.5, -1.0, 0.3]]), params=params, dt_s=dt)
    return flat(s)


def test_convergence_orders(make_params):
    # Error at t = 0.5 s vs an RK4 reference at dt = 1/960 s, for dt = 1/60, 1/120, 1/240:
    # measured RK4 errors 1.6e-6, 1.0e-7, 6.3e-9 (x 1/16 per halving), Euler 0.14, 0.070, 0.035 (x 1/2),
    # midpoint (x 1/4; its predictor starts from zero stored accelerations, an O(dt^2) start-up error).
    kw = dict(wing_area_max_m2=0.1, wing_centroid_open_b=(-0.03, 0.0, -0.01))
    ref = _trajectory(make_params(integrator="rk4", **kw), 1.0 / 960.0)
    dts = np.array([1.0 / 60.0, 1.0 / 120.0, 1.0 / 240.0])
    for integrator, order in (("rk4", 4.0), ("euler", 1.0), ("midpoint", 2.0)):
        p = make_params(integrator=integrator, **kw)
        errors = np.array([(_trajectory(p, dt) - ref).abs().max().item() for dt in dts])
        slope = np.polyfit(np.log(dts), np.log(errors), 1)[0]
        assert abs(slope - order) < 0.25, (integrator, errors, slope)


# ------------------------------------------------------------------ actuator curves inside a control period


def test_motor_curve_inside_the_period_hand_values(make_params):
    # tau = 0.06 s, 2 substeps of h = 1/480 s; a step from 0 to a 2 N target.
    # f(t) = 2 (1 - exp(-t / tau)): at the period's end t = 1/240 s, 2 (1 - 0.9329120) = 0.1341761 N
    # (the old exact lag); mean over substep 0: 2 (1 - tau/h (1 - e^{-h/tau})) = 2 (1 - 0.9828381) = 0.0343238 N,
    # over substep 1: 2 (1 - tau/h (e^{-h/tau} - e^{-2h/tau})) = 2 (1 - 0.9492974) = 0.1014051 N.
    p = make_params()
    assert p.lag_decay[2] == pytest.approx(math.exp(-1.0 / 480.0 / 0.06), abs=1e-15)  # 0.9658737
    path = ActuatorPath(zeros(1, 4), torch.full((1, 4), 2.0, dtype=D), t([0.2]), t([0.01]))
    for got, want in ((thrust_at(path, 4, params=p), 0.13417608), (thrust_mean(path, 0, params=p), 0.03432381),
                      (thrust_mean(path, 1, params=p), 0.10140511)):
        torch.testing.assert_close(got, torch.full((1, 4), want, dtype=D), atol=1e-8, rtol=0)
    # the mean lies between the substep's end values (the lag is monotone)
    assert 0.0 < thrust_mean(path, 0, params=p)[0, 0] < thrust_at(path, 2, params=p)[0, 0]


def test_servo_curve_inside_the_period_hand_values(make_params):
    # r = 6.6667 /s, h = 1/480 s: r h = 0.0138889, r h / 2 = 0.0069444, r H = 0.0277778.
    p = make_params()
    # delta = +0.01: reached at t* = 0.01 / r = 1.5 ms < h. o(h/2) = 0.2 + 0.0069444, then 0.21.
    # mean over substep 0: (ramp 1/2 0.01 1.5e-3 + flat 0.01 (h - 1.5e-3)) / h = 1.3333e-5 * 480 = 0.0064 -> 0.2064;
    # from G(h) = c h - c|c| / (2 r), c = 0.01: 0.01 / 480 - 1e-4 / 13.3333 = 1.3333e-5 (the same).
    path = ActuatorPath(zeros(1, 4), zeros(1, 4), t([0.2]), t([0.01]))
    torch.testing.assert_close(opening_at(path, 1, params=p), t([0.2 + 0.00694444444]), atol=1e-10, rtol=0)
    for j in (2, 3, 4):
        torch.testing.assert_close(opening_at(path, j, params=p), t([0.21]), atol=1e-15, rtol=0)
    torch.testing.assert_close(opening_mean(path, 0, params=p), t([0.2064]), atol=1e-12, rtol=0)
    torch.testing.assert_close(opening_mean(path, 1, params=p), t([0.21]), atol=1e-12, rtol=0)
    # delta = -0.05, not reached: a ramp at -r; end 0.2 - 0.0277778, means -r h/2 and -r 3h/2 from 0.2
    path = ActuatorPath(zeros(1, 4), zeros(1, 4), t([0.2]), t([-0.05]))
    torch.testing.assert_close(opening_at(path, 4, params=p), t([0.2 - 0.0277777778]), atol=1e-10, rtol=0)
    torch.testing.assert_close(opening_mean(path, 0, params=p), t([0.2 - 0.0069444444]), atol=1e-10, rtol=0)
    torch.testing.assert_close(opening_mean(path, 1, params=p), t([0.2 - 0.0208333333]), atol=1e-10, rtol=0)


@pytest.mark.parametrize("integrator", ["euler", "rk4", "midpoint"])
def test_physics_step_ends_on_the_exact_actuator_values(make_params, integrator):
    # whatever the integrator and substeps, the period ends on the exact lag and the rate-limited opening
    # (servo_step): thrust f_cmd (1 - exp(-12 / 240 / 0.06)) after 12 periods, opening (j - 5) / 36 once the
    # 5-step delay has passed (a constant command 1 from the first period on)
    for substeps in (1, 3):
        p = make_params(integrator=integrator, substeps=substeps, wing_area_max_m2=0.05)
        s = VehicleState.hover(1, p, dtype=D).replace(thrust_n=zeros(1, 4))
        cmd = t([[1.0, 2.0, 3.0, 10.0]])
        for _ in range(12):
            s = physics_step(s, cmd, torch.ones(1, dtype=D), no_scale(1), zeros(1), params=p)
        gain = -math.expm1(-12 / 240 / 0.06)
        torch.testing.assert_close(s.thrust_n, t([[1.0, 2.0, 3.0, 4.0]]) * gain, atol=1e-12, rtol=0)
        torch.testing.assert_close(s.wing_opening, t([7.0 / 36.0]), atol=1e-12, rtol=0)


def _period_flight(params, periods=24):
    """Tumbling flight through 24 control periods with a new thrust command each period and the wing
    opening (servo moving, never at its target: no kink), every aerodynamic term on. Final flat state."""
    s = VehicleState.hover(1, params, dtype=D).replace(
        vel_w=t([[6.0, 0.5, -1.0]]), ang_vel_b=t([[1.0, -2.0, 3.0]]), thrust_n=t([[2.0, 1.0, 1.8, 1.2]])
    )
    for k in range(periods):
        cmd = t([[1.6 + 0.8 * math.sin(0.7 * k), 1.6 - 0.6 * math.cos(0.5 * k), 2.0, 1.2 + 0.5 * math.sin(k)]])
        s = physics_step(s, cmd, torch.ones(1, dtype=D), t([[1.2, 0.8]]), t([[0.5, -1.0, 0.3]]), params=params)
    return torch.cat((flat(s), s.thrust_n, s.wing_opening.unsqueeze(-1)), dim=-1)


def test_period_integrators_converge_with_their_order(make_params):
    # The actuators move inside every period (lag towards a new command, servo ramp); RK4 evaluates them at
    # its stage instants, so it stays fourth order across periods (with the thrust held at its end value, as
    # before, it was first order). Errors vs RK4 with 16 substeps, for 1, 2, 4 substeps per 1/240 s period,
    # measured: RK4 3.9e-9, 2.5e-10, 1.5e-11; midpoint 2.1e-4, 5.0e-5, 1.2e-5; Euler 5.5e-3, 2.7e-3, 1.4e-3.
    kw = dict(wing_area_max_m2=0.1, wing_centroid_open_b=(-0.03, 0.0, -0.01), servo_delay_steps=0, **ALL_TERMS)
    ref = _period_flight(make_params(integrator="rk4", substeps=16, **kw))
    subs = np.array([1, 2, 4])
    for integrator, order in (("rk4", 4.0), ("midpoint", 2.0), ("euler", 1.0)):
        errors = np.array(
            [(_period_flight(make_params(integrator=integrator, substeps=int(n), **kw)) - ref).abs().max().item()
             for n in subs]
        )
        slope = -np.polyfit(np.log(subs), np.log(errors), 1)[0]
        assert abs(slope - order) < 0.35, (integrator, errors, slope)


def test_midpoint_stores_its_accelerations(make_params):
    # hover is an equilibrium: the stored accelerations stay zero; a free fall stores (0, 0, g) and no rotation
    p = make_params(integrator="midpoint")
    s = physics_step(VehicleState.hover(1, p, dtype=D), torch.full((1, 4), MASS * G / 4, dtype=D),
                     torch.zeros(1, dtype=D), no_scale(1), zeros(1), params=p)
    torch.testing.assert_close(s.acc_w, zeros(1), atol=1e-12, rtol=0)
    p = make_params(integrator="midpoint", body_drag_cda_m2=0.0)
    s = VehicleState.hover(1, p, dtype=D).replace(thrust_n=zeros(1, 4))
    s = rigid_body_step(s, no_scale(1), zeros(1), params=p, dt_s=1.0 / 240.0)
    torch.testing.assert_close(s.acc_w, t([[0.0, 0.0, G]]), atol=1e-12, rtol=0)
    torch.testing.assert_close(s.ang_acc_b, zeros(1), atol=1e-15, rtol=0)
    # and integrates the constant acceleration exactly: z = g dt^2 / 2, v = g dt
    assert s.pos_w[0, 2].item() == pytest.approx(G / 240.0**2 / 2.0, abs=1e-15)


def test_derived_parameters_follow_replace(make_params):
    # dataclasses.replace runs __post_init__ again: the lag factors, the integrator and per-env columns follow
    p = make_params(substeps=1)
    q = dataclasses.replace(p, motor_tau_s=0.03, integrator="rk4", mass_kg=t([0.6, 0.7]))
    assert q.lag_decay[2] == pytest.approx(math.exp(-1.0 / 240.0 / 0.03), abs=1e-15)
    assert PERIOD_STEPS[q.integrator] is not PERIOD_STEPS[p.integrator] and q.substeps == 1  # (issue 18: by name)
    torch.testing.assert_close(q.inv_mass_col, t([[1 / 0.6], [1 / 0.7]]), atol=1e-15, rtol=0)
    with pytest.raises(ConfigError, match="integrator"):
        dataclasses.replace(p, integrator="leapfrog")


def test_battery_energy_and_thrust_scale(make_params):
    # hover thrust 1.5573375 N per rotor: P = sum f^1.5 / (sqrt(2 rho A) eta), A = pi 0.0508^2 = 8.10732e-3 m^2,
    # sqrt(2 * 1.23 * A) = 0.1412233, eta = 0.5 -> 14.16197 * 4 * 1.9434533 = 110.0925 W; one period: 0.4587189 J.
    # The next period's motor target is scaled by 1 - k E = 1 - 0.1 * 0.4587189 = 0.9541281.
    p = make_params(battery_sag_per_j=0.1)
    s = VehicleState.hover(1, p, dtype=D)
    cmd = s.thrust_n.clone()
    s = physics_step(s, cmd, torch.zeros(1, dtype=D), no_scale(1), zeros(1), params=p)
    assert s.energy_j.item() == pytest.approx(0.45871892, abs=1e-7)
    torch.testing.assert_close(s.thrust_n, cmd, atol=1e-12, rtol=0)  # the first period ran at full scale
    f0 = s.thrust_n.clone()
    s = physics_step(s, cmd, torch.zeros(1, dtype=D), no_scale(1), zeros(1), params=p)
    target = cmd * (1.0 - 0.1 * 0.45871892)
    torch.testing.assert_close(s.thrust_n, target + (f0 - target) * math.exp(-1 / 240 / 0.06), atol=1e-8, rtol=0)
    # off (the default): the energy stays zero
    s = physics_step(VehicleState.hover(1, make_params(), dtype=D), cmd, torch.zeros(1, dtype=D), no_scale(1),
                     zeros(1), params=make_params())
    assert s.energy_j.item() == 0.0


# ------------------------------------------------------------------ rotation helpers used by the step


def test_attitude_trig_from_the_rotation_matrix():
    # the controller takes roll/pitch sines and cosines from R (R32, R33, -R31) instead of sin/cos of the
    # angles: the same values to rounding, also near +-90 deg of pitch and across +-180 deg of roll
    g = torch.Generator().manual_seed(5)
    angles = (torch.rand(64, 3, generator=g, dtype=D) - 0.5) * t([6.0, 3.1, 6.0])
    angles[:3] = t([[3.1, 1.55, -3.1], [-3.1, -1.55, 0.3], [0.0, 0.0, 0.0]])
    q = quat_from_euler(*angles.unbind(-1))
    trig = euler_from_quat_trig(q)
    roll, pitch, yaw = euler_from_quat(q)
    torch.testing.assert_close(torch.stack((trig.roll, trig.pitch, trig.yaw)), torch.stack((roll, pitch, yaw)),
                               atol=0, rtol=0)
    for got, want in ((trig.sin_roll, torch.sin(roll)), (trig.cos_roll, torch.cos(roll)),
                      (trig.sin_pitch, torch.sin(pitch)), (trig.cos_pitch, torch.cos(pitch))):
        torch.testing.assert_close(got, want, atol=1e-12, rtol=0)
    w = torch.randn(64, 3, generator=g, dtype=D)
    torch.testing.assert_close(euler_rates_trig(trig, w), euler_rates(roll, pitch, w), atol=1e-9, rtol=1e-12)


def test_small_angle_quaternion_exp():
    # fourth-order series: at |phi| = 0.05 rad (12 rad/s for h/2 at 240 Hz) it matches exp to ~1e-11
    g = torch.Generator().manual_seed(6)
    rotvec = torch.randn(32, 3, generator=g, dtype=D)
    rotvec = 0.05 * rotvec / rotvec.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(quat_exp_small(rotvec), quat_exp(rotvec), atol=1e-11, rtol=0)
    torch.testing.assert_close(quat_exp_small(torch.zeros(1, 3, dtype=D)), t([[1.0, 0.0, 0.0, 0.0]]), atol=0, rtol=0)


# ------------------------------------------------------------------ config of the added terms


def test_config_switches_the_added_terms():
    # defaults: rotor inflow, rotor drag, wing C_D0 and the post-stall cap on, battery sag off; 0 turns each off
    on = DynamicsParams.from_config(FlightConfig(), dtype=D)
    assert on.rotor_inflow_on and on.rotor_drag_on and not on.battery_on
    assert on.wing_normal_coef_max == 1.17
    # C_D0 on the geometric area = (C_D0 / area factor) x the effective area: 0.02 / 0.1038 = 0.1926782
    hand = DynamicsParams.from_config(FlightConfig(aero=AeroConfig(wing_cd0=0.02, area_factor=0.1038)), dtype=D)
    assert hand.wing_cd0_per_area == pytest.approx(0.1926782, rel=1e-6)
    assert (on.integrator, on.substeps) == ("midpoint", 1)
    off = DynamicsParams.from_config(
        FlightConfig(
            vehicle=VehicleConfig(rotor_sigma_a=0.0, rotor_drag_kg_rad=0.0),
            aero=AeroConfig(wing_cd0=0.0, wing_normal_coef_max=0.0),
        ),
        dtype=D,
    )
    assert not (off.rotor_aero_on or off.battery_on) and off.wing_cd0_per_area == 0.0
    for bad in (dict(rotor_drag_kg_rad=-1e-5), dict(rotor_sigma_a=float("nan")), dict(battery_sag_per_kj=2.0)):
        with pytest.raises(ConfigError):
            VehicleConfig(**bad)
    with pytest.raises(ConfigError, match="wing_normal_coef_max"):
        AeroConfig(wing_normal_coef_max=0.2)
    with pytest.raises(ConfigError, match="integrator"):
        SimConfig(integrator="verlet")
