"""The yaw-moment budget of issue #20: what the rotors can give in yaw against what the two wings can give.

    python -m flysquirrel.experiments.differential_budget [--speed 5.0]

Rotors (SPEC §5 mixer, `VehicleConfig`): rotor i's drag torque is -s_i c_t T_i about z_b, so with the collective
U_F shared equally the most yaw torque without touching U_F, roll or pitch is
    tau_z,max = 4 c_t min(F_max - U_F / 4, U_F / 4 - F_min)      (two CW rotors up by D, two CCW down by D),
zero once U_F >= 4 F_max: the saturation of the paper's braking (70 deg needs m g / cos 70 = 18.2 N > 4 F_max).
Wings (sim/wing_pair.py, the calibrated default aerodynamics: area factor, post-stall cap, C_D0): one wing open
(o = 1), the other folded, in level flight at `speed` with the body pitched by theta (air along -x_w, so
v_air_b = |v| (cos theta, 0, sin theta)), no rotation. The flat plate's force is normal to it: the wings make a
body ROLL moment M_x (and the folded-open pitch change), body yaw M_z only from the parasitic drag. What turns the
heading is the moment about the world vertical, M_head = R M_b . e_z = -sin(theta) M_x + cos(theta) M_z
(pitched up, the body x axis points up): at 70 deg the wings' roll moment is a heading moment, and the rotors'
body-yaw torque counts only with cos(theta). The lateral CoG shift adds a roll moment m g dy at hover thrust.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import torch

from flysquirrel.config import FlightConfig
from flysquirrel.sim.params import DynamicsParams
from flysquirrel.sim.wing_pair import wing_pair, wing_pair_wrench

PITCHES_DEG = (-40.0, 0.0, 40.0, 70.0)
"""Body pitch angles of the table: the paper's acceleration (-40), level, and its deceleration (40, 70 deg)."""


def rotor_yaw_torque_nm(flight: FlightConfig, *, collective_n: float) -> float:
    """tau_z,max = 4 c_t min(F_max - U_F/4, U_F/4 - F_min), clipped at 0 (module docstring), N m."""
    v = flight.vehicle
    per_motor = collective_n / 4.0
    room = min(v.thrust_max_n - per_motor, per_motor - v.thrust_min_n)
    return 4.0 * v.torque_per_thrust_m * max(room, 0.0)


def wing_moments(flight: FlightConfig, *, speed_m_s: float, pitch_deg: float) -> dict[str, float]:
    """Body moments (N m) of the left wing open and the right folded, heading moment, CoG shift (module doc)."""
    servo = dataclasses.replace(flight.servo, wings="differential")
    params = DynamicsParams.from_config(dataclasses.replace(flight, servo=servo), dtype=torch.float64)
    theta = math.radians(pitch_deg)
    vel_air_b = torch.tensor([[speed_m_s * math.cos(theta), 0.0, speed_m_s * math.sin(theta)]], dtype=torch.float64)
    pair = wing_pair(torch.tensor([[1.0, 0.0]], dtype=torch.float64), params=params)
    force_b, moment_b = wing_pair_wrench(vel_air_b, torch.zeros_like(vel_air_b), pair,
                                         torch.ones(1, 2, dtype=torch.float64), params=params)
    m_x, m_y, m_z = (float(c) for c in moment_b[0])
    dy = float(pair.cog_b[0, 1])
    return {
        "speed_m_s": speed_m_s,
        "pitch_deg": pitch_deg,
        "roll_nm": m_x,
        "pitch_nm": m_y,
        "yaw_nm": m_z,
        "heading_nm": -math.sin(theta) * m_x + math.cos(theta) * m_z,
        "force_n": float(force_b[0].norm()),
        "cog_dy_m": dy,
        "cog_roll_hover_nm": flight.vehicle.weight_n * dy,  # thrust m g along -z_b at -dy: tau_x = m g dy
    }


def budget_rows(flight: FlightConfig, *, speed_m_s: float) -> list[dict[str, float]]:
    """One row per pitch: the wings' moments and the rotors' yaw torque at the collective m g / cos(theta)."""
    rows = []
    for pitch in PITCHES_DEG:
        row = wing_moments(flight, speed_m_s=speed_m_s, pitch_deg=pitch)
        collective = flight.vehicle.weight_n / math.cos(math.radians(pitch))  # U_F of the backstepping law
        row["collective_n"] = collective
        row["rotor_yaw_nm"] = rotor_yaw_torque_nm(flight, collective_n=collective)
        row["rotor_heading_nm"] = row["rotor_yaw_nm"] * math.cos(math.radians(pitch))
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=5.0, help="airspeed, m/s")
    args = parser.parse_args(argv)
    flight = FlightConfig()
    v = flight.vehicle
    print(f"rotors: c_t = {v.torque_per_thrust_m} m, F_max = {v.thrust_max_n} N, F_min = {v.thrust_min_n:.4f} N;"
          f" tau_z all free = {2 * v.torque_per_thrust_m * (v.thrust_max_n - v.thrust_min_n):.4f} N m,"
          f" at hover = {rotor_yaw_torque_nm(flight, collective_n=v.weight_n):.4f} N m")
    print(f"wings at {args.speed:g} m/s, left open, right folded (N m; heading = about the world vertical):")
    print("| pitch deg | wing roll | wing pitch | wing yaw | wing heading | CoG dy mm | CoG roll at m g | "
          "U_F N | rotor yaw max | rotor heading max |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in budget_rows(flight, speed_m_s=args.speed):
        print(f"| {r['pitch_deg']:+.0f} | {r['roll_nm']:+.4f} | {r['pitch_nm']:+.4f} | {r['yaw_nm']:+.5f} | "
              f"{r['heading_nm']:+.4f} | {1e3 * r['cog_dy_m']:+.2f} | {r['cog_roll_hover_nm']:+.4f} | "
              f"{r['collective_n']:.2f} | {r['rotor_yaw_nm']:.4f} | {r['rotor_heading_nm']:.4f} |")


if __name__ == "__main__":
    main()
