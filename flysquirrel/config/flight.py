"""Typed, frozen configs: one per stage, every field with its unit and source.

Conventions (SPEC §1), stated once for the whole package:
- SI units and radians inside; degrees only in config fields named ``*_deg`` and at I/O edges.
- World frame NED-style: x = direction of travel, y right, z down; altitude h = -z.
- Body frame FRD: x forward, y right, z down. Pitch positive = nose up, so a_x = -g tan(theta)
  in equilibrium flight: -40 deg accelerates, +70 deg decelerates.
- Quaternions scalar-first (w, x, y, z), body -> world, unit norm.
- Every simulation tensor has a leading env dimension N, also for one vehicle.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from flysquirrel import paper
from flysquirrel.config.ranges import check_ranges
from flysquirrel.errors import ConfigError


def _positive(name: str, value: float) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise ConfigError(f"{name} must be a positive finite number, got {value!r}; set a value > 0")


def _choice(name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


ROTOR_MODELS = ("given", "prop")
"""VehicleConfig.rotor_model choices."""
MIXERS = ("clip", "attitude-priority")
"""ControlConfig.mixer choices (sim/control.py)."""


@dataclass(frozen=True)
class VehicleConfig:
    """Rigid body, motors and arms (paper Table I; SPEC §2 for what the paper omits)."""

    mass_kg: float = 0.635
    """Total mass with wings, kg (paper Table I)."""
    wing_mass_kg: float = 0.046
    """Mass of both silicone membranes, kg (paper Table I)."""
    inertia_kg_m2: tuple[float, float, float] = (0.005328198, 0.008677313, 0.013775190)
    """Principal moments (Ixx, Iyy, Izz) about the body FRD axes, kg m^2 (paper Table I)."""
    arm_roll_front_m: float = 0.18
    """d_fr: lateral distance of the front motors from the CoG, m (SPEC §2, fits the envelope)."""
    arm_roll_rear_m: float = 0.18
    """d_br: lateral distance of the rear motors, m (SPEC §2)."""
    arm_pitch_front_m: float = 0.145
    """d_fp: longitudinal distance of the front motors ahead of the CoG, m (SPEC §2)."""
    arm_pitch_rear_m: float = 0.145
    """d_bp: longitudinal distance of the rear motors behind the CoG, m (SPEC §2)."""
    torque_per_thrust_m: float = 0.016
    """ct1 = ct2: rotor drag torque per unit thrust, m (PX4/Gazebo momentConstant)."""
    rotor_inertia_kg_m2: float = 5e-6
    """J_R: inertia of one rotor with its propeller, kg m^2 (estimate; gyroscopic term is small)."""
    rotor_speed_max_rad_s: float = 3600.0
    """Rotor speed at maximum thrust, rad/s (3000 KV on 4S, loaded; sets Omega = w_max sqrt(F/F_max))."""
    thrust_max_n: float = 2.643
    """Maximum thrust of one motor, N: the posterior mean of `flysquirrel calibrate` (flysquirrel/data/posterior.npz,
    docs/calibration.md; SPEC §8), in the 0.3 % lower tail of its datasheet prior (median 6 N)."""
    thrust_min_ratio: float = 0.05
    """Minimum thrust of one motor as a fraction of the maximum (ESCs keep spinning; SPEC §2)."""
    motor_tau_s: float = 0.02407
    """First-order lag time constant of thrust, s (posterior mean of `flysquirrel calibrate`; SPEC §2, §8)."""
    body_drag_cda_m2: float = 0.01322
    """C_d A of the fuselage, m^2 (posterior mean of `flysquirrel calibrate`; the six cells barely constrain it,
    so this is close to its prior's 0.014; the folded membranes add their own flat-plate drag)."""
    wing_cog_shift_m: float = 0.0276
    """Rearward shift of the membranes' own CoG when fully open, m (paper). The vehicle CoG moves
    by wing_mass/mass times this."""
    gravity_m_s2: float = 9.81
    """Gravitational acceleration, m/s^2."""
    rotor_radius_m: float = 0.0508
    """Propeller radius R, m: 4 in props fit the envelope (SPEC §2); disk area pi R^2 for momentum theory."""
    rotor_sigma_a: float = 0.5353
    """Blade solidity x lift slope sigma a, 1/rad, of the inflow model (sim/rotor.py): posterior mean of
    `flysquirrel calibrate` (prior U(0.3, 0.9): solidity 0.06-0.15 x lift slope 5-6; the data leave it at
    its prior). 0.6 gives dT/T = -0.35 dV_climb/v_h at hover, as UIUC data of 4-5 in props. 0 = off."""
    rotor_drag_kg_rad: float = 6.989e-6
    """k_H of the rotor drag F = -k_H Omega v_inplane per rotor, kg/rad (sim/rotor.py): posterior mean of
    `flysquirrel calibrate` (prior median 1.1e-5: Crazyflie's 1.03e-6, Foerster 2015, scaled by rho A R). 0 = off."""
    battery_sag_per_kj: float = 0.0
    """Thrust loss per kJ drawn from the battery, 1/kJ (sim/actuators.py). 0 = off: the capacity is unknown;
    4S 1300 mAh (69 kJ), open-circuit voltage -13 % over its charge: 2 x 0.13 / 69 = 3.8e-3."""
    propulsive_efficiency: float = 0.5
    """Ideal induced power / electrical power (figure of merit 0.6-0.7 x motor+ESC 0.75-0.8), battery model only."""

    # ---- issue 17: a consistent rotor, edgewise inflow, a bounded descent (sim/rotor.py). The defaults keep
    # the model of the recorded results; `PLAUSIBLE_DRONE` (end of this module) holds the intended new ones.
    rotor_model: Literal["given", "prop"] = "given"
    """'given': thrust_max_n, rotor_speed_max_rad_s and torque_per_thrust_m are used as set. 'prop': all
    three are derived from the prop and motor data below (sim/rotor.py, `FlightConfig` derives them: the values
    given for these three fields are replaced), so that thrust, rotor speed and drag torque agree."""
    prop_thrust_coef: float = 0.11
    """Static thrust coefficient C_T of T = C_T rho n^2 D^4 (n rev/s, D = 2 rotor_radius_m); 4-5 in props
    0.09-0.15 (UIUC propeller database, Brandt & Selig 2011). Used with rotor_model 'prop'."""
    prop_torque_coef: float = 0.0095
    """Static torque coefficient C_Q of Q = C_Q rho n^2 D^5 (= C_P / 2 pi; 4-5 in props C_P 0.04-0.08, UIUC).
    Sets torque_per_thrust_m = C_Q D / C_T with rotor_model 'prop'."""
    motor_kv_rpm_per_v: float = 3000.0
    """Motor speed constant, rpm per volt (paper Table I: T-motor 2004 3000 KV)."""
    battery_voltage_v: float = 14.8
    """Battery voltage, V (paper Table I: 14.8 V 4S LiPo)."""
    motor_loaded_speed_ratio: float = 0.77
    """Full-throttle rotor speed under load / KV x voltage (winding I R drop, ESC, pack sag): 0.7-0.85 for
    2004-class 3000 KV motors with 4 in props on 4S (hobby thrust tables: 31-36 k rpm of 44.4 k)."""
    inflow_model: Literal["axial", "glauert"] = "axial"
    """Rotor inflow (sim/rotor.py): 'axial' (momentum theory along the shaft, item 1) or 'glauert' (combined
    edgewise inflow, item 3: translational lift)."""
    descent_model: Literal["momentum", "bounded"] = "momentum"
    """Rotor in descent (sim/rotor.py): 'momentum' continues the climb branch (thrust rises in descent, item 1)
    or 'bounded' (no rise beyond the hover inflow, and a vortex-ring dip of depth vrs_depth, item 4)."""
    vrs_depth: float = 0.15
    """Fractional thrust loss at the peak of the vortex-ring dip (x = V_c / v_h = -1.45), descent_model
    'bounded' only: small props at fixed rpm lose 10-30 % (Shetty & Selig 2011; Johnson 2005). 0 = cap only."""

    wing_cog_reading: Literal["membrane", "vehicle"] = "membrane"
    """How the paper's "27.6 mm CoG retreat" (wing_cog_shift_m) is read: 'membrane' (the membranes' own CoG moves
    back 27.6 mm, the vehicle's by wing_mass / mass x 27.6 = 2.0 mm) or 'vehicle' (the vehicle's CoG moves 27.6 mm)."""

    def __post_init__(self) -> None:
        _positive("vehicle.mass_kg", self.mass_kg)
        for axis, value in zip("xyz", self.inertia_kg_m2, strict=True):
            _positive(f"vehicle.inertia_kg_m2[{axis}]", value)
        for name in ("arm_roll_front_m", "arm_roll_rear_m", "arm_pitch_front_m", "arm_pitch_rear_m",
                     "thrust_max_n", "motor_tau_s", "rotor_speed_max_rad_s", "gravity_m_s2"):
            _positive(f"vehicle.{name}", getattr(self, name))
        if not 0 <= self.thrust_min_ratio < 1:
            raise ConfigError(f"vehicle.thrust_min_ratio must be in [0, 1), got {self.thrust_min_ratio}")
        if not 0 <= self.wing_mass_kg < self.mass_kg:
            raise ConfigError("vehicle.wing_mass_kg must be in [0, mass_kg); lower it or raise mass_kg")
        if self.body_drag_cda_m2 < 0:
            raise ConfigError(f"vehicle.body_drag_cda_m2 must be >= 0, got {self.body_drag_cda_m2}")
        _positive("vehicle.rotor_radius_m", self.rotor_radius_m)
        _positive("vehicle.propulsive_efficiency", self.propulsive_efficiency)
        for name in ("rotor_sigma_a", "rotor_drag_kg_rad", "battery_sag_per_kj"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ConfigError(f"vehicle.{name} must be a finite number >= 0 (0 turns the term off), got {value!r}")
        if self.battery_sag_per_kj > 1.0:
            raise ConfigError(
                f"vehicle.battery_sag_per_kj must be <= 1 /kJ (a few 1e-3 is physical), got {self.battery_sag_per_kj}"
            )
        _choice("vehicle.rotor_model", self.rotor_model, ROTOR_MODELS)
        _choice("vehicle.inflow_model", self.inflow_model, ("axial", "glauert"))
        _choice("vehicle.descent_model", self.descent_model, ("momentum", "bounded"))
        _choice("vehicle.wing_cog_reading", self.wing_cog_reading, ("membrane", "vehicle"))
        for name in ("prop_thrust_coef", "prop_torque_coef", "motor_kv_rpm_per_v", "battery_voltage_v"):
            _positive(f"vehicle.{name}", getattr(self, name))
        if not 0 < self.motor_loaded_speed_ratio <= 1:
            raise ConfigError(
                f"vehicle.motor_loaded_speed_ratio must be in (0, 1] (loaded / no-load speed), got "
                f"{self.motor_loaded_speed_ratio!r}"
            )
        if not 0 <= self.vrs_depth < 1:
            raise ConfigError(f"vehicle.vrs_depth must be in [0, 1) (a thrust fraction), got {self.vrs_depth!r}")
        check_ranges(self)

    @property
    def thrust_min_n(self) -> float:
        return self.thrust_min_ratio * self.thrust_max_n

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.gravity_m_s2


WING_LAYOUTS = ("symmetric", "differential")
"""How the two wing servos are commanded (ServoConfig.wings): one command for both, or one each."""


@dataclass(frozen=True)
class ServoConfig:
    """Two MG92B servos driving both wings together (SPEC §2), or an ideal actuator (the paper's simulator)."""

    model: Literal["mg92b", "ideal"] = "mg92b"
    """'mg92b': the command reaches the wings after `delay_s` at `rate_limit_deg_s` (the real servo);
    'ideal': the wings take each command at once (no delay, no rate limit), as the paper's simulator most
    likely did (it says the real servo could not follow fast actions). Ideal ignores the two fields below."""
    rate_limit_deg_s: float = 600.0
    """Maximum servo speed, deg/s (MG92B ~0.1 s per 60 deg)."""
    delay_s: float = 0.02
    """Command delay, s: one 50 Hz PWM period. Rounded to whole control steps."""
    wings: Literal["symmetric", "differential"] = "symmetric"
    """'symmetric': one command drives both servos, one mirrored membrane pair (the paper, §III: "for
    simplicity"); 'differential': each servo has its own command, delay line and rate limit, each membrane its
    own force at its own centroid (sim/wing_pair.py); the wing command is then (N, 2) = (left, right)."""

    def __post_init__(self) -> None:
        if self.model not in ("mg92b", "ideal"):
            raise ConfigError(f"servo.model must be 'mg92b' or 'ideal', got {self.model!r}")
        if self.wings not in WING_LAYOUTS:
            raise ConfigError(f"servo.wings must be one of {WING_LAYOUTS}, got {self.wings!r}")
        _positive("servo.rate_limit_deg_s", self.rate_limit_deg_s)
        if self.delay_s < 0:
            raise ConfigError(f"servo.delay_s must be >= 0, got {self.delay_s}")
        check_ranges(self)

    @property
    def rate_limit_rad_s(self) -> float:
        return math.radians(self.rate_limit_deg_s)


@dataclass(frozen=True)
class WingGeometry:
    """Link lengths and fixed points of the LEFT wing's chain and membrane (SPEC §3); right = mirror in y.

    The paper gives no dimensions: this is our design inside the 393.5 x 460.38 mm envelope (construction
    and point numbering {1}..{12}: `sim/wing.py`; drawing: `flysquirrel wing`). Points are (x, outboard)
    in the wing frame W: x = x_b forward, outboard = -y_b for the left wing; origin at the folded CoG.
    Angles in W turn from x towards outboard. Tuned (then rounded to 1 mm, 1 deg) so that both wings'
    area grows monotonically from 173 cm^2 to 661 cm^2, the membrane centroid moves back 27.5 mm (paper:
    27.6 mm CoG shift) and the decagon turns into an octagon at opening 0.81.
    """

    servo_folded_deg: float = 52.0
    """Servo angle theta_0 at action 0 (folded), deg: the 4-bar crank angle from its ground link."""
    servo_open_deg: float = 163.0
    """Servo angle theta_0 at action 1 (open), deg: 111 deg of the MG92B's 180 deg travel."""
    front_motor_m: tuple[float, float] = (0.145, 0.18)
    """Front-left motor (x, outboard), m: the front arm runs from the origin to it (vehicle d_fp, d_fr)."""
    rear_motor_m: tuple[float, float] = (-0.145, 0.18)
    """Rear-left motor (x, outboard), m: the rear arm runs from the origin to it (vehicle -d_bp, d_br)."""
    envelope_m: tuple[float, float] = (0.3935, 0.46038)
    """Vehicle envelope L (x) x W (y), m, centred on the origin; no point may leave it (paper Table I)."""
    servo_shaft_m: tuple[float, float] = (0.043, 0.094)
    """{11} Servo shaft (x, outboard), m: on the front arm, 25 mm to its membrane side (our design)."""
    ground_link_deg: float = -142.0
    """Direction of the 4-bar ground link {11} -> {12}, deg in W: back and inboard to the body."""
    r1_m: float = 0.105
    """4-bar ground link r1, servo shaft {11} to rocker pivot {12} (on the body), m (our design)."""
    r2_m: float = 0.017
    """4-bar crank r2 (servo horn arm 1), m; r2 = r4 so the rocker follows the servo (43 -> 148 deg)."""
    r3_m: float = 0.107
    """4-bar coupler r3, m; transmission angle stays in 44-145 deg over the servo range (our design)."""
    r4_m: float = 0.017
    """4-bar rocker r4, m (our design)."""
    fourbar_sigma: int = -1
    """4-bar assembly mode sigma (+1 or -1) in theta_B = 2 atan2(-Q + sigma sqrt(.), S - P) (SPEC §3)."""
    front_crank_m: float = 0.04
    """Servo horn arm 2 = front RRRP crank l_a, shaft {11} -> pin {3}, m (MG92B horns: 20-40 mm)."""
    front_crank_offset_deg: float = 12.0
    """Angle of horn arm 2 from horn arm 1 (the crank r2), deg in W, fixed on the horn (our design)."""
    front_rod_m: float = 0.068
    """Front rod l_c, pin {3} -> front slider {4}, m: the slider runs 143 -> 205 mm along the arm."""
    front_slider_sigma: int = 1
    """Front slider assembly mode sigma_s (+1: the slider is outboard of the pin) (SPEC §3)."""
    rear_crank_m: float = 0.07
    """Rocker output arm = rear RRRP crank l_a, pivot {12} -> pin {8}, m (our design)."""
    rear_crank_offset_deg: float = 114.0
    """Angle of the rocker output arm from the rocker r4, deg in W, fixed on the rocker (our design)."""
    rear_rod_m: float = 0.067
    """Rear rod l_c, pin {8} -> rear slider {7}, m: the slider runs 62 -> 184 mm along the arm."""
    rear_slider_sigma: int = 1
    """Rear slider assembly mode sigma_s (+1: the slider is outboard of the pin) (SPEC §3)."""
    front_finger_m: tuple[float, float] = (-0.003, 0.049)
    """Rigid finger on the front slider {4} to the membrane corner {5}, (dx, d_outboard), m (our design)."""
    rear_finger_m: tuple[float, float] = (0.057, 0.083)
    """Rigid finger on the rear slider {7} to the membrane corner {6}, (dx, d_outboard), m (our design)."""
    front_root_m: float = 0.054
    """{1} Membrane root clamp on the front arm, distance from the origin along the arm, m (our design)."""
    front_hem_m: float = 0.082
    """{2} Hem anchor on the front arm, distance from the origin along the arm, m (> front_root_m)."""
    tail_clamp_m: tuple[float, float] = (-0.081, 0.035)
    """{9} Tail clamp at the rear corner of the 70 mm wide body (x, outboard), m (our design)."""
    side_clamp_m: tuple[float, float] = (0.016, 0.035)
    """{10} Side clamp on the body's side (x, outboard), m (our design)."""
    membrane_z_m: float = 0.0
    """Membrane plane z_b, m: in the arm plane through the folded CoG (our assumption)."""

    def __post_init__(self) -> None:
        if not self.servo_open_deg > self.servo_folded_deg:
            raise ConfigError("wing.servo_open_deg must exceed wing.servo_folded_deg; swap or widen them")
        lengths = ("r1_m", "r2_m", "r3_m", "r4_m", "front_crank_m", "front_rod_m", "rear_crank_m", "rear_rod_m")
        for name in lengths:
            _positive(f"wing.{name}", getattr(self, name))
        for name in ("fourbar_sigma", "front_slider_sigma", "rear_slider_sigma"):
            if getattr(self, name) not in (-1, 1):
                raise ConfigError(f"wing.{name} must be +1 or -1 (assembly mode), got {getattr(self, name)!r}")
        if not 0 < self.front_root_m < self.front_hem_m:
            raise ConfigError("wing needs 0 < front_root_m < front_hem_m ({1} and {2} along the front arm)")
        check_ranges(self)

    @property
    def servo_range_rad(self) -> float:
        return math.radians(self.servo_open_deg - self.servo_folded_deg)

    @property
    def front_axis_rad(self) -> float:
        """Direction of the front arm (origin -> motor) in W, rad."""
        return math.atan2(self.front_motor_m[1], self.front_motor_m[0])

    @property
    def rear_axis_rad(self) -> float:
        """Direction of the rear arm in W, rad."""
        return math.atan2(self.rear_motor_m[1], self.rear_motor_m[0])

    @property
    def front_arm_m(self) -> float:
        return math.hypot(*self.front_motor_m)

    @property
    def rear_arm_m(self) -> float:
        return math.hypot(*self.rear_motor_m)

    @property
    def rocker_pivot_m(self) -> tuple[float, float]:
        """{12} Rocker pivot = servo shaft + r1 along the ground link, (x, outboard), m."""
        psi = math.radians(self.ground_link_deg)
        x, y = self.servo_shaft_m
        return (x + self.r1_m * math.cos(psi), y + self.r1_m * math.sin(psi))

    @property
    def front_offset_m(self) -> float:
        """RRRP offset e of the front arm from the servo shaft, m (signed, along the arm turned +90 deg)."""
        a = self.front_axis_rad
        return -(-math.sin(a) * self.servo_shaft_m[0] + math.cos(a) * self.servo_shaft_m[1])

    @property
    def rear_offset_m(self) -> float:
        """RRRP offset e of the rear arm from the rocker pivot, m (signed, along the arm turned +90 deg)."""
        a = self.rear_axis_rad
        x, y = self.rocker_pivot_m
        return -(-math.sin(a) * x + math.cos(a) * y)


@dataclass(frozen=True)
class AeroConfig:
    """Flat-plate wing aerodynamics (paper Eq. 4-5; Roberts, Cory, Tedrake 2009; SPEC §4)."""

    air_density_kg_m3: float = 1.23
    """rho, kg/m^3 (paper)."""
    area_factor: float = 0.4244
    """Effective-area factor on the membrane area; flat-plate theory over-predicts this membrane's
    force (arXiv 2504.09609). Posterior mean of `flysquirrel calibrate` (docs/calibration.md)."""
    coef_scale_range: tuple[float, float] = (0.5, 1.5)
    """Per-episode scale k_L, k_D ~ U(lo, hi) on C_L and C_D (paper: 'randomization')."""
    wing_cd0: float = 0.02669
    """Zero-lift drag coefficient of the membranes on their geometric area, along -v at the centroid: posterior
    mean of `flysquirrel calibrate` (prior U(0.01, 0.05): thin low-aspect-ratio plates at Re ~ 1e5, Torres &
    Mueller 2004, AIAA J. 42(5): C_D,min 0.02-0.03; the data leave it at its prior). 0 = off."""
    wing_normal_coef_max: float = 1.17
    """Smooth post-stall cap on the plate's normal coefficient 2 sin(alpha) (sim/aero.py): Hoerner 1965, square
    plate normal to the flow 1.17 (low-AR plates saturate at 1.1-1.2). 0 = no cap."""

    def __post_init__(self) -> None:
        _positive("aero.air_density_kg_m3", self.air_density_kg_m3)
        if self.area_factor < 0:
            raise ConfigError(f"aero.area_factor must be >= 0, got {self.area_factor}")
        if not (self.wing_cd0 >= 0 and math.isfinite(self.wing_cd0)):
            raise ConfigError(f"aero.wing_cd0 must be a finite number >= 0 (0 = off), got {self.wing_cd0!r}")
        if not (self.wing_normal_coef_max == 0 or 0.5 <= self.wing_normal_coef_max <= 2.0):
            raise ConfigError(
                f"aero.wing_normal_coef_max must be 0 (no cap) or in [0.5, 2] (plates: 1.1-1.2), "
                f"got {self.wing_normal_coef_max!r}"
            )
        lo, hi = self.coef_scale_range
        if not 0 <= lo <= hi:
            raise ConfigError(f"aero.coef_scale_range must satisfy 0 <= lo <= hi, got {self.coef_scale_range}")
        check_ranges(self)


@dataclass(frozen=True)
class ControlConfig:
    """Integral backstepping attitude control (Bouabdallah & Siegwart 2007; paper Eq. 7; SPEC §5)."""

    roll_gains: tuple[float, float, float] = (20.0, 20.0, 5.0)
    """(c1, c2, lambda) for roll, 1/s, 1/s, 1/s^2."""
    pitch_gains: tuple[float, float, float] = (20.0, 20.0, 5.0)
    """(c1, c2, lambda) for pitch."""
    yaw_gains: tuple[float, float, float] = (8.0, 8.0, 1.0)
    """(c1, c2, lambda) for yaw."""
    integral_limit_rad_s: float = 0.5
    """Anti-windup clamp on chi = integral of the angle error, rad s."""
    design: Literal["paper", "tuned"] = "paper"
    """'paper': the gains above, the motor commands as they come (with the motor lag the pitch loop keeps ~22 deg
    of phase margin and rings, sim/margins.py). 'tuned': the same gains with the motor lag compensated in the
    command (f + g (f_des - f)) so that the pitch loop keeps `tuned_phase_margin_deg` with this vehicle's
    motor lag and the 240 Hz hold (`sim.margins.lag_compensation`)."""
    tuned_phase_margin_deg: float = 45.0
    """Phase margin the 'tuned' design keeps, deg."""

    # ---- issue 17: the mixer's saturation strategy and the roll/pitch bandwidth (defaults: the recorded model)
    mixer: Literal["clip", "attitude-priority"] = "clip"
    """Motor saturation (sim/control.py): 'clip' each motor to its range (the paper's Eq. 9), or
    'attitude-priority' (keep the roll/pitch torque, shift or cut the collective, yaw first to go; PX4's
    mixer, Betaflight's airmode)."""
    gain_scale: float = 1.0
    """Roll/pitch bandwidth scale k: (c1, c2, lambda) -> (k c1, k c2, k^2 lambda) for roll and pitch (the closed
    loop's poles scale by about k); the paper gives no gains, so `flysquirrel calibrate --model v3` fits k."""

    def __post_init__(self) -> None:
        _choice("control.mixer", self.mixer, MIXERS)
        if not (0.1 <= self.gain_scale <= 10.0):
            raise ConfigError(f"control.gain_scale must be in [0.1, 10], got {self.gain_scale!r}")
        if self.design not in ("paper", "tuned"):
            raise ConfigError(f"control.design must be 'paper' or 'tuned', got {self.design!r}")
        if not (10.0 <= self.tuned_phase_margin_deg <= 80.0):
            raise ConfigError(
                f"control.tuned_phase_margin_deg must be in [10, 80] deg, got {self.tuned_phase_margin_deg}"
            )
        for name in ("roll_gains", "pitch_gains", "yaw_gains"):
            gains = getattr(self, name)
            if len(gains) != 3 or any(not (g > 0) for g in gains):
                raise ConfigError(f"control.{name} must be three positive numbers (c1, c2, lambda), got {gains}")
        if self.integral_limit_rad_s < 0:
            raise ConfigError("control.integral_limit_rad_s must be >= 0")
        check_ranges(self)


@dataclass(frozen=True)
class TrajectoryConfig:
    """Four-phase cubic-Bezier force reference (paper §IV-A; SPEC §6)."""

    duration_s: float = 2.0
    """T: total time of phases 1-4, s (paper: 2.0, 2.3, 2.6)."""
    accel_pitch_deg: float = paper.ACCEL_PITCH_DEG
    """Pitch at state A (peak acceleration), deg (paper)."""
    decel_pitch_deg: float = paper.DECEL_PITCH_DEG
    """Pitch at state C (peak deceleration), deg (paper)."""
    accel_rise_fraction: float = 0.2
    """T1 / (T1 + T2): share of the acceleration time spent ramping up to A (SPEC §6: 1:4)."""
    decel_rise_fraction: float = 0.2
    """T3 / (T3 + T4): share of the deceleration time ramping up to C (paper: 1:4)."""
    rest_s: float = paper.REST_S
    """Rest after D with zero force, s (paper)."""

    def __post_init__(self) -> None:
        if not (self.duration_s > 0 and math.isfinite(self.duration_s)):
            raise ConfigError(f"trajectory duration must be > 0 s, got {self.duration_s}; use e.g. --duration 2.3")
        if not -89 < self.accel_pitch_deg < 0:
            raise ConfigError(f"trajectory.accel_pitch_deg must be in (-89, 0), got {self.accel_pitch_deg}")
        if not 0 < self.decel_pitch_deg < 89:
            raise ConfigError(f"trajectory.decel_pitch_deg must be in (0, 89), got {self.decel_pitch_deg}")
        for name in ("accel_rise_fraction", "decel_rise_fraction"):
            if not 0 < getattr(self, name) < 1:
                raise ConfigError(f"trajectory.{name} must be in (0, 1), got {getattr(self, name)}")
        if self.rest_s < 0:
            raise ConfigError(f"trajectory.rest_s must be >= 0, got {self.rest_s}")
        check_ranges(self)


INTEGRATORS = ("midpoint", "euler", "rk4")
"""Integrators of the physics (sim/integrators.py)."""


@dataclass(frozen=True)
class SimConfig:
    """Time stepping and numerics."""

    control_hz: float = paper.CONTROL_HZ
    """Control (and policy) rate, Hz (paper: 240 Hz, as the motion capture)."""
    substeps: int = 1
    """Physics steps per control step (1: the default integrator is within 2 mm/s of a converged
    reference on the paper's flights, `flysquirrel.bench.accuracy`)."""
    integrator: str = "midpoint"
    """'midpoint' (one force evaluation per substep, second order, sim/integrators.py), 'euler'
    (semi-implicit, as MuJoCo's, first order) or 'rk4' (four evaluations, the reference)."""
    dtype: str = "float32"
    """'float32' or 'float64'."""
    device: str = "cpu"
    """torch device, e.g. 'cpu' or 'cuda'."""

    def __post_init__(self) -> None:
        _positive("sim.control_hz", self.control_hz)
        if self.substeps < 1:
            raise ConfigError(f"sim.substeps must be >= 1, got {self.substeps}")
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"sim.integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"sim.dtype must be 'float32' or 'float64', got {self.dtype!r}")
        check_ranges(self)

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / (self.control_hz * self.substeps)


@dataclass(frozen=True)
class FlightConfig:
    """Everything the simulator needs: vehicle, servo, wing, aero, control, numerics."""

    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    wing: WingGeometry = field(default_factory=WingGeometry)
    aero: AeroConfig = field(default_factory=AeroConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    def __post_init__(self) -> None:
        v = self.vehicle
        if v.rotor_model == "prop":  # derive the rotor triple from the prop data (sim/rotor.py)
            object.__setattr__(self, "vehicle", dataclasses.replace(v, **prop_rotor_fields(v, self.aero)))


def prop_rotor_fields(vehicle: VehicleConfig, aero: AeroConfig) -> dict[str, float]:
    """thrust_max_n, rotor_speed_max_rad_s, torque_per_thrust_m of the prop and motor data (sim/rotor.py)."""
    omega = loaded_rotor_speed_rad_s(kv_rpm_per_v=vehicle.motor_kv_rpm_per_v, voltage_v=vehicle.battery_voltage_v,
                                     loaded_speed_ratio=vehicle.motor_loaded_speed_ratio)
    return {
        "thrust_max_n": prop_thrust_n(thrust_coef=vehicle.prop_thrust_coef, rotor_radius_m=vehicle.rotor_radius_m,
                                      rotor_speed_rad_s=omega, air_density_kg_m3=aero.air_density_kg_m3),
        "rotor_speed_max_rad_s": omega,
        "torque_per_thrust_m": prop_torque_per_thrust_m(thrust_coef=vehicle.prop_thrust_coef,
                                                        torque_coef=vehicle.prop_torque_coef,
                                                        rotor_radius_m=vehicle.rotor_radius_m),
    }


# ---- a consistent rotor from prop data (issue 17; used by sim/rotor.py's 'prop' rotor model)


def loaded_rotor_speed_rad_s(*, kv_rpm_per_v: float, voltage_v: float, loaded_speed_ratio: float) -> float:
    """Omega_max = KV V r 2 pi / 60, rad/s: the rotor speed at full throttle under load.

    KV: the motor's speed constant (rpm per volt, no load); V: the battery voltage; r: loaded speed /
    no-load speed at full throttle (the winding's I R drop, the ESC and the pack's sag under load: 0.7-0.85
    for 2004-class 3000 KV motors with 4 in props on 4S, hobby thrust tables: 31-36 k rpm of 44.4 k).
    """
    return kv_rpm_per_v * voltage_v * loaded_speed_ratio * 2.0 * math.pi / 60.0


def prop_thrust_n(*, thrust_coef: float, rotor_radius_m: float, rotor_speed_rad_s: float,
                  air_density_kg_m3: float) -> float:
    """Static thrust T = C_T rho n^2 D^4, N (propeller convention: n = Omega / 2 pi rev/s, D = 2 R; UIUC
    propeller database, Brandt & Selig 2011, AIAA 2011-1255). 4-5 in props: static C_T 0.09-0.15."""
    n_rev_s = rotor_speed_rad_s / (2.0 * math.pi)
    return thrust_coef * air_density_kg_m3 * n_rev_s**2 * (2.0 * rotor_radius_m) ** 4


def prop_torque_per_thrust_m(*, thrust_coef: float, torque_coef: float, rotor_radius_m: float) -> float:
    """ct = Q / T = C_Q D / C_T, m (Q = C_Q rho n^2 D^5; C_Q = C_P / 2 pi, static C_P 0.04-0.08 of 4-5 in props)."""
    return torque_coef * 2.0 * rotor_radius_m / thrust_coef


PLAUSIBLE_DRONE: dict[str, dict[str, object]] = {
    "vehicle": {"rotor_model": "prop", "inflow_model": "glauert", "descent_model": "bounded"},
    "control": {"mixer": "attitude-priority"},
}
"""Issue 17: the intended new defaults, in one place, not yet switched on (every recorded number is computed on
`FlightConfig()`). `plausible_drone()` applies them; `flysquirrel calibrate --model v3` fits on top of them.
Switching = moving these values into the field defaults above, with the v3 posterior mean for the fitted ones."""


def plausible_drone(flight: FlightConfig | None = None) -> FlightConfig:
    """`flight` (default FlightConfig()) with `PLAUSIBLE_DRONE`'s choices: prop-derived rotor, Glauert inflow,
    bounded descent with the vortex-ring dip, attitude-priority mixer."""
    flight = flight or FlightConfig()
    return dataclasses.replace(flight, **{
        section: dataclasses.replace(getattr(flight, section), **fields) for section, fields in PLAUSIBLE_DRONE.items()
    })


def to_dict(cfg: object) -> dict:
    """A config as plain JSON-able data (dumped into every run folder)."""
    return dataclasses.asdict(cfg)  # type: ignore[arg-type]
