"""The two wings on their own (sim/wing_pair.py, issue #20): hand-computed moments, the CoG shift, the two
servos, and the reduction to the symmetric model with equal commands.

Hand-built wing (`pair_params`): a two-point opening grid, both wings' area 0.02 -> 0.06 m^2 (one wing
0.01 -> 0.03), the LEFT membrane's centroid (-0.01, -0.05, 0) folded -> (-0.03, -0.10, 0) m open, CoG shift
s_x = -0.002 m at full opening, m_w / 2m = 0.05; rho = 1.23; no post-stall cap, C_D0 off unless named.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.dynamics import VehicleState, body_wrench, physics_step, servo_step
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn
from flysquirrel.sim.params import DynamicsParams, VehicleParams
from flysquirrel.sim.wing_pair import wing_pair, wing_pair_wrench

D = torch.float64


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=D)


@pytest.fixture
def pair_params(make_params):
    def make(**fields) -> DynamicsParams:
        base = make_params(dtype=D)
        return dataclasses.replace(
            base,
            wing_area_m2=t([0.02, 0.06]),
            wing_centroid_b=t([[-0.01, 0.0, 0.0], [-0.03, 0.0, 0.0]]),
            cog_shift_m=-0.002,
            wings="differential",
            wing_left_centroid_b=t([[-0.01, -0.05, 0.0], [-0.03, -0.10, 0.0]]),
            wing_half_mass_ratio=0.05,
            **fields,
        )

    return make


def _wrench(params, opening, vel_air_b, ang_vel_b=(0.0, 0.0, 0.0)):
    pair = wing_pair(t([opening]), params=params)
    force, moment = wing_pair_wrench(t([vel_air_b]), t([ang_vel_b]), pair, torch.ones(1, 2, dtype=D), params=params)
    return pair, force[0], moment[0]


def test_cog_shift_and_arms_one_wing_open(pair_params):
    # o = (1, 0): dx = -0.002 (1 + 0) / 2 = -0.001; dy = 0.05 (y_L(1) - y_L(0)) = 0.05 (-0.10 + 0.05) = -0.0025
    # (the open left membrane's mass moves outboard: the CoG moves left). Arms r_i = c_i - (dx, dy, 0):
    # r_L = (-0.03 + 0.001, -0.10 + 0.0025, 0) = (-0.029, -0.0975, 0); r_R = (-0.01 + 0.001, 0.05 + 0.0025, 0)
    pair = wing_pair(t([[1.0, 0.0]]), params=pair_params())
    torch.testing.assert_close(pair.cog_b, t([[-0.001, -0.0025, 0.0]]), atol=1e-15, rtol=0)
    torch.testing.assert_close(pair.arm_l_b, t([[-0.029, -0.0975, 0.0]]), atol=1e-15, rtol=0)
    torch.testing.assert_close(pair.arm_r_b, t([[-0.009, 0.0525, 0.0]]), atol=1e-15, rtol=0)
    torch.testing.assert_close(pair.area_l_m2, t([0.03]), atol=1e-15, rtol=0)
    torch.testing.assert_close(pair.area_r_m2, t([0.01]), atol=1e-15, rtol=0)
    # equal openings: no lateral shift at all (exactly), and the symmetric model's dx = s_x o
    pair = wing_pair(t([[0.3, 0.3]]), params=pair_params())
    assert pair.cog_b[0, 1].item() == 0.0
    assert pair.cog_b[0, 0].item() == -0.002 * 0.3


def test_roll_and_pitch_moments_one_wing_open_at_5_m_s(pair_params):
    # v_air_b = (4, 0, 3): |v| = 5 m/s, sin(alpha) = 3/5 (air from below, nose-up). No rotation.
    # Flat plate, one normal force per wing (aero.py): F_i = -rho A_i |v| (v . n) n, n = -e_z, v . n = -3:
    #   F_i = -1.23 A_i 5 (-3) (-e_z) = -18.45 A_i e_z;  F_L = -18.45 * 0.03 = -0.5535 N e_z, F_R = -0.1845 N e_z
    # M = sum r_i x F_i, with F = (0, 0, F_z): r x F = (y F_z, -x F_z, 0)
    #   M_x = (-0.0975)(-0.5535) + (0.0525)(-0.1845) = 0.05396625 - 0.00968625 = 0.04428 N m (right side down:
    #         the open left wing lifts the left side)
    #   M_y = -(-0.029)(-0.5535) - (-0.009)(-0.1845) = -0.0160515 - 0.0016605 = -0.017712 N m (nose down)
    #   M_z = 0: the plate's force is normal to it, no yaw moment without parasitic drag
    _, force, moment = _wrench(pair_params(), [1.0, 0.0], [4.0, 0.0, 3.0])
    torch.testing.assert_close(force, t([0.0, 0.0, -0.738]), atol=1e-12, rtol=0)
    torch.testing.assert_close(moment, t([0.04428, -0.017712, 0.0]), atol=1e-12, rtol=0)


def test_yaw_moment_one_wing_open_from_parasitic_drag_at_5_m_s(pair_params):
    # v_air_b = (5, 0, 0): alpha = 0, no plate force; parasitic drag F_i = -1/2 rho C_D0 A_i |v| v with
    # C_D0 = 0.02: -0.5 * 1.23 * 0.02 * 25 A_i e_x = -0.3075 A_i e_x: F_L = -0.009225 e_x, F_R = -0.003075 e_x
    # r x F with F = (F_x, 0, 0): (0, z F_x, -y F_x) = (0, 0, -y F_x):
    #   M_z = -(-0.0975)(-0.009225) - (0.0525)(-0.003075) = -0.0008994375 + 0.0001614375 = -0.000738 N m
    #   (nose left: the open left wing drags more)
    _, force, moment = _wrench(pair_params(wing_cd0_per_area=0.02), [1.0, 0.0], [5.0, 0.0, 0.0])
    torch.testing.assert_close(force, t([-0.0123, 0.0, 0.0]), atol=1e-12, rtol=0)
    torch.testing.assert_close(moment, t([0.0, 0.0, -0.000738]), atol=1e-12, rtol=0)
    # mirrored: right open, left folded -> the opposite yaw moment (dy = +0.0025)
    _, _, moment = _wrench(pair_params(wing_cd0_per_area=0.02), [0.0, 1.0], [5.0, 0.0, 0.0])
    torch.testing.assert_close(moment, t([0.0, 0.0, 0.000738]), atol=1e-12, rtol=0)


def test_rolling_drone_wings_see_different_vertical_speeds(pair_params):
    # both open (r_L = (-0.028, -0.1, 0), r_R = (-0.028, 0.1, 0): dx = -0.002, dy = 0), v_air_b = (5, 0, 0),
    # roll rate p = 2 rad/s: w x r = (0, -p z, p y) = (0, 0, 2y): v_L = (5, 0, -0.2), v_R = (5, 0, 0.2)
    # |v| = sqrt(25.04) = 5.0039984; F_L = -rho A |v| (v . n) n with v . n = +0.2:
    #   F_L,z = +1.23 * 0.03 * 5.0039984 * 0.2 = +0.0369295082 N (down on the rising wing), F_R,z = -0.0369295082
    #   M_x = y_L F_L,z + y_R F_R,z = -0.1 * 0.0369295082 * 2 = -0.00738590164 N m: roll damping, which the
    #   symmetric model (one plate on the symmetry plane) does not have; no net force, no pitch moment
    _, force, moment = _wrench(pair_params(), [1.0, 1.0], [5.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    fz = 1.23 * 0.03 * math.sqrt(25.04) * 0.2
    torch.testing.assert_close(fz, 0.0369295082, atol=1e-10, rtol=0)
    torch.testing.assert_close(force, t([0.0, 0.0, 0.0]), atol=1e-15, rtol=0)
    torch.testing.assert_close(moment, t([-0.00738590164, 0.0, 0.0]), atol=1e-11, rtol=0)


def test_yawing_drone_wings_see_different_airspeeds(pair_params):
    # both open, v_air_b = (5, 0, 0), yaw rate r = 2 rad/s, C_D0 = 0.02 (alpha = 0: drag only).
    # w x r_i = (-r y_i, r x_i, 0): v_L = (5 + 0.2, -0.056, 0), v_R = (5 - 0.2, -0.056, 0)
    # F_i = -k |v_i| v_i, k = 1/2 rho C_D0 A = 0.5 * 1.23 * 0.02 * 0.03 = 0.000369
    #   |v_L| = sqrt(27.043136) = 5.2003015: F_L = (-0.0099783386, 0.0001074590, 0)
    #   |v_R| = sqrt(23.043136) = 4.8003267: F_R = (-0.0085023386, 0.0000991940, 0)
    # M_z = sum x F_y - y F_x = (-0.028)(0.000107459) - (-0.1)(-0.0099783386)     = -0.0010008427
    #                         + (-0.028)(0.000099194) - (0.1)(-0.0085023386)      = +0.0008474564
    #     = -0.0001533863 N m: the faster (left) wing drags more, against the yaw rate (yaw damping)
    _, _, moment = _wrench(pair_params(wing_cd0_per_area=0.02), [1.0, 1.0], [5.0, 0.0, 0.0], [0.0, 0.0, 2.0])
    torch.testing.assert_close(moment[2], t(-0.0001533863), atol=1e-10, rtol=0)


def test_body_wrench_motor_arms_from_the_shifted_cog(pair_params):
    # at rest (no airspeed: no wing force, no body drag), four motors at 1 N, o = (1, 0): dx = -0.001,
    # dy = -0.0025 (test above). Thrust along -z_b at (x_i - dx, y_i - dy): tau_x = -sum T_i (y_i - dy) =
    # 4 * 1 * dy = -0.01 N m (the CoG moved left: the thrust rolls the drone left); tau_y = sum T_i (x_i - dx)
    # = 4 * 0.001 = 0.004 N m (arms +-0.145 cancel); tau_z = 0 (rotor drag torques cancel)
    p = pair_params()
    force, torque = body_wrench(torch.zeros(1, 3, dtype=D), t([[1.0, 0.0, 0.0, 0.0]]), torch.zeros(1, 3, dtype=D),
                                torch.ones(1, 4, dtype=D), t([[1.0, 0.0]]), torch.ones(1, 2, dtype=D),
                                torch.zeros(1, 3, dtype=D), params=p)
    torch.testing.assert_close(force, t([[0.0, 0.0, -4.0]]), atol=1e-12, rtol=0)
    torch.testing.assert_close(torque, t([[-0.01, 0.004, 0.0]]), atol=1e-12, rtol=0)


def test_two_servos_each_with_its_own_delay_and_rate_limit():
    # K = 2 steps of delay (queue of (left, right) pairs, (N, 2K)), rate 6.6667 /s, dt = 1/240 s:
    # left commanded 1 from step 1 on moves to (j - 2)/36 at step j >= 3; right commanded 0 stays folded;
    # then right commanded 1 from step 11 on follows 10 steps later: (j - 12)/36
    rate, dt = 600.0 / 90.0, 1.0 / 240.0
    opening, queue = torch.zeros(1, 2, dtype=D), torch.zeros(1, 4, dtype=D)
    history = []
    for j in range(1, 41):
        cmd = t([[1.0, 1.0 if j >= 11 else 0.0]])
        opening, queue = servo_step(opening, queue, cmd, rate_per_s=t([rate]), dt_s=dt)
        history.append(opening[0].tolist())
    left = [min(1.0, max(0, j - 2) / 36.0) for j in range(1, 41)]
    right = [min(1.0, max(0, j - 12) / 36.0) for j in range(1, 41)]
    np.testing.assert_allclose(np.array(history), np.stack((left, right), -1), atol=1e-12, rtol=0)


def test_command_shape_must_fit_the_layout(pair_params):
    p = pair_params()
    s = VehicleState.hover(2, p, dtype=D)
    assert s.wing_opening.shape == (2, 2) and s.wing_cmd_queue.shape == (2, 2 * p.servo_delay_steps)
    with pytest.raises(ValueError, match="differential"):
        physics_step(s, torch.ones(2, 4, dtype=D), torch.ones(2, dtype=D), torch.ones(2, 2, dtype=D),
                     torch.zeros(2, 3, dtype=D), params=p)


def test_differential_needs_the_left_centroid_table(make_params):
    with pytest.raises(ConfigError, match="wing_left_centroid_b"):
        dataclasses.replace(make_params(dtype=D), wings="differential")
    with pytest.raises(ConfigError, match="wings must be one of"):
        dataclasses.replace(make_params(dtype=D), wings="left-only")


def _fly(cfg: FlightConfig, wings: str, dtype, *, per_env_vehicle: bool):
    """The paper's 2.0 s reference, 3 envs: wings opened at different steps (folded, then open) and held."""
    cfg = dataclasses.replace(cfg, servo=dataclasses.replace(cfg.servo, wings=wings))
    model = FlightModel.build(cfg, [2.0], dtype=dtype)
    n = 3
    fs = FlightState.initial(model, torch.zeros(n, dtype=torch.long))
    step = build_step_fn(model)
    vehicle = (VehicleParams.scaled(model.dyn, torch.tensor([1.0, 1.1, 0.9], dtype=dtype),
                                    torch.tensor([1.0, 0.5, 2.0], dtype=dtype)),) if per_env_vehicle else ()
    coef = torch.tensor([[1.0, 1.0], [0.6, 1.4], [1.3, 0.7]], dtype=dtype)
    wind = torch.zeros(n, 3, dtype=dtype)
    open_at = torch.tensor([60, 120, 200])
    for k in range(int(model.num_steps[0])):
        cmd = (k >= open_at).to(dtype) * torch.tensor([1.0, 0.7, 0.4], dtype=dtype)
        if wings == "differential":
            cmd = torch.stack((cmd, cmd), dim=-1)
        fs, _, _ = step(fs, cmd, coef, wind, *vehicle)
    return fs.vehicle


@pytest.mark.parametrize(("dtype", "atol"), [(torch.float64, 1e-12), (torch.float32, 1e-5)])
def test_equal_commands_give_the_symmetric_model(dtype, atol):
    # the whole 2.0 s paper flight (2.5 s with the rest, 600 steps), per-env mass, servo rate, k_L, k_D:
    # the two-wing model with (a, a) against the symmetric one with a. Not bit for bit (two half-plate forces
    # summed, the thrust roll moment summed in another order), so to a stated tolerance on states of order 1-10:
    # 1e-12 in float64 (observed 1.8e-15 in position), 1e-5 in float32 (observed 1.4e-6 in position; the
    # symmetric flight itself moves 5.7e-6 between float32 and float64). The paper's flight has no roll or yaw
    # rate, so the wings see the same air (with one, the two-wing model adds the roll damping, test above)
    sym = _fly(FlightConfig(), "symmetric", dtype, per_env_vehicle=True)
    two = _fly(FlightConfig(), "differential", dtype, per_env_vehicle=True)
    for name in ("pos_w", "vel_w", "quat_wb", "ang_vel_b", "thrust_n"):
        torch.testing.assert_close(getattr(two, name), getattr(sym, name), atol=atol, rtol=0, msg=name)
    torch.testing.assert_close(two.wing_opening, torch.stack((sym.wing_opening,) * 2, -1), atol=0, rtol=0)
    assert float(sym.vel_w[:, 0].abs().max()) > 1.0  # it flew


@pytest.mark.slow
def test_compiled_two_wing_step_equals_eager():
    # float32, 8 envs, per-env servo rates (the (N, 1) servo columns), the wings commanded apart: the compiled
    # step (one graph) and the eager one differ by float rounding only (measured 6e-7 over 300 steps)
    flight = FlightConfig()
    flight = dataclasses.replace(flight, servo=dataclasses.replace(flight.servo, wings="differential"))
    model = FlightModel.build(flight, [2.0])
    n = 8
    fs0 = FlightState.initial(model, torch.zeros(n, dtype=torch.long))
    vehicle = VehicleParams.scaled(model.dyn, torch.ones(n), torch.linspace(0.5, 2.0, n))
    coef, wind = torch.ones(n, 2), torch.zeros(n, 3)
    ends = []
    for compile in (False, True):
        step, fs = build_step_fn(model, compile=compile), fs0
        for k in range(300):
            cmd = torch.tensor([1.0 if k > 50 else 0.0, 0.3 if k > 80 else 0.0]).expand(n, 2)
            fs, _, _ = step(fs, cmd, coef, wind, vehicle)
        ends.append(fs.vehicle)
    for name in ("pos_w", "vel_w", "quat_wb", "ang_vel_b", "wing_opening", "wing_cmd_queue"):
        torch.testing.assert_close(getattr(ends[1], name), getattr(ends[0], name), atol=1e-5, rtol=0, msg=name)
    assert float(ends[0].ang_vel_b[:, 0].abs().max()) > 1e-3  # the asymmetric wings did roll it
