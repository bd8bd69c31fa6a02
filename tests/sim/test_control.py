"""Integral backstepping + mixer (SPEC §5): hand examples, signs, saturation, closed-loop poles."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import torch

from flysquirrel.config import ControlConfig, TrajectoryConfig, VehicleConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.control import (
    ControllerState,
    ControlParams,
    attitude_torque,
    closed_loop_polynomial,
    collective_thrust,
    control_step,
    mix,
    mixer_matrix,
)
from flysquirrel.sim.rotation import euler_from_quat, quat_from_euler, quat_integrate
from flysquirrel.sim.trajectory import reference_table, reference_times

VEHICLE = VehicleConfig(thrust_max_n=4.0)  # the hand examples below use 4 N motors (0.2 N minimum)
WEIGHT = 0.635 * 9.81  # 6.22935 N


def params(dtype=torch.float64, **control_kw) -> ControlParams:
    return ControlParams.from_config(VEHICLE, ControlConfig(**control_kw), dtype=dtype)


def zeros(n: int, dtype=torch.float64) -> torch.Tensor:
    return torch.zeros(n, 3, dtype=dtype)


# ---------------------------------------------------------------- mixer


def test_mixer_round_trip_and_rows():
    t = mixer_matrix(VEHICLE)
    assert t.dtype == torch.float64 and t.shape == (4, 4)
    torch.testing.assert_close(torch.linalg.inv(t) @ t, torch.eye(4, dtype=torch.float64), atol=1e-12, rtol=0)
    p = params()
    torch.testing.assert_close(p.mixer_inv @ p.mixer, torch.eye(4, dtype=torch.float64), atol=1e-12, rtol=0)
    # Row 3 (pitch) is [d_fp, -d_bp, -d_bp, d_fp] (the paper's d_fr there is the typo).
    torch.testing.assert_close(t[2], torch.tensor([0.145, -0.145, -0.145, 0.145], dtype=torch.float64))


def test_hover_splits_weight_evenly():
    # U = (m g, 0, 0, 0) -> F_i = m g / 4 = 0.635 * 9.81 / 4 = 1.5573375 N
    f = mix(torch.tensor([WEIGHT], dtype=torch.float64), zeros(1), params=params())
    torch.testing.assert_close(f, torch.full((1, 4), 1.5573375, dtype=torch.float64), atol=1e-9, rtol=0)


def test_pitch_sign_and_hand_example():
    t = mixer_matrix(VEHICLE)
    # Front motors (1, 4) pushing harder pitch the nose up: U_pitch = 0.145 (2 - 1 - 1 + 2) = 0.29 N m > 0
    u = t @ torch.tensor([2.0, 1.0, 1.0, 2.0], dtype=torch.float64)
    assert u[2].item() == pytest.approx(0.29, abs=1e-12)
    assert u[1].item() == pytest.approx(0.0, abs=1e-12) and u[3].item() == pytest.approx(0.0, abs=1e-12)
    # Inverse: U_pitch = 0.1 N m adds 0.1 / (4 * 0.145) = 0.1724138 N to the front motors,
    # and removes it at the rear.
    f = mix(
        torch.tensor([WEIGHT], dtype=torch.float64),
        torch.tensor([[0.0, 0.1, 0.0]], dtype=torch.float64),
        params=params(),
    )
    d = 0.1 / 0.58
    expected = torch.tensor(
        [[1.5573375 + d, 1.5573375 - d, 1.5573375 - d, 1.5573375 + d]], dtype=torch.float64
    )
    torch.testing.assert_close(f, expected, atol=1e-9, rtol=0)


def test_roll_and_yaw_signs():
    t = mixer_matrix(VEHICLE)
    # Left motors (1, 2) harder -> positive roll (right wing down): 0.18 (1 + 1) = 0.36 N m
    assert (t @ torch.tensor([1.0, 1.0, 0.0, 0.0], dtype=torch.float64))[1].item() == pytest.approx(0.36)
    # CW rotors 1, 3 (spin +z_b) react with -ct f about z_b: -0.016 (1 + 1) = -0.032 N m
    assert (t @ torch.tensor([1.0, 0.0, 1.0, 0.0], dtype=torch.float64))[3].item() == pytest.approx(-0.032)
    # A positive yaw command therefore speeds up the CCW rotors 2, 4: +0.01 / (4 * 0.016) = +0.15625 N
    f = mix(
        torch.tensor([WEIGHT], dtype=torch.float64),
        torch.tensor([[0.0, 0.0, 0.01]], dtype=torch.float64),
        params=params(),
    )
    torch.testing.assert_close(
        f - 1.5573375,
        torch.tensor([[-0.15625, 0.15625, -0.15625, 0.15625]], dtype=torch.float64),
        atol=1e-9,
        rtol=0,
    )


def test_clipping_to_motor_limits():
    # U_pitch = 5 N m: front 1.557 + 5/0.58 = 10.18 N -> 4.0 N (f_max);
    # rear 1.557 - 8.62 < 0 -> 0.2 N (0.05 f_max)
    f = mix(
        torch.tensor([WEIGHT], dtype=torch.float64),
        torch.tensor([[0.0, 5.0, 0.0]], dtype=torch.float64),
        params=params(),
    )
    torch.testing.assert_close(f, torch.tensor([[4.0, 0.2, 0.2, 4.0]], dtype=torch.float64))


def test_collective_thrust():
    p = params()
    roll = torch.zeros(4, dtype=torch.float64)
    pitch = torch.tensor(
        [0.0, math.radians(60.0), math.radians(70.0), math.radians(90.0)], dtype=torch.float64
    )
    # level: m g; 60 deg: m g / 0.5 = 12.4587 N; 70 deg: m g / 0.34202 = 18.21 N > 4 * 4 N -> 16 N;
    # 90 deg: cos floored, clipped to 16 N
    expected = torch.tensor([WEIGHT, 2 * WEIGHT, 16.0, 16.0], dtype=torch.float64)
    torch.testing.assert_close(collective_thrust(roll, pitch, params=p), expected)


# ---------------------------------------------------------------- backstepping law


def test_pitch_hand_example():
    # e1 = 0.1 rad (pitch), dt = 0.01: chi = 0.001; w_d = 20 * 0.1 + 5 * 0.001 = 2.005 = e2;
    # U / Iyy = (1 - 400 + 5) 0.1 + 40 * 2.005 - 100 * 0.001 = -39.4 + 80.2 - 0.1 = 40.7
    # (= Kp e1 + Ki chi = 406 * 0.1 + 100 * 0.001); U = 0.008677313 * 40.7 = 0.35316664 N m
    ref = torch.tensor([[0.0, 0.1, 0.0]], dtype=torch.float64)
    torque, state = attitude_torque(
        zeros(1),
        zeros(1),
        ref,
        zeros(1),
        zeros(1),
        ControllerState.zeros(1, dtype=torch.float64),
        torch.zeros(1, dtype=torch.float64),
        params=params(),
        dt=0.01,
    )
    torch.testing.assert_close(torque, torch.tensor([[0.0, 0.008677313 * 40.7, 0.0]], dtype=torch.float64))
    torch.testing.assert_close(state.chi, torch.tensor([[0.0, 0.001, 0.0]], dtype=torch.float64))


def test_state_in_and_out_accumulates_and_clamps():
    p = params()
    err = torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64)
    state0 = ControllerState.zeros(1, dtype=torch.float64)
    _, state1 = attitude_torque(
        zeros(1), zeros(1), err, zeros(1), zeros(1), state0, torch.zeros(1), params=p, dt=0.01
    )
    _, state2 = attitude_torque(
        zeros(1), zeros(1), err, zeros(1), zeros(1), state1, torch.zeros(1), params=p, dt=0.01
    )
    assert torch.equal(state0.chi, zeros(1))  # the input state is not mutated
    torch.testing.assert_close(state1.chi, err * 0.01)  # (0.001, -0.002, 0.003) rad s
    torch.testing.assert_close(state2.chi, err * 0.02)
    # Anti-windup: 0.499 + 1.0 * 0.01 = 0.509 -> 0.5 (limit); -0.499 - 0.01 -> -0.5; 0.2 + 0.01 = 0.21 stays
    near = ControllerState(chi=torch.tensor([[0.499, -0.499, 0.2]], dtype=torch.float64))
    big = torch.tensor([[1.0, -1.0, 1.0]], dtype=torch.float64)
    _, clamped = attitude_torque(
        zeros(1), zeros(1), big, zeros(1), zeros(1), near, torch.zeros(1), params=p, dt=0.01
    )
    torch.testing.assert_close(clamped.chi, torch.tensor([[0.5, -0.5, 0.21]], dtype=torch.float64))


def test_yaw_error_takes_the_short_way():
    # ref = pi - 0.1, yaw = -pi + 0.1: the error is -0.2 rad, not 2 pi - 0.2; chi = -0.2 * 0.01
    ref = torch.tensor([[0.0, 0.0, math.pi - 0.1]], dtype=torch.float64)
    att = torch.tensor([[0.0, 0.0, -math.pi + 0.1]], dtype=torch.float64)
    _, state = attitude_torque(
        att,
        zeros(1),
        ref,
        zeros(1),
        zeros(1),
        ControllerState.zeros(1, dtype=torch.float64),
        torch.zeros(1),
        params=params(),
        dt=0.01,
    )
    torch.testing.assert_close(state.chi, torch.tensor([[0.0, 0.0, -0.002]], dtype=torch.float64))


def test_zero_error_leaves_feedforward_and_cancels_the_model():
    # No tracking error: U = I (ref_acc - a_model). At zero attitude Euler rates = body rates, so the
    # command must cancel the simulator's own torques: tau + (-w x I w) + tau_gyro = I ref_acc,
    # with tau_gyro = -w x (J_R Omega_r e_z).
    p = params()
    rates = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [-0.5, 0.7, -1.5]], dtype=torch.float64)
    omega_r = torch.tensor([0.0, 1000.0, -300.0], dtype=torch.float64)
    ref_acc = torch.tensor([[1.0, -2.0, 0.5], [0.0, 0.0, 0.0], [3.0, 1.0, -1.0]], dtype=torch.float64)
    att = torch.tensor([[0.1, -0.2, 0.3]], dtype=torch.float64).expand(3, 3)
    torque, _ = attitude_torque(
        att,
        rates,
        att,
        rates,
        ref_acc,
        ControllerState.zeros(3, dtype=torch.float64),
        omega_r,
        params=p,
        dt=0.01,
    )
    inertia = torch.tensor(VEHICLE.inertia_kg_m2, dtype=torch.float64)
    h_rotor = torch.zeros(3, 3, dtype=torch.float64)
    h_rotor[:, 2] = VEHICLE.rotor_inertia_kg_m2 * omega_r
    tau_gyro = -torch.linalg.cross(rates, h_rotor, dim=-1)
    model_torque = -torch.linalg.cross(rates, inertia * rates, dim=-1) + tau_gyro
    torch.testing.assert_close(torque + model_torque, inertia * ref_acc, atol=1e-12, rtol=0)
    # Hand check row 1 (no ref_acc): roll = -(q r (Iyy - Izz) - J_R q Omega_r)
    #   = -(6 (0.008677313 - 0.013775190) - 5e-6 * 2 * 1000) = 0.030587262 + 0.01 = 0.040587262 N m
    assert torque[1, 0].item() == pytest.approx(0.040587262, abs=1e-9)


def test_closed_loop_polynomial_formula():
    assert closed_loop_polynomial(20.0, 20.0, 5.0) == (1.0, 40.0, 406.0, 100.0)
    assert closed_loop_polynomial(8.0, 8.0, 1.0) == (1.0, 16.0, 66.0, 8.0)  # 1 + 64 + 1 = 66


@pytest.mark.parametrize("axis,gains", [(0, (20.0, 20.0, 5.0)), (1, (20.0, 20.0, 5.0)), (2, (8.0, 8.0, 1.0))])
def test_state_matrix_from_the_code_has_the_polynomial_poles(axis, gains):
    # Continuous closed loop of the law on the double integrator angle_ddot = U / I, ref = 0, state
    # x = (chi, angle, rate): chi_dot = e1 = -angle, angle_dot = rate, rate_dot = U(x) / I.
    # dt = 0 makes the code's chi update the identity, so dU/dx is the law's own gain row (linear, exact).
    p = params(integral_limit_rad_s=10.0)
    inertia = VEHICLE.inertia_kg_m2[axis]

    def accel(x: torch.Tensor) -> torch.Tensor:
        att, rate, chi = zeros(1), zeros(1), zeros(1)
        att[0, axis], rate[0, axis], chi[0, axis] = x[1], x[2], x[0]
        torque, _ = attitude_torque(
            att,
            rate,
            zeros(1),
            zeros(1),
            zeros(1),
            ControllerState(chi=chi),
            torch.zeros(1, dtype=torch.float64),
            params=p,
            dt=0.0,
        )
        return torque[0, axis] / inertia

    row = torch.autograd.functional.jacobian(accel, torch.zeros(3, dtype=torch.float64)).numpy()
    a = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], row])
    np.testing.assert_allclose(np.poly(a), closed_loop_polynomial(*gains), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(a)),
        np.sort_complex(np.roots(closed_loop_polynomial(*gains))),
        rtol=1e-8,
    )


def test_simulated_closed_loop_follows_the_polynomial():
    # Step the law on angle_ddot = U / I (semi-implicit Euler, dt = 1e-4 s) from a 0.1 rad error on one
    # axis per env and compare the error with exp(A_c t) x0 of the companion form of the polynomial,
    # x = (chi, e1, e1_dot).
    # Poles for (20, 20, 5): -19.87 +- 1.00j, -0.2525 (slow integral mode).
    p = params(integral_limit_rad_s=10.0)
    inertia = torch.tensor(VEHICLE.inertia_kg_m2, dtype=torch.float64)
    dt, steps = 1e-4, 3000
    att = 0.1 * torch.eye(3, dtype=torch.float64)  # env i: axis i starts 0.1 rad off
    rate = zeros(3)
    state = ControllerState.zeros(3, dtype=torch.float64)
    e1_log, chi_log = [], []  # every 0.01 s
    for k in range(1, steps + 1):
        torque, state = attitude_torque(
            att,
            rate,
            zeros(3),
            zeros(3),
            zeros(3),
            state,
            torch.zeros(3, dtype=torch.float64),
            params=p,
            dt=dt,
        )
        rate = rate + torque / inertia * dt
        att = att + rate * dt
        if k % 100 == 0:
            e1_log.append(-att.diagonal().numpy().copy())
            chi_log.append(state.chi.diagonal().numpy().copy())
    e1_sim, chi_sim = np.array(e1_log), np.array(chi_log)  # (30, 3) rows t = 0.01 .. 0.3 s, columns axes
    for axis, gains in enumerate(((20.0, 20.0, 5.0), (20.0, 20.0, 5.0), (8.0, 8.0, 1.0))):
        c = closed_loop_polynomial(*gains)
        companion = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-c[3], -c[2], -c[1]]])
        x = np.array(
            [
                scipy.linalg.expm(companion * 0.01 * (j + 1)) @ np.array([0.0, -0.1, 0.0])
                for j in range(len(e1_log))
            ]
        )  # (30, 3) exact (chi, e1, e1_dot)
        # Discretization error O(dt |pole|): <= 6.4e-5 rad measured (0.06 % of the initial error).
        np.testing.assert_allclose(e1_sim[:, axis], x[:, 1], atol=1.5e-4, rtol=0, err_msg=f"axis {axis}")
        np.testing.assert_allclose(chi_sim[:, axis], x[:, 0], atol=1e-5, rtol=0, err_msg=f"axis {axis}")


# ---------------------------------------------------------------- control_step


def _random_inputs(n: int, dtype: torch.dtype, seed: int = 0):
    g = torch.Generator().manual_seed(seed)

    def rand(*shape, scale=1.0):
        return (torch.rand(*shape, generator=g, dtype=torch.float64) * 2 - 1).mul(scale).to(dtype)

    euler = rand(n, 3, scale=0.6)
    quat = quat_from_euler(euler[:, 0], euler[:, 1], euler[:, 2])
    return (
        quat,
        rand(n, 3, scale=2.0),
        rand(n, 3, scale=0.8),
        rand(n, 3),
        rand(n, 3, scale=5.0),
        ControllerState(chi=rand(n, 3, scale=0.3)),
        rand(n, scale=2000.0),
    )


def test_hover_step_and_saturation_flag():
    p = params()
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    ref = torch.tensor([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64)  # env 1: 1 rad pitch error
    thrust, state, diag = control_step(
        quat,
        zeros(2),
        ref,
        zeros(2),
        zeros(2),
        ControllerState.zeros(2, dtype=torch.float64),
        torch.zeros(2, dtype=torch.float64),
        params=p,
        dt=1 / 240,
    )
    torch.testing.assert_close(thrust[0], torch.full((4,), 1.5573375, dtype=torch.float64))
    assert diag["saturated"].tolist() == [False, True]
    assert thrust[1].tolist() == [4.0, 0.2, 0.2, 4.0]  # nose-up demand: front at f_max, rear at f_min
    assert diag["torque_cmd"].shape == (2, 3) and diag["collective_n"].shape == (2,)
    assert state.chi[1, 1].item() == pytest.approx(1.0 / 240)


def test_batched_equals_one_by_one():
    p = params()
    quat, ang_vel, ref, ref_rate, ref_acc, state, omega_r = _random_inputs(6, torch.float64)
    thrust, new_state, diag = control_step(
        quat, ang_vel, ref, ref_rate, ref_acc, state, omega_r, params=p, dt=1 / 240
    )
    for i in range(6):
        sl = slice(i, i + 1)
        t_i, s_i, d_i = control_step(
            quat[sl],
            ang_vel[sl],
            ref[sl],
            ref_rate[sl],
            ref_acc[sl],
            ControllerState(chi=state.chi[sl]),
            omega_r[sl],
            params=p,
            dt=1 / 240,
        )
        torch.testing.assert_close(t_i, thrust[sl], atol=1e-12, rtol=0)
        torch.testing.assert_close(s_i.chi, new_state.chi[sl], atol=1e-15, rtol=0)
        torch.testing.assert_close(d_i["torque_cmd"], diag["torque_cmd"][sl], atol=1e-12, rtol=0)


def test_control_step_recovers_euler_angles_and_rates():
    # quaternion of (roll, pitch, yaw) = (0.1, -0.3, 0.5), zero body rates -> attitude diagnostic equals it
    p = params()
    euler = torch.tensor([[0.1, -0.3, 0.5]], dtype=torch.float64)
    quat = quat_from_euler(euler[:, 0], euler[:, 1], euler[:, 2])
    _, _, diag = control_step(
        quat,
        zeros(1),
        euler,
        zeros(1),
        zeros(1),
        ControllerState.zeros(1, dtype=torch.float64),
        torch.zeros(1, dtype=torch.float64),
        params=p,
        dt=1 / 240,
    )
    torch.testing.assert_close(diag["attitude"], euler)
    torch.testing.assert_close(diag["torque_cmd"], zeros(1), atol=1e-12, rtol=0)  # on reference, at rest


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype):
    p = params(dtype=dtype)
    assert p.mixer.dtype == dtype and p.mixer_inv.dtype == dtype and p.gains.dtype == dtype
    inputs = _random_inputs(5, dtype, seed=1)
    thrust, state, diag = control_step(*inputs, params=p, dt=1 / 240)
    assert thrust.dtype == dtype and state.chi.dtype == dtype and diag["torque_cmd"].dtype == dtype
    assert diag["saturated"].dtype == torch.bool and thrust.shape == (5, 4)
    ref_thrust, _, _ = control_step(*_random_inputs(5, torch.float64, seed=1), params=params(), dt=1 / 240)
    torch.testing.assert_close(thrust.double(), ref_thrust, atol=1e-4, rtol=1e-4)
    assert bool(((thrust >= 0.2 - 1e-6) & (thrust <= 4.0 + 1e-6)).all())


def _fly_pitch_reference(p: ControlParams, duration_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude-only rigid body (I dw/dt = tau - w x I w, quaternion kinematics, 4 substeps) under the law."""
    dt, substeps = 1.0 / 240.0, 4
    table = reference_table(
        TrajectoryConfig(duration_s=duration_s), weight_n=WEIGHT, dt_s=dt, dtype=torch.float64
    )
    zero = torch.zeros(table.num_steps, dtype=torch.float64)
    ref = torch.stack((zero, table.pitch, zero), dim=-1)  # (K, 3)
    ref_rate = torch.stack((zero, table.pitch_rate, zero), dim=-1)
    ref_acc = torch.stack((zero, table.pitch_acc, zero), dim=-1)
    quat = torch.tensor([[1.0, 0.0, 0.0, 0.0]], dtype=torch.float64)
    ang_vel = zeros(1)
    state = ControllerState.zeros(1, dtype=torch.float64)
    pitch, saturated = [], []
    for k in range(table.num_steps):
        thrust, state, diag = control_step(
            quat,
            ang_vel,
            ref[k : k + 1],
            ref_rate[k : k + 1],
            ref_acc[k : k + 1],
            state,
            torch.zeros(1, dtype=torch.float64),
            params=p,
            dt=dt,
        )
        torque = (thrust @ p.mixer.T)[:, 1:]  # what the clipped motors give
        for _ in range(substeps):
            net_torque = torque - torch.linalg.cross(ang_vel, p.inertia_kg_m2 * ang_vel, dim=-1)
            ang_vel = ang_vel + net_torque / p.inertia_kg_m2 * (dt / substeps)
            quat = quat_integrate(quat, ang_vel, dt / substeps)
        pitch.append(euler_from_quat(quat)[1].item())
        saturated.append(bool(diag["saturated"].item()))
    target = torch.cat((table.pitch[1:], table.pitch[-1:])).numpy()  # reference one step later
    return np.array(pitch), target, np.array(saturated)


def test_tracks_the_pitch_reference_on_a_rigid_body():
    # Unsaturated motors (limits +-1e4 N): the law tracks the 2.0 s reference (0 -> -40 -> 0 -> +70 -> 0 deg)
    # within 3.5 deg (measured 2.96 deg: the reference acceleration, ~800 rad/s^2 in phase 3, is held for
    # a 240 Hz step), and ends level. Real motors (4 N, 0.2 N min) saturate in the phase-3 swing.
    base = params()
    free = dataclasses.replace(base, thrust_min_n=-1e4, thrust_max_n=1e4)
    pitch, target, saturated = _fly_pitch_reference(free, 2.0)
    assert not saturated.any()
    assert np.abs(pitch - target).max() < math.radians(3.5)
    assert abs(pitch[-1]) < math.radians(0.5)
    times = reference_times(TrajectoryConfig(duration_s=2.0))
    _, _, saturated_real = _fly_pitch_reference(base, 2.0)
    k_b, k_d = math.ceil(times.t_b * 240), math.floor(times.t_d * 240)
    assert saturated_real[k_b:k_d].any() and not saturated_real[: k_b - 30].any()


# ---------------------------------------------------------------- saturation strategy (issue 17)


def _torque_of(f: torch.Tensor) -> torch.Tensor:
    """(U_F, U_roll, U_pitch, U_yaw) of motor thrusts (N, 4), by T."""
    return (mixer_matrix(VEHICLE) @ f.T).T


def test_attitude_priority_equals_clip_inside_the_range():
    # hover with a small pitch torque: no motor leaves [0.2, 4] N, both strategies give T^-1 U
    u_f = torch.tensor([WEIGHT], dtype=torch.float64)
    torque = torch.tensor([[0.01, 0.05, 0.004]], dtype=torch.float64)
    clip = mix(u_f, torque, params=params())
    prio = mix(u_f, torque, params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, clip, atol=1e-12, rtol=0)


def test_attitude_priority_gives_up_collective_not_pitch():
    # U_F = 15 N (3.75 N per motor), U_pitch = 0.29 N m = 4 * 0.145 * 0.5: raw F = (4.25, 3.25, 3.25, 4.25) N.
    u_f = torch.tensor([15.0], dtype=torch.float64)
    torque = torch.tensor([[0.0, 0.29, 0.0]], dtype=torch.float64)
    # clip: (4, 3.25, 3.25, 4): pitch 0.145 (4 + 4 - 3.25 - 3.25) = 0.2175 N m (25 % lost), collective 14.5 N
    clip = mix(u_f, torque, params=params())
    torch.testing.assert_close(clip, torch.tensor([[4.0, 3.25, 3.25, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    # attitude priority: collective per motor moved down to 4 - 0.5 = 3.5: (4, 3, 3, 4), pitch 0.29 N m kept,
    # collective 14 N
    prio = mix(u_f, torque, params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, torch.tensor([[4.0, 3.0, 3.0, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(_torque_of(prio), torch.tensor([[14.0, 0.0, 0.29, 0.0]], dtype=torch.float64),
                               atol=1e-12, rtol=0)


def test_attitude_priority_scales_a_pitch_demand_beyond_the_range():
    # U_pitch = 4 * 0.145 * 2.5 = 1.45 N m: spread 5 N > 4 - 0.2 = 3.8 N -> scaled by 3.8 / 5 = 0.76 to +-1.9 N;
    # collective per motor: the only value in [0.2 + 1.9, 4 - 1.9] = 2.1 N: F = (4, 0.2, 0.2, 4),
    # pitch 0.145 * 7.6 = 1.102 N m = 0.76 * 1.45
    prio = mix(torch.tensor([WEIGHT], dtype=torch.float64), torch.tensor([[0.0, 1.45, 0.0]], dtype=torch.float64),
               params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, torch.tensor([[4.0, 0.2, 0.2, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    assert _torque_of(prio)[0, 2].item() == pytest.approx(0.76 * 1.45, abs=1e-12)
    # at the bottom of the range the collective is raised (airmode): U_F = 0.4 N with +-0.5 N of pitch
    low = mix(torch.tensor([0.4], dtype=torch.float64), torch.tensor([[0.0, 0.29, 0.0]], dtype=torch.float64),
              params=params(mixer="attitude-priority"))
    # per motor 0.1 N raised to 0.2 + 0.5 = 0.7: (1.2, 0.2, 0.2, 1.2)
    torch.testing.assert_close(low, torch.tensor([[1.2, 0.2, 0.2, 1.2]], dtype=torch.float64), atol=1e-12, rtol=0)


def test_attitude_priority_drops_yaw_first():
    # U_F = 15 N, U_pitch = 4 * 0.145 * 0.25 = 0.145 N m, U_yaw = 4 * 0.016 * 0.5 = 0.032 N m:
    # D_rp = (0.25, -0.25, -0.25, 0.25), D_y = (-0.5, 0.5, -0.5, 0.5); collective min(3.75, 4 - 0.25) = 3.75 ->
    # f = (4, 3.5, 3.5, 4); motor 4 is at f_max with D_y > 0: s = 0, yaw given up: F = (4, 3.5, 3.5, 4).
    u_f = torch.tensor([15.0], dtype=torch.float64)
    torque = torch.tensor([[0.0, 0.145, 0.032]], dtype=torch.float64)
    prio = mix(u_f, torque, params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, torch.tensor([[4.0, 3.5, 3.5, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    assert _torque_of(prio)[0, 2].item() == pytest.approx(0.145, abs=1e-12)  # pitch kept
    # clip: raw (3.5, 4.0, 3.0, 4.5) -> (3.5, 4, 3, 4): pitch 0.145 (3.5 - 4 - 3 + 4) = 0.0725, half of it
    clip = mix(u_f, torque, params=params())
    torch.testing.assert_close(clip, torch.tensor([[3.5, 4.0, 3.0, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    # with room, yaw is partly kept: U_F = 12 N (3 per motor): f = (3.25, 2.75, 2.75, 3.25), motor 4 can rise
    # 0.75 N: s = 0.75 / 0.5 clipped to 1 -> the full yaw: (2.75, 3.25, 2.25, 3.75)
    prio = mix(torch.tensor([12.0], dtype=torch.float64), torque, params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, torch.tensor([[2.75, 3.25, 2.25, 3.75]], dtype=torch.float64), atol=1e-12, rtol=0)
    # U_F = 13.6 N (3.4 per motor): f = (3.65, 3.15, 3.15, 3.65), s = (4 - 3.65) / 0.5 = 0.7: yaw 0.7 * 0.032
    prio = mix(torch.tensor([13.6], dtype=torch.float64), torque, params=params(mixer="attitude-priority"))
    torch.testing.assert_close(prio, torch.tensor([[3.3, 3.5, 2.8, 4.0]], dtype=torch.float64), atol=1e-12, rtol=0)
    assert _torque_of(prio)[0, 3].item() == pytest.approx(0.7 * 0.032, abs=1e-12)


def test_attitude_priority_per_env_limits_and_asymmetric_arms():
    # per-env limits (N,) broadcast as in the calibration ensembles
    p = dataclasses.replace(params(mixer="attitude-priority"),
                            thrust_min_n=torch.tensor([0.2, 0.1], dtype=torch.float64),
                            thrust_max_n=torch.tensor([4.0, 2.0], dtype=torch.float64))
    f = mix(torch.tensor([15.0, 15.0], dtype=torch.float64), torch.tensor([[0.0, 0.29, 0.0]] * 2, dtype=torch.float64),
            params=p)
    # env 1: f_max 2 N: collective 2 - 0.5 = 1.5 -> (2, 1, 1, 2)
    torch.testing.assert_close(f, torch.tensor([[4.0, 3.0, 3.0, 4.0], [2.0, 1.0, 1.0, 2.0]], dtype=torch.float64),
                               atol=1e-12, rtol=0)
    with pytest.raises(ConfigError, match="attitude-priority"):
        ControlParams.from_config(VehicleConfig(thrust_max_n=4.0, arm_pitch_rear_m=0.12),
                                  ControlConfig(mixer="attitude-priority"))


def test_gain_scale_scales_roll_and_pitch_bandwidth():
    # k = 0.7: (20, 20, 5) -> (14, 14, 2.45) for roll and pitch (the pitch gains), yaw (8, 8, 1) kept
    p = params(gain_scale=0.7)
    torch.testing.assert_close(p.gains, torch.tensor([[14.0, 14.0, 2.45], [14.0, 14.0, 2.45], [8.0, 8.0, 1.0]],
                                                     dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(params(gain_scale=1.0).gains, params().gains, atol=0, rtol=0)
