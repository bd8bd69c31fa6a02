"""Physical parameters of the simulated vehicle, built once from the config (`DynamicsParams`).

Everything the 240 Hz step needs beyond the config's numbers is derived here, once, in
`__post_init__` (so also after `dataclasses.replace`): per-env-or-scalar parameters in the shape the
step broadcasts with, the motor-lag and servo factors of the fixed substep grid and which aerodynamic
terms are on. The integrator is a name here (`integrator`); its functions live in `integrators.py`, which the
dynamics look up by that name (so this module imports neither).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import torch
from torch import Tensor

from flysquirrel.config import INTEGRATORS, WING_LAYOUTS, FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.sim.rotor import DESCENT_MODELS, INFLOW_MODELS

# Rotor spin directions s_i (+1: spin vector along +z_b, i.e. CW seen from above), motors 1..4 =
# front-left, rear-left, rear-right, front-right (SPEC §5).
ROTOR_SPIN = (1.0, -1.0, 1.0, -1.0)

# The ideal servo (ServoConfig.model = 'ideal'): no delay and a rate so high that the opening reaches any
# command within 1e-6 of a control period (the exact servo curve stays finite; infinity would give 0 * inf)
IDEAL_SERVO_RATE_PER_S = 1.0e9

Scalar = float | Tensor
"""A number shared by all envs, or a per-env tensor (N,)."""


def _column(x: Scalar) -> Scalar:
    """A per-env (N,) tensor as a column (N, 1) that broadcasts over (N, 4); numbers pass through."""
    return x.unsqueeze(-1) if isinstance(x, Tensor) and x.dim() == 1 else x


def _exp(x: Scalar) -> Scalar:
    return torch.exp(x) if isinstance(x, Tensor) else math.exp(x)


def _sqrt(x: Scalar) -> Scalar:
    return torch.sqrt(x) if isinstance(x, Tensor) else math.sqrt(x)


@dataclass(frozen=True)
class DynamicsParams:
    """Physical parameters as numbers and small tensors.

    The fields typed `Scalar` may be per-env tensors of shape (N,) (calibration sweeps, reality-gap
    experiments, via `dataclasses.replace`); everything else is shared by all envs. The fields with
    defaults are the aerodynamic terms added after the paper's model: their defaults here turn them
    off (a hand-built DynamicsParams has only the physics it names); `from_config` turns on what the
    config says (by default all but the battery sag).
    """

    mass_kg: Scalar
    gravity_m_s2: float
    inertia_kg_m2: Tensor  # (3,)
    motor_pos_b: Tensor  # (4, 3) m, relative to the folded CoG
    rotor_spin: Tensor  # (4,) s_i
    torque_per_thrust_m: float
    rotor_inertia_kg_m2: float
    rotor_speed_max_rad_s: float
    thrust_max_n: Scalar  # static thrust of one rotor at rotor_speed_max_rad_s, N
    motor_tau_s: Scalar
    body_drag_cda_m2: Scalar
    air_density_kg_m3: float
    cog_shift_m: float  # CoG x shift at full opening, m (negative: rearward)
    wing_area_m2: Tensor  # (M,) effective total area (area factor applied) on a uniform opening grid
    wing_centroid_b: Tensor  # (M, 3) m, membrane centroid relative to the folded CoG
    servo_delay_steps: int
    servo_rate_per_s: Scalar  # max opening change per second (1/s)
    wing_area_scale: Scalar  # multiplies wing_area_m2 (1 by default), so all of the wing's force
    control_dt_s: float
    substeps: int
    integrator: str
    rotor_radius_m: float = 0.0508  # propeller radius, m (disk area for momentum theory)
    rotor_sigma_a: Scalar = 0.0  # sigma a of the blades, 1/rad; 0 = thrust independent of inflow
    rotor_drag_kg_rad: Scalar = 0.0  # k_H of the H-force -k_H Omega v_inplane, kg/rad; 0 = off
    wing_cd0_per_area: Scalar = 0.0  # C_D0 / area factor: the parasitic CdA per effective area; 0 = off
    wing_normal_coef_max: float = 0.0  # post-stall cap on C_N = 2 sin(alpha); 0 = no cap
    battery_sag_per_j: float = 0.0  # fractional thrust loss per J drawn; 0 = off
    propulsive_efficiency: float = 0.5  # ideal induced power / electrical power (battery model)
    compile_substeps: bool = False  # torch.compile the integrator's substep alone (many substeps, small N)
    # ---- two wings on their own (ServoConfig.wings, sim/wing_pair.py); the defaults keep the symmetric model
    wings: str = "symmetric"  # 'symmetric': opening (N,), one membrane pair; 'differential': openings (N, 2)
    wing_left_centroid_b: Tensor | None = None  # (M, 3) m, LEFT membrane's centroid rel. the folded CoG (y < 0)
    wing_half_mass_ratio: float = 0.0  # m_wing / (2 m): one membrane's share of the mass (lateral CoG shift)
    # ---- rotor inflow and descent models (issue 17, sim/rotor.py items 3-4); defaults = the model before them
    rotor_inflow_model: str = "axial"  # 'axial' (item 1) or 'glauert' (combined edgewise inflow, item 3)
    rotor_descent_model: str = "momentum"  # 'momentum' (climb branch continued) or 'bounded' (cap + VRS dip)
    vrs_depth: Scalar = 0.0  # fractional thrust loss at the vortex-ring dip's peak ('bounded' only)

    # ---- derived once in __post_init__ (not arguments): the step reads these, never the raw fields
    physics_dt_s: float = field(init=False)
    inv_mass_col: Scalar = field(init=False, repr=False)  # 1 / m as a number or (N, 1)
    thrust_max_col: Scalar = field(init=False, repr=False)  # f_max as a number or (N, 1)
    body_cda_col: Scalar = field(init=False, repr=False)
    rotor_speed_per_sqrt_n: Scalar = field(init=False, repr=False)  # Omega_max / sqrt(f_max), number or (N, 1)
    climb_ratio_per_speed: float = field(init=False, repr=False)  # sqrt(2 rho A): V / v_h = V sqrt(2 rho A / f)
    inflow_sigma_ratio: Scalar = field(init=False, repr=False)  # sigma' = sigma a / (4 lambda_h), number or (N, 1)
    rotor_drag_col: Scalar = field(init=False, repr=False)
    vrs_depth_col: Scalar = field(init=False, repr=False)  # vrs_depth as a number or (N, 1)
    rotor_inflow_on: bool = field(init=False)
    wing_cd0_on: bool = field(init=False)
    rotor_drag_on: bool = field(init=False)
    rotor_aero_on: bool = field(init=False)  # either rotor term needs the hub velocities
    battery_on: bool = field(init=False)
    induced_power_coef: float = field(init=False, repr=False)  # P_el = c sum_i f_i^1.5, W / N^1.5
    lag_decay: tuple[Scalar, ...] = field(init=False, repr=False)  # exp(-t_j / tau), t_j = j h / 2, j = 0..2S
    lag_mean: tuple[Scalar, ...] = field(init=False, repr=False)  # mean of exp(-t / tau) over substep i
    servo_travel: tuple[Scalar, ...] = field(init=False, repr=False)  # r t_j, j = 0..2S
    servo_half_inv_rate: Scalar = field(init=False, repr=False)  # 1 / (2 r)
    differential_on: bool = field(init=False)  # wings == 'differential'
    wing_half_area_m2: Tensor | None = field(init=False, repr=False)  # (M,) one membrane: wing_area_m2 / 2
    wing_right_centroid_b: Tensor | None = field(init=False, repr=False)  # (M, 3) left centroid mirrored in y

    def __post_init__(self) -> None:
        if self.wing_centroid_b.shape[0] != self.wing_area_m2.shape[0]:
            raise ConfigError(
                f"wing_area_m2 ({self.wing_area_m2.shape[0]} openings) and wing_centroid_b "
                f"({self.wing_centroid_b.shape[0]}) must be sampled on the same opening grid"
            )
        if self.wings not in WING_LAYOUTS:
            raise ConfigError(f"wings must be one of {WING_LAYOUTS}, got {self.wings!r}")
        differential = self.wings == "differential"
        if differential and (self.wing_left_centroid_b is None
                             or self.wing_left_centroid_b.shape != self.wing_centroid_b.shape):
            raise ConfigError(
                "wings='differential' needs wing_left_centroid_b, the left membrane's own centroid (M, 3) on the "
                "opening grid of wing_area_m2 (DynamicsParams.from_config fills it from sim.wing.membrane_table)"
            )
        if self.integrator not in INTEGRATORS:
            raise ConfigError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if self.substeps < 1:
            raise ConfigError(f"substeps must be >= 1, got {self.substeps}")
        if self.rotor_inflow_model not in INFLOW_MODELS:
            raise ConfigError(f"rotor_inflow_model must be one of {INFLOW_MODELS}, got {self.rotor_inflow_model!r}")
        if self.rotor_descent_model not in DESCENT_MODELS:
            raise ConfigError(f"rotor_descent_model must be one of {DESCENT_MODELS}, got {self.rotor_descent_model!r}")
        h = self.control_dt_s / self.substeps
        tau, rate = self.motor_tau_s, self.servo_rate_per_s
        times = [0.5 * j * h for j in range(2 * self.substeps + 1)]
        disk_area_m2 = math.pi * self.rotor_radius_m**2
        momentum_coef = math.sqrt(2.0 * self.air_density_kg_m3 * disk_area_m2)  # sqrt(2 rho A), kg^0.5 / m^0.5
        # hover inflow ratio lambda_h = v_h(f_max) / (Omega_max R), the same at every rotor speed (f ~ Omega^2)
        lambda_h = _sqrt(self.thrust_max_n / (2.0 * self.air_density_kg_m3 * disk_area_m2)) / (
            self.rotor_speed_max_rad_s * self.rotor_radius_m
        )
        derived = {
            "physics_dt_s": h,
            "inv_mass_col": _column(1.0 / self.mass_kg),
            "thrust_max_col": _column(self.thrust_max_n),
            "body_cda_col": _column(self.body_drag_cda_m2),
            "rotor_speed_per_sqrt_n": _column(self.rotor_speed_max_rad_s / _sqrt(self.thrust_max_n)),
            "climb_ratio_per_speed": momentum_coef,
            "inflow_sigma_ratio": _column(self.rotor_sigma_a / (4.0 * lambda_h)),
            "rotor_drag_col": _column(self.rotor_drag_kg_rad),
            "vrs_depth_col": _column(self.vrs_depth),
            # the inflow term: sigma a > 0, or a descent/inflow model beyond the axial momentum one
            "rotor_inflow_on": not _is_zero(self.rotor_sigma_a) or self.rotor_descent_model != "momentum"
            or self.rotor_inflow_model != "axial",
            "wing_cd0_on": not _is_zero(self.wing_cd0_per_area),
            "rotor_drag_on": not _is_zero(self.rotor_drag_kg_rad),
            "battery_on": self.battery_sag_per_j > 0,
            # ideal induced power f^1.5 / sqrt(2 rho A) (momentum theory, hover) / overall efficiency
            "induced_power_coef": 1.0 / (momentum_coef * self.propulsive_efficiency),
            "lag_decay": tuple(_column(_exp(-t / tau)) for t in times),
            # (1 / h) int_{t_2i}^{t_2i+2} exp(-t / tau) dt = tau / h (E(t_2i) - E(t_2i+2))
            "lag_mean": tuple(
                _column(tau / h * (_exp(-times[2 * i] / tau) - _exp(-times[2 * i + 2] / tau)))
                for i in range(self.substeps)
            ),
            "servo_travel": tuple(rate * t for t in times),
            "servo_half_inv_rate": 0.5 / rate,
        }
        derived["rotor_aero_on"] = derived["rotor_inflow_on"] or derived["rotor_drag_on"]
        derived["differential_on"] = differential
        derived["wing_half_area_m2"] = 0.5 * self.wing_area_m2 if differential else None  # exact halving
        derived["wing_right_centroid_b"] = (
            self.wing_left_centroid_b * self.wing_left_centroid_b.new_tensor((1.0, -1.0, 1.0)) if differential else None
        )
        if differential:  # openings (N, 2): per-env servo factors as columns (N, 1) that broadcast over both wings
            derived["servo_travel"] = tuple(_column(x) for x in derived["servo_travel"])
            derived["servo_half_inv_rate"] = _column(derived["servo_half_inv_rate"])
        for name, value in derived.items():
            object.__setattr__(self, name, value)

    @staticmethod
    def from_config(cfg: FlightConfig, *, device=None, dtype=torch.float32) -> DynamicsParams:
        from flysquirrel.sim.wing import membrane_table  # the linkage runs once, here

        v, aero = cfg.vehicle, cfg.aero
        table = membrane_table(cfg.wing)

        def t(x):
            return torch.as_tensor(x, device=device, dtype=dtype)

        motor_pos = (
            (v.arm_pitch_front_m, -v.arm_roll_front_m, 0.0),  # 1 front-left
            (-v.arm_pitch_rear_m, -v.arm_roll_rear_m, 0.0),  # 2 rear-left
            (-v.arm_pitch_rear_m, v.arm_roll_rear_m, 0.0),  # 3 rear-right
            (v.arm_pitch_front_m, v.arm_roll_front_m, 0.0),  # 4 front-right
        )
        ideal_servo = cfg.servo.model == "ideal"
        return DynamicsParams(
            mass_kg=v.mass_kg,
            gravity_m_s2=v.gravity_m_s2,
            inertia_kg_m2=t(v.inertia_kg_m2),
            motor_pos_b=t(motor_pos),
            rotor_spin=t(ROTOR_SPIN),
            torque_per_thrust_m=v.torque_per_thrust_m,
            rotor_inertia_kg_m2=v.rotor_inertia_kg_m2,
            rotor_speed_max_rad_s=v.rotor_speed_max_rad_s,
            thrust_max_n=v.thrust_max_n,
            motor_tau_s=v.motor_tau_s,
            body_drag_cda_m2=v.body_drag_cda_m2,
            air_density_kg_m3=aero.air_density_kg_m3,
            # the paper's CoG retreat read as the membranes' (scaled by their mass share) or the vehicle's own
            cog_shift_m=-(v.wing_mass_kg / v.mass_kg if v.wing_cog_reading == "membrane" else 1.0) * v.wing_cog_shift_m,
            wing_area_m2=t(table.area_m2 * aero.area_factor),
            wing_centroid_b=t(table.centroid_b_m),
            servo_delay_steps=0 if ideal_servo else round(cfg.servo.delay_s * cfg.sim.control_hz),
            servo_rate_per_s=IDEAL_SERVO_RATE_PER_S if ideal_servo else
            cfg.servo.rate_limit_rad_s / cfg.wing.servo_range_rad,
            wing_area_scale=1.0,
            control_dt_s=cfg.sim.control_dt_s,
            substeps=cfg.sim.substeps,
            integrator=cfg.sim.integrator,
            rotor_radius_m=v.rotor_radius_m,
            rotor_sigma_a=v.rotor_sigma_a,
            rotor_drag_kg_rad=v.rotor_drag_kg_rad,
            # C_D0 A_geo = (C_D0 / area factor) A_eff: no second table (area factor 0 = no wing at all)
            wing_cd0_per_area=aero.wing_cd0 / aero.area_factor if aero.area_factor > 0 else 0.0,
            wing_normal_coef_max=aero.wing_normal_coef_max,
            battery_sag_per_j=v.battery_sag_per_kj / 1000.0,
            propulsive_efficiency=v.propulsive_efficiency,
            wings=cfg.servo.wings,
            wing_left_centroid_b=t(table.left_centroid_b_m),
            wing_half_mass_ratio=0.5 * v.wing_mass_kg / v.mass_kg,
            rotor_inflow_model=v.inflow_model,
            rotor_descent_model=v.descent_model,
            vrs_depth=v.vrs_depth,
        )


@dataclass
class VehicleParams:
    """The vehicle parameters that vary per env and episode, (N,) each, as the env's state: written by mask
    at reset (`torch.where(mask, new, old)`) and handed to the step as an input, so the step is built (and
    compiled) once whatever the task (`sim.flight.build_step_fn`)."""

    mass_kg: Tensor  # (N,) simulated mass, kg (the controller keeps the nominal one, FlightModel.ctrl)
    servo_rate_per_s: Tensor  # (N,) max opening change per second, 1/s

    def apply(self, dyn: DynamicsParams) -> DynamicsParams:
        """dyn with these per-env values (its derived fields follow, `__post_init__`)."""
        return dataclasses.replace(dyn, mass_kg=self.mass_kg, servo_rate_per_s=self.servo_rate_per_s)

    @staticmethod
    def scaled(dyn: DynamicsParams, mass_scale: Tensor, servo_rate_scale: Tensor) -> VehicleParams:
        """The nominal mass and servo rate of dyn times per-env scales (N,)."""
        return VehicleParams(mass_kg=dyn.mass_kg * mass_scale, servo_rate_per_s=dyn.servo_rate_per_s * servo_rate_scale)


def _is_zero(x: Scalar) -> bool:
    return bool((x == 0).all()) if isinstance(x, Tensor) else x == 0
