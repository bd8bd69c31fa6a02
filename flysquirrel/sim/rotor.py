"""Rotor aerodynamics beyond static thrust: axial inflow and rotor drag (the H-force), per rotor.

The motor model sets the static thrust f (the thrust of the commanded rotor speed in still air,
f ~ Omega^2, so Omega = Omega_max sqrt(f / f_max)); the air velocity at the hub,
v_hub = v_air_b + w_b x r_hub (body FRD), changes what the rotor actually gives:

1. Thrust with axial inflow (blade element + momentum theory at fixed rotor speed, uniform inflow,
   ideally twisted blades; Leishman, Principles of Helicopter Aerodynamics, 2nd ed. 2006, §3.3):
       lambda = sqrt((sigma a / 16 - lambda_c / 2)^2 + sigma a theta_tw / 8) - (sigma a / 16 - lambda_c / 2),
       C_T = (sigma a / 4)(theta_tw - lambda),
   lambda_c = V_c / (Omega R) with V_c = v_hub . (-z_b) the climb velocity along the thrust. With the
   hover inflow lambda_h = v_h / (Omega R) (the same at every rotor speed), x = V_c / v_h,
   v_h = sqrt(f / (2 rho A)), sigma' = sigma a / (4 lambda_h) and mu = lambda / lambda_h:
       mu = (sqrt((sigma' - 2 x)^2 + 8 (2 + sigma')) - (sigma' - 2 x)) / 4,
       T / f = kappa(x) = 1 + (sigma' / 2)(1 - mu)      (kappa(0) = 1, dkappa/dx(0) = -sigma'/(4 + sigma')).
   Climb (x > 0, the -40 deg acceleration) lowers the thrust, descent (x < 0, braking at +70 deg with
   the flow coming through the disk from below) raises it. Validity: momentum theory holds in climb and
   for x < -2 (windmill state); for -2 < x < 0 the real rotor is in the vortex-ring / turbulent-wake
   state, where momentum theory has no solution and measured thrust at fixed speed is lower and
   unsteady (Johnson 2005, NASA/TP-2005-213477). There the formula continues the climb branch smoothly
   (an extrapolation: no VRS thrust loss is modelled) and stays bounded, kappa < 1 + sigma'/2 for any
   descent rate. Edgewise flow (translational lift) is ignored. kappa is floored at 0 (fast climb).
   Default sigma a = 0.6 gives sigma' = 2.1, dT/T = -0.35 dV_c / v_h, i.e. dC_T/C_T = -1.6 dJ
   (J = pi lambda_c), as the UIUC data of 4-5 in props whose C_T falls to zero near J = 0.6-0.8.
2. Rotor drag (H-force), linear in the in-plane air velocity and in the rotor speed (Martin & Salaun
   2010, ICRA; Faessler, Franchi & Scaramuzza 2018, RA-L 3(2); RotorPy's k_d):
       F_H = -k_H Omega (v_hub,x, v_hub,y, 0)   at the hub, body frame.
3. Edgewise (in-plane) flow, Glauert's combined inflow (`DynamicsParams.rotor_inflow_model` 'glauert';
   Leishman 2006, §2.14 / §3.5, Eq. 2.123: lambda = lambda_c + C_T / (2 sqrt(mu^2 + lambda^2))). With
   y = V_inplane / v_h (V_inplane = |(v_hub,x, v_hub,y)|) and the same normalization as item 1:
       (mu - x) sqrt(y^2 + mu^2) = kappa,   kappa = 1 + (sigma' / 2)(1 - mu),
   solved for mu by Newton's method from the axial root (y = 0 is item 1 exactly). The blade-element
   mu_adv^2 term of C_T (advance ratio mu_adv = V_inplane / (Omega R) < 0.06 here: < 0.5 %) is ignored.
   Edgewise flow lowers the inflow, so the thrust rises ("translational lift"): +1.5-4 % at the
   paper's flights. Validity: momentum theory, uniform inflow, mu_adv < 0.3.
4. A bounded descent (`rotor_descent_model` 'bounded'): in descent (x < 0) the rotor gives no more than
   at x = 0 (the climb branch is not extrapolated into the vortex-ring state, where it has no support),
   and an empirical vortex-ring thrust dip of depth d (`vrs_depth`) is taken off:
       kappa = kappa_G(max(x, 0), y) (1 - d s(x) w(y)),
       s(x) = (k1 x + k2 x^2 + k3 x^3 + k4 x^4) / P   on -2 <= x <= 0, else 0,
       w(y) = max(0, 1 - (y / y_vrs)^2),   y_vrs = 1.
   s is the shape of Leishman's empirical induced-velocity curve in the vortex-ring and turbulent-wake
   states (Leishman 2006, §2.14.4, Eq. 2.150: v_i / v_h = k + k1 x + k2 x^2 + k3 x^3 + k4 x^4 for -2 <= x
   <= 0, k = 1.15, k1 = -1.125, k2 = -1.372, k3 = -1.718, k4 = -0.655, a fit of flight and wind-tunnel
   data): its rise above the hover value, normalized to 1 at its peak (P = 1.08873 at x = -1.4489). At a
   fixed rotor speed more induced velocity means less blade angle of attack, so the dip follows the
   excess induced velocity; its depth at fixed speed is not given by the curve (it is measured at
   fixed thrust) and is a free, uncertain parameter: the fractional thrust loss at the curve's peak
   (small propellers at fixed rpm lose 10-30 % in the vortex-ring state; Shetty & Selig 2011, AIAA
   2011-1254; Johnson 2005, NASA/TP-2005-213477, §3). w fades the dip with edgewise flow: the wake is
   blown away and the vortex ring does not form for V_inplane above about v_h (Johnson 2005, the VRS
   boundaries in the (V_x, V_z) / v_h plane; Wolkovitch's criterion). Validity: -2 <= x <= 0 (beyond, in
   the windmill state, kappa stays at its x = 0 value: conservative; the paper's flights reach x ~ -0.5).
   s(0) = 0 keeps kappa continuous at hover; s(-2) = 0.0239 is set to 0 below -2 (a step of 0.024 d).

A consistent rotor (`VehicleConfig.rotor_model` 'prop'; the functions in `config/flight.py`, which the
config layer needs before any simulation: `loaded_rotor_speed_rad_s`, `prop_thrust_n`, `prop_torque_per_thrust_m`): the
static thrust, the rotor speed and the drag torque come from the propeller's coefficients (propeller
convention, UIUC database: T = C_T rho n^2 D^4, Q = C_Q rho n^2 D^5, n in rev/s, D = 2R) and the
motor's loaded speed (KV x battery voltage x loaded-speed ratio), so f_max, Omega_max and ct agree.
"""

from __future__ import annotations

import torch
from torch import Tensor

# Floor on the static thrust under the inverse square root, N (f = 0 gives a zero rotor speed and force)
_THRUST_FLOOR_N = 1e-9

INFLOW_MODELS = ("axial", "glauert")
"""Rotor inflow models (module docstring items 1 and 3)."""
DESCENT_MODELS = ("momentum", "bounded")
"""Descent models: 'momentum' continues the climb branch (item 1), 'bounded' caps it with a VRS dip (item 4)."""

# Leishman 2006, Eq. 2.150: v_i / v_h = K_VRS + k1 x + k2 x^2 + k3 x^3 + k4 x^4 on -2 <= x <= 0
VRS_COEFS = (-1.125, -1.372, -1.718, -0.655)
VRS_CLIMB_MIN = -2.0
# peak of k1 x + k2 x^2 + k3 x^3 + k4 x^4 on [-2, 0]: 1.0887290 at x = -1.448862 (a 2e6-point grid)
VRS_PEAK = 1.0887290
# edgewise ratio y = V_inplane / v_h at which the vortex ring no longer forms (w(y) = 0)
VRS_EDGEWISE_END = 1.0
# Newton steps of the Glauert inflow from the axial root: residual < 4e-7 after 5 on -2 <= x <= 3, 0 <= y <= 2,
# sigma' >= 0.5 (< 2e-15 for sigma' >= 2; measured on a 101 x 41 grid)
GLAUERT_NEWTON_STEPS = 5


def inflow_thrust_ratio(climb_ratio: Tensor, *, sigma_ratio: float | Tensor) -> Tensor:
    """kappa = T / f at climb ratio x = V_c / v_h (module docstring, item 1), elementwise, >= 0."""
    b = sigma_ratio - 2.0 * climb_ratio
    mu = 0.25 * (torch.sqrt(b * b + 8.0 * (2.0 + sigma_ratio)) - b)  # lambda / lambda_h
    return (1.0 + 0.5 * sigma_ratio * (1.0 - mu)).clamp_min(0.0)


def glauert_thrust_ratio(climb_ratio: Tensor, edgewise_ratio: Tensor, *, sigma_ratio: float | Tensor) -> Tensor:
    """kappa = T / f with Glauert's combined inflow (module docstring, item 3), elementwise, >= 0.

    climb_ratio x = V_c / v_h, edgewise_ratio y = V_inplane / v_h >= 0; y = 0 gives `inflow_thrust_ratio`.
    Newton on g(mu) = (mu - x) sqrt(y^2 + mu^2) + (sigma'/2) mu - (1 + sigma'/2), which is increasing and
    convex for mu >= max(x, 0); the axial root has g >= 0, so the steps come down onto the root from above.
    """
    b = sigma_ratio - 2.0 * climb_ratio
    mu = 0.25 * (torch.sqrt(b * b + 8.0 * (2.0 + sigma_ratio)) - b)  # axial root (item 1)
    y2 = edgewise_ratio * edgewise_ratio
    half_sigma = 0.5 * sigma_ratio
    for _ in range(GLAUERT_NEWTON_STEPS):
        r = torch.sqrt(y2 + mu * mu)
        g = (mu - climb_ratio) * r + half_sigma * mu - (1.0 + half_sigma)
        dg = r + (mu - climb_ratio) * mu / r + half_sigma
        mu = mu - g / dg
    return (1.0 + half_sigma * (1.0 - mu)).clamp_min(0.0)


def vrs_shape(climb_ratio: Tensor) -> Tensor:
    """s(x) of the vortex-ring dip (module docstring, item 4): 0 at x = 0, 1 at x = -1.4489, 0 below x = -2."""
    k1, k2, k3, k4 = VRS_COEFS
    x = climb_ratio
    poly = x * (k1 + x * (k2 + x * (k3 + x * k4)))  # Horner: k1 x + k2 x^2 + k3 x^3 + k4 x^4
    inside = (x <= 0.0) & (x >= VRS_CLIMB_MIN)
    return torch.where(inside, poly / VRS_PEAK, torch.zeros_like(x)).clamp_min(0.0)


def bounded_descent_thrust_ratio(
    climb_ratio: Tensor,
    edgewise_ratio: Tensor,
    *,
    sigma_ratio: float | Tensor,
    vrs_depth: float | Tensor,
    edgewise_inflow: bool,
) -> Tensor:
    """kappa = kappa_0(max(x, 0), y) (1 - d s(x) w(y)) (module docstring, item 4), elementwise, >= 0.

    kappa_0 is Glauert's combined inflow (item 3) when edgewise_inflow, else the axial one (item 1).
    vrs_depth d: fractional thrust loss at the dip's peak (0 = no dip, the cap alone).
    """
    climb = climb_ratio.clamp_min(0.0)
    if edgewise_inflow:
        kappa = glauert_thrust_ratio(climb, edgewise_ratio, sigma_ratio=sigma_ratio)
    else:
        kappa = inflow_thrust_ratio(climb, sigma_ratio=sigma_ratio)
    fade = (1.0 - (edgewise_ratio / VRS_EDGEWISE_END) ** 2).clamp_min(0.0)
    return kappa * (1.0 - vrs_depth * vrs_shape(climb_ratio) * fade)


def rotor_aero(
    hub_vel_b: tuple[Tensor, Tensor, Tensor],
    thrust_n: Tensor,
    *,
    params,
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """Aerodynamic thrust and H-force of the four rotors.

    hub_vel_b: air-relative hub velocity components (x, y, z), each (N, 4) m/s, body frame.
    thrust_n: (N, 4) static thrust, N. Returns the thrust along -z_b (N, 4) N, the H-force components
    (N, 4) x and y in N (zeros when the term is off) and the rotor speeds (N, 4) rad/s.
    """
    rs = torch.rsqrt(thrust_n.clamp_min(_THRUST_FLOOR_N))  # 1 / sqrt(f)
    omega = params.rotor_speed_per_sqrt_n * thrust_n * rs  # Omega_max sqrt(f / f_max)
    thrust = thrust_n
    if params.rotor_inflow_on:
        # x = V_c / v_h = -v_hub,z sqrt(2 rho A / f)
        climb_ratio = -(hub_vel_b[2] * rs) * params.climb_ratio_per_speed
        edgewise = params.rotor_inflow_model == "glauert"
        if params.rotor_descent_model == "momentum" and not edgewise:  # the paper-era model (item 1)
            kappa = inflow_thrust_ratio(climb_ratio, sigma_ratio=params.inflow_sigma_ratio)
        else:
            # y = V_inplane / v_h = |(v_hub,x, v_hub,y)| sqrt(2 rho A / f)
            inplane = torch.sqrt(hub_vel_b[0] * hub_vel_b[0] + hub_vel_b[1] * hub_vel_b[1])
            edgewise_ratio = inplane * rs * params.climb_ratio_per_speed
            if params.rotor_descent_model == "bounded":
                kappa = bounded_descent_thrust_ratio(climb_ratio, edgewise_ratio, sigma_ratio=params.inflow_sigma_ratio,
                                                     vrs_depth=params.vrs_depth_col, edgewise_inflow=edgewise)
            else:
                kappa = glauert_thrust_ratio(climb_ratio, edgewise_ratio, sigma_ratio=params.inflow_sigma_ratio)
        thrust = thrust_n * kappa
    if params.rotor_drag_on:
        k = -params.rotor_drag_col * omega
        return thrust, k * hub_vel_b[0], k * hub_vel_b[1], omega
    zero = torch.zeros_like(thrust_n)
    return thrust, zero, zero, omega

