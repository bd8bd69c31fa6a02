"""The consistent rotor (prop data), Glauert's combined inflow and the bounded descent with its vortex-ring
dip (sim/rotor.py items 3-4, issue 17): hand values, limits, continuity, and the config's derivation."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from flysquirrel.config import FlightConfig
from flysquirrel.config.flight import (
    loaded_rotor_speed_rad_s,
    plausible_drone,
    prop_thrust_n,
    prop_torque_per_thrust_m,
)
from flysquirrel.errors import ConfigError
from flysquirrel.sim.dynamics import body_wrench
from flysquirrel.sim.rotor import (
    bounded_descent_thrust_ratio,
    glauert_thrust_ratio,
    inflow_thrust_ratio,
    vrs_shape,
)

D = torch.float64


def t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=D)


# ------------------------------------------------------------------ prop data -> f_max, Omega_max, ct


def test_prop_rotor_hand_values():
    # 3000 KV x 14.8 V x 0.77 = 34188 rpm = 34188 * 2 pi / 60 = 3580.1590 rad/s
    omega = loaded_rotor_speed_rad_s(kv_rpm_per_v=3000.0, voltage_v=14.8, loaded_speed_ratio=0.77)
    assert omega == pytest.approx(3580.158988, abs=1e-6)
    # n = 34188 / 60 = 569.8 rev/s, D = 0.1016 m: T = 0.11 * 1.23 * 569.8^2 * 0.1016^4
    #   = 0.11 * 1.23 * 324672.04 * 1.0655524e-4 = 4.6807723 N
    thrust = prop_thrust_n(thrust_coef=0.11, rotor_radius_m=0.0508, rotor_speed_rad_s=omega, air_density_kg_m3=1.23)
    assert thrust == pytest.approx(4.6807723, abs=1e-6)
    # ct = C_Q D / C_T = 0.0095 * 0.1016 / 0.11 = 0.0087745 m
    assert prop_torque_per_thrust_m(thrust_coef=0.11, torque_coef=0.0095, rotor_radius_m=0.0508) == pytest.approx(
        0.00877454545, abs=1e-10)
    # the model's old triple (2.643 N at 3600 rad/s, R = 50.8 mm) implies C_T = 2.643 / (1.23 * 572.96^2 * 1.0656e-4)
    # = 0.0614, the number: below the 0.09-0.15 of 4 in props
    n = 3600.0 / (2 * torch.pi)
    assert 2.643 / (1.23 * n * n * 0.1016**4) == pytest.approx(0.0614, abs=5e-4)


def test_config_derives_the_rotor_triple_only_with_the_prop_model():
    default = FlightConfig()
    assert (default.vehicle.thrust_max_n, default.vehicle.rotor_speed_max_rad_s,
            default.vehicle.torque_per_thrust_m) == (2.643, 3600.0, 0.016)  # 'given': as set
    flight = plausible_drone()
    v = flight.vehicle
    assert v.rotor_model == "prop" and flight.control.mixer == "attitude-priority"
    assert v.thrust_max_n == pytest.approx(4.6807723, abs=1e-6)  # as in the hand value above
    assert v.rotor_speed_max_rad_s == pytest.approx(3580.158988, abs=1e-6)
    assert v.torque_per_thrust_m == pytest.approx(0.00877454545, abs=1e-10)
    # a changed coefficient is derived again (the given triple is replaced): C_T 0.12 -> 4.6807723 * 12 / 11
    lifted = dataclasses.replace(flight, vehicle=dataclasses.replace(v, prop_thrust_coef=0.12))
    assert lifted.vehicle.thrust_max_n == pytest.approx(4.6807723 * 12 / 11, abs=1e-6)
    # T/W of the plausible drone: 4 * 4.68 / (0.635 * 9.81) = 3.0 (>= 2.6, the bar)
    assert 4 * v.thrust_max_n / v.weight_n == pytest.approx(3.0056, abs=1e-3)
    with pytest.raises(ConfigError, match="rotor_model"):
        dataclasses.replace(v, rotor_model="datasheet")
    with pytest.raises(ConfigError, match="vrs_depth"):
        dataclasses.replace(v, vrs_depth=1.2)


# ------------------------------------------------------------------ Glauert's combined inflow


def test_glauert_hand_value_and_axial_limit():
    # sigma' = 2, x = 0, y = 1: mu sqrt(1 + mu^2) = kappa = 2 - mu -> mu = 0.8619826
    # (0.8619826 * sqrt(1.7430139) = 0.8619826 * 1.3202325 = 1.1380174 = 2 - 0.8619826), kappa = 1.1380174
    kappa = glauert_thrust_ratio(t([0.0]), t([1.0]), sigma_ratio=2.0)
    torch.testing.assert_close(kappa, t([1.1380174317]), atol=1e-9, rtol=0)
    # y = 0 is the axial model exactly (to rounding) over climb and descent
    x = torch.linspace(-3.0, 2.5, 56, dtype=D)
    torch.testing.assert_close(glauert_thrust_ratio(x, torch.zeros_like(x), sigma_ratio=1.9),
                               inflow_thrust_ratio(x, sigma_ratio=1.9), atol=1e-12, rtol=0)
    # edgewise flow only raises the thrust (translational lift), and more of it raises it more
    y = torch.linspace(0.0, 2.0, 21, dtype=D)
    k = glauert_thrust_ratio(torch.zeros_like(y), y, sigma_ratio=2.0)
    assert bool((k.diff() > 0).all())


def test_glauert_solves_its_equation():
    x, y = torch.meshgrid(torch.linspace(-2.0, 2.0, 41, dtype=D), torch.linspace(0.0, 2.0, 21, dtype=D), indexing="ij")
    kappa = glauert_thrust_ratio(x, y, sigma_ratio=2.0)
    mu = 1.0 - (kappa - 1.0)  # kappa = 1 + (sigma'/2)(1 - mu), sigma'/2 = 1
    residual = (mu - x) * torch.sqrt(y * y + mu * mu) - kappa
    ok = kappa > 0
    assert float(residual[ok].abs().max()) < 1e-12


# ------------------------------------------------------------------ the bounded descent and the vortex-ring dip


def test_vrs_shape_hand_values():
    # s(x) = (k1 x + k2 x^2 + k3 x^3 + k4 x^4) / 1.088729, k = (-1.125, -1.372, -1.718, -0.655):
    # x = -1: (1.125 - 1.372 + 1.718 - 0.655) / 1.088729 = 0.816 / 1.088729 = 0.7494978
    # x = -2: (2.25 - 5.488 + 13.744 - 10.48) / 1.088729 = 0.026 / 1.088729 = 0.0238811; below -2 and in climb 0
    s = vrs_shape(t([0.0, -1.0, -1.448862, -2.0, -2.5, 0.5]))
    torch.testing.assert_close(s, t([0.0, 0.7494978, 1.0, 0.0238811, 0.0, 0.0]), atol=1e-6, rtol=0)


def test_bounded_descent_hand_values_and_bounds():
    # sigma' = 2, d = 0.2: x = -1, y = 0: kappa = kappa(0) (1 - 0.2 * 0.7494978) = 1 * 0.8501004
    # x = -1, y = 0.5: kappa_G(0, 0.5) = 1.0396962, fade 1 - 0.25 = 0.75: 1.0396962 (1 - 0.2 * 0.7494978 * 0.75)
    #   = 1.0396962 * 0.8875753 = 0.9228083
    # x = 0.5 (climb): no dip, the climb branch 0.8138593 (test_aero's hand value)
    # x = -0.5, y = 1.5: the ring is blown away (fade 0): kappa_G(0, 1.5)
    kappa = bounded_descent_thrust_ratio(t([-1.0, -1.0, 0.5, -0.5]), t([0.0, 0.5, 0.0, 1.5]), sigma_ratio=2.0,
                                         vrs_depth=0.2, edgewise_inflow=True)
    k_15 = glauert_thrust_ratio(t([0.0]), t([1.5]), sigma_ratio=2.0).item()
    torch.testing.assert_close(kappa, t([0.8501004, 0.9228083, 0.8138593, k_15]), atol=1e-6, rtol=0)
    # never more than at x = 0 in descent (the momentum branch gives up to 1 + sigma'/2 there), continuous at 0
    x = torch.linspace(-4.0, 0.0, 81, dtype=D)
    for y_val in (0.0, 0.3, 1.2):
        y = torch.full_like(x, y_val)
        k = bounded_descent_thrust_ratio(x, y, sigma_ratio=2.0, vrs_depth=0.3, edgewise_inflow=True)
        k0 = glauert_thrust_ratio(t([0.0]), t([y_val]), sigma_ratio=2.0)
        assert bool((k <= k0 + 1e-15).all())
        assert float(k[-1]) == pytest.approx(float(k0), abs=1e-15)
    # depth 0: the cap alone; the axial variant equals the axial climb branch at max(x, 0)
    k = bounded_descent_thrust_ratio(x, torch.zeros_like(x), sigma_ratio=2.0, vrs_depth=0.0, edgewise_inflow=False)
    torch.testing.assert_close(k, torch.ones_like(x), atol=1e-15, rtol=0)


def _wrench(p, *, thrust, vel_w):
    n = 1
    return body_wrench(t(vel_w), t([[1.0, 0.0, 0.0, 0.0]]), torch.zeros(n, 3, dtype=D), t(thrust).reshape(1, 4),
                       torch.zeros(n, dtype=D), torch.ones(n, 2, dtype=D), torch.zeros(n, 3, dtype=D), params=p)


def test_bounded_descent_in_the_vehicle_hand_value(make_params):
    # test_aero's case, descending at 2 m/s through the disk (v_z = +2 FRD), f = 1.5 N per rotor: v_h = 8.6724025 m/s,
    # x = -0.2306166; s(x) = (0.2594437 - 0.0729685 + 0.0210715 - 0.0018527) / 1.088729 = 0.1889304;
    # kappa = 1 * (1 - 0.2 * 0.1889304) = 0.9622139: thrust 4 * 1.5 * 0.9622139 = 5.7732836 N (momentum: > 6 N)
    p = make_params(rotor_sigma_a=0.6, body_drag_cda_m2=0.0, rotor_descent_model="bounded", vrs_depth=0.2)
    force, _ = _wrench(p, thrust=[1.5] * 4, vel_w=[[0.0, 0.0, 2.0]])
    torch.testing.assert_close(force, t([[0.0, 0.0, -5.7732836]]), atol=1e-6, rtol=0)
    # climbing at 2 m/s: the same as the momentum model (5.5247243 N, test_aero)
    force, _ = _wrench(p, thrust=[1.5] * 4, vel_w=[[0.0, 0.0, -2.0]])
    torch.testing.assert_close(force, t([[0.0, 0.0, -5.5247243350]]), atol=1e-9, rtol=0)
    # Glauert: 5 m/s forward in level flight (y = 5 / 8.6724025 = 0.5765449) gives more than 6 N
    p = make_params(rotor_sigma_a=0.6, body_drag_cda_m2=0.0, rotor_inflow_model="glauert")
    force, _ = _wrench(p, thrust=[1.5] * 4, vel_w=[[5.0, 0.0, 0.0]])
    k = glauert_thrust_ratio(t([0.0]), t([5.0 / 8.6724025]), sigma_ratio=1.9370181).item()
    assert k > 1.0
    assert -force[0, 2].item() == pytest.approx(6.0 * k, abs=1e-6)
    with pytest.raises(ConfigError, match="rotor_descent_model"):
        make_params(rotor_descent_model="vrs")
