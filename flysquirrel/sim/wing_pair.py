"""The left and right wings on their own (issue #20): two openings, two membranes, two flat plates.

The symmetric model (`dynamics.body_wrench` with one opening) puts both membranes' force at their common
centroid on the symmetry plane. Here each membrane has its own opening, area, centroid and local airspeed;
with equal openings and no roll or yaw rate this reduces to the symmetric model (tests/sim/test_wing_pair.py).

Per wing i in (L, R), openings o_i in [0, 1] (each servo its own delay line and rate limit, `actuators.py`):

- area and centroid (`sim.wing.membrane_table`; the right wing is the left's mirror in y at its own opening):
      A_i = A_pair(o_i) / 2,   c_L = (x(o_L), y(o_L), z),   c_R = (x(o_R), -y(o_R), z)
  with x, y, z the LEFT membrane's centroid (y < 0), relative to the folded CoG, body FRD.
- CoG shift, relative to the folded CoG; each membrane carries m_w / 2:
      dx = s_x (o_L + o_R) / 2,   s_x = -(m_w / m) 27.6 mm          (the paper's rearward shift, linear as in
                                                                     the symmetric model: o_L = o_R gives it exactly)
      dy = (m_w / 2m) [(y_L(o_L) - y_L(0)) + (y_R(o_R) - y_R(0))] = (m_w / 2m) (y(o_L) - y(o_R))
  (the membrane's mass centroid taken as its area centroid: a uniformly stretched sheet; y_R(0) = -y_L(0)).
  The motor arms and the wings' arms are taken from the shifted CoG: r_i = c_i - (dx, dy, 0).
- local air velocity of each membrane, body rotation included (a yawing or rolling drone's wings see
  different speeds):   v_i = v_air_b + w_b x r_i
- force (`aero.flat_plate_force`, SPEC §4: post-stall cap, parasitic drag, k_L, k_D as the symmetric model):
      F_i = F_plate(v_i, A_i),   F = F_L + F_R,   M = r_L x F_L + r_R x F_R.
  The flat plate's force is along the plate normal z_b (plus the parasitic drag along -v_i), so one wing open
  and one folded makes mostly a ROLL moment (dy of the normal forces) and a pitch moment; the body-yaw moment
  comes only from the parasitic drag and the CoG shift (docs/differential.md has the budget).
Ignored, as in the symmetric model: the membranes' inertia change and momentum, the rotor wash on them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.sim.aero import flat_plate_force
from flysquirrel.sim.rotation import cross, stack_last
from flysquirrel.sim.tables import grid_cell, lerp_cell


@dataclass(frozen=True)
class WingPair:
    """Where the two membranes are at the openings (N, 2) = (left, right): areas, centroids, CoG shift."""

    area_l_m2: Tensor  # (N,) effective area of the left membrane, m^2
    area_r_m2: Tensor  # (N,) right membrane, m^2
    arm_l_b: Tensor  # (N, 3) m, left membrane centroid relative to the current CoG, body FRD
    arm_r_b: Tensor  # (N, 3) m, right membrane centroid relative to the current CoG
    cog_b: Tensor  # (N, 3) m, current CoG relative to the folded CoG (z = 0)


def wing_pair(opening: Tensor, *, params) -> WingPair:
    """Areas, arms and CoG shift of the two membranes at the openings (N, 2) (module docstring).

    params: a DynamicsParams with wings='differential' (its half-area and left/right centroid tables).
    """
    o_l, o_r = opening.unbind(-1)
    m = params.wing_half_area_m2.shape[0]
    cell_l, cell_r = grid_cell(o_l, m), grid_cell(o_r, m)
    c_l = lerp_cell(params.wing_left_centroid_b, *cell_l)  # (N, 3) rel. the folded CoG
    c_r = lerp_cell(params.wing_right_centroid_b, *cell_r)
    # dx = s_x (o_L + o_R) / 2; dy = (m_w / 2m)(y_L(o_L) + y_R(o_R)) (y_R = -y_L at equal openings: exactly 0)
    cog_x = params.cog_shift_m * (0.5 * (o_l + o_r))
    cog_y = params.wing_half_mass_ratio * (c_l[:, 1] + c_r[:, 1])
    cog_b = stack_last(cog_x, cog_y, torch.zeros_like(cog_x))
    return WingPair(
        area_l_m2=lerp_cell(params.wing_half_area_m2, *cell_l) * params.wing_area_scale,
        area_r_m2=lerp_cell(params.wing_half_area_m2, *cell_r) * params.wing_area_scale,
        arm_l_b=c_l - cog_b,
        arm_r_b=c_r - cog_b,
        cog_b=cog_b,
    )


def wing_pair_wrench(
    vel_air_b: Tensor, ang_vel_b: Tensor, pair: WingPair, coef_scale: Tensor, *, params
) -> tuple[Tensor, Tensor]:
    """Force (N, 3) N and moment about the current CoG (N, 3) N m of the two membranes, body FRD.

    vel_air_b: (N, 3) air-relative velocity of the CoG, m/s; ang_vel_b: (N, 3) rad/s; coef_scale: (N, 2) (k_L, k_D).
    F_i = F_plate(v_air_b + w_b x r_i, A_i), M = sum_i r_i x F_i (module docstring).
    """
    force_b = torch.zeros_like(vel_air_b)
    moment_b = torch.zeros_like(vel_air_b)
    for area, arm in ((pair.area_l_m2, pair.arm_l_b), (pair.area_r_m2, pair.arm_r_b)):
        lift_b, drag_b = flat_plate_force(
            vel_air_b + cross(ang_vel_b, arm),  # v_i = v_air_b + w_b x r_i
            area,
            air_density_kg_m3=params.air_density_kg_m3,
            lift_scale=coef_scale[:, 0],
            drag_scale=coef_scale[:, 1],
            normal_coef_max=params.wing_normal_coef_max,
            parasitic_cda_m2=area * params.wing_cd0_per_area if params.wing_cd0_on else None,  # C_D0 A_geo
        )
        wing_b = lift_b + drag_b
        force_b = force_b + wing_b
        moment_b = moment_b + cross(arm, wing_b)
    return force_b, moment_b
