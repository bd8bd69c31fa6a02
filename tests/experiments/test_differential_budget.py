"""The yaw-moment budget of issue #20 (experiments/differential_budget.py)."""

from __future__ import annotations

import math

import pytest

from flysquirrel.config import FlightConfig, VehicleConfig
from flysquirrel.experiments.differential_budget import budget_rows, rotor_yaw_torque_nm, wing_moments


def test_rotor_yaw_torque_hand_values():
    # F_max 4 N, F_min 0.2 N, c_t 0.016 m. Hover U_F = 6.0 N: 1.5 N each, room min(2.5, 1.3) = 1.3 N:
    # 4 * 0.016 * 1.3 = 0.0832 N m. U_F = 12 N: room min(1.0, 2.8) = 1.0: 0.064 N m. U_F >= 16 N (saturated): 0.
    flight = FlightConfig(vehicle=VehicleConfig(thrust_max_n=4.0, thrust_min_ratio=0.05))
    assert rotor_yaw_torque_nm(flight, collective_n=6.0) == pytest.approx(0.0832, abs=1e-12)
    assert rotor_yaw_torque_nm(flight, collective_n=12.0) == pytest.approx(0.064, abs=1e-12)
    assert rotor_yaw_torque_nm(flight, collective_n=18.2) == 0.0


def test_wing_moments_left_open_turn_left_and_mirror_in_pitch():
    flight = FlightConfig()
    level = wing_moments(flight, speed_m_s=5.0, pitch_deg=0.0)
    assert level["roll_nm"] == pytest.approx(0.0, abs=1e-12)  # alpha = 0: no plate force
    assert level["yaw_nm"] < 0  # the open left wing's parasitic drag: nose left
    up, down = (wing_moments(flight, speed_m_s=5.0, pitch_deg=p) for p in (40.0, -40.0))
    assert up["roll_nm"] > 0 and down["roll_nm"] == pytest.approx(-up["roll_nm"], rel=1e-9)
    assert up["cog_dy_m"] < 0  # the open left membrane moves the CoG left
    # the force grows with the dynamic pressure: 7.5 m/s gives (7.5 / 5)^2 = 2.25 times the 5 m/s roll moment
    fast = wing_moments(flight, speed_m_s=7.5, pitch_deg=40.0)
    assert fast["roll_nm"] == pytest.approx(2.25 * up["roll_nm"], rel=1e-9)


def test_braking_at_70_deg_saturates_the_rotors_and_the_wings_turn_the_heading():
    rows = {r["pitch_deg"]: r for r in budget_rows(FlightConfig(), speed_m_s=5.0)}
    brake = rows[70.0]
    assert brake["collective_n"] == pytest.approx(FlightConfig().vehicle.weight_n / math.cos(math.radians(70)))
    assert brake["rotor_yaw_nm"] == 0.0
    # heading moment = -sin(70) M_x + cos(70) M_z: the body roll moment is mostly a heading moment up there
    expected = -math.sin(math.radians(70)) * brake["roll_nm"] + math.cos(math.radians(70)) * brake["yaw_nm"]
    assert brake["heading_nm"] == pytest.approx(expected, rel=1e-12)
    assert brake["heading_nm"] < -0.01
