"""The physical range of every numeric config field, in one table, and the check every config runs.

Each config's `__post_init__` ends with `check_ranges(self)`: every number of its fields (each element of a
tuple too) must be finite and inside [lo, hi] of its entry here, else a one-line ConfigError naming the field,
the value (shortened) and the range. The ranges are wide (what any drone of this kind, on any planet we could
fly it on, might have) and only keep out what would end in a non-finite state, an endless loop or an
allocation beyond any machine: air density 1e30, a mass of 1e-30 kg, a servo of 1e-300 deg/s. The specific
checks of each config (orderings such as wing_mass_kg < mass_kg, linkage assembly) stay in its __post_init__.

A new numeric field is one line here: "Class.field": (lo, hi, "unit"). tests/test_validation.py fails for a
numeric field without a line.
"""

from __future__ import annotations

import dataclasses
import math

from flysquirrel.errors import ConfigError

INF = math.inf
SEED = (0, 2**63 - 1, "")
FRACTION = (0.0, 1.0, "")
COUNT = (1, 10**8, "")

RANGES: dict[str, tuple[float, float, str]] = {
    # -- flight.VehicleConfig (paper Table I; a 50 g micro drone to a 20 kg one)
    "VehicleConfig.mass_kg": (0.05, 20.0, "kg"),
    "VehicleConfig.wing_mass_kg": (0.0, 5.0, "kg"),
    "VehicleConfig.inertia_kg_m2": (1e-6, 10.0, "kg m^2"),
    "VehicleConfig.arm_roll_front_m": (0.01, 2.0, "m"),
    "VehicleConfig.arm_roll_rear_m": (0.01, 2.0, "m"),
    "VehicleConfig.arm_pitch_front_m": (0.01, 2.0, "m"),
    "VehicleConfig.arm_pitch_rear_m": (0.01, 2.0, "m"),
    "VehicleConfig.torque_per_thrust_m": (0.0, 0.5, "m"),
    "VehicleConfig.rotor_inertia_kg_m2": (0.0, 0.01, "kg m^2"),
    "VehicleConfig.rotor_speed_max_rad_s": (10.0, 1e5, "rad/s"),
    "VehicleConfig.thrust_max_n": (0.01, 500.0, "N"),
    "VehicleConfig.thrust_min_ratio": FRACTION,
    "VehicleConfig.motor_tau_s": (1e-4, 1.0, "s"),
    "VehicleConfig.body_drag_cda_m2": (0.0, 1.0, "m^2"),
    "VehicleConfig.wing_cog_shift_m": (-0.5, 0.5, "m"),
    "VehicleConfig.gravity_m_s2": (0.1, 100.0, "m/s^2"),
    "VehicleConfig.rotor_radius_m": (0.005, 1.0, "m"),
    "VehicleConfig.rotor_sigma_a": (0.0, 10.0, "1/rad"),
    "VehicleConfig.rotor_drag_kg_rad": (0.0, 0.01, "kg/rad"),
    "VehicleConfig.battery_sag_per_kj": (0.0, 1.0, "1/kJ"),
    "VehicleConfig.propulsive_efficiency": (0.01, 1.0, ""),
    # the prop-derived rotor and the descent model (issue 17; 4-5 inch props C_T 0.09-0.15, 4S 12.8-16.8 V)
    "VehicleConfig.prop_thrust_coef": (0.01, 0.5, ""),
    "VehicleConfig.prop_torque_coef": (0.001, 0.1, ""),
    "VehicleConfig.motor_kv_rpm_per_v": (100.0, 20000.0, "rpm/V"),
    "VehicleConfig.battery_voltage_v": (1.0, 60.0, "V"),
    "VehicleConfig.motor_loaded_speed_ratio": (0.1, 1.0, ""),
    "VehicleConfig.vrs_depth": (0.0, 0.99, ""),
    # -- flight.ServoConfig
    "ServoConfig.rate_limit_deg_s": (1.0, 1e5, "deg/s"),
    "ServoConfig.delay_s": (0.0, 1.0, "s"),
    # -- flight.WingGeometry (points and lengths within a 2 m drone; angles within one turn either way)
    "WingGeometry.servo_folded_deg": (-360.0, 360.0, "deg"),
    "WingGeometry.servo_open_deg": (-360.0, 360.0, "deg"),
    "WingGeometry.front_motor_m": (-1.0, 1.0, "m"),
    "WingGeometry.rear_motor_m": (-1.0, 1.0, "m"),
    "WingGeometry.envelope_m": (0.01, 2.0, "m"),
    "WingGeometry.servo_shaft_m": (-1.0, 1.0, "m"),
    "WingGeometry.ground_link_deg": (-360.0, 360.0, "deg"),
    "WingGeometry.r1_m": (1e-4, 1.0, "m"),
    "WingGeometry.r2_m": (1e-4, 1.0, "m"),
    "WingGeometry.r3_m": (1e-4, 1.0, "m"),
    "WingGeometry.r4_m": (1e-4, 1.0, "m"),
    "WingGeometry.fourbar_sigma": (-1, 1, ""),
    "WingGeometry.front_crank_m": (1e-4, 1.0, "m"),
    "WingGeometry.front_crank_offset_deg": (-360.0, 360.0, "deg"),
    "WingGeometry.front_rod_m": (1e-4, 1.0, "m"),
    "WingGeometry.front_slider_sigma": (-1, 1, ""),
    "WingGeometry.rear_crank_m": (1e-4, 1.0, "m"),
    "WingGeometry.rear_crank_offset_deg": (-360.0, 360.0, "deg"),
    "WingGeometry.rear_rod_m": (1e-4, 1.0, "m"),
    "WingGeometry.rear_slider_sigma": (-1, 1, ""),
    "WingGeometry.front_finger_m": (-1.0, 1.0, "m"),
    "WingGeometry.rear_finger_m": (-1.0, 1.0, "m"),
    "WingGeometry.front_root_m": (1e-4, 1.0, "m"),
    "WingGeometry.front_hem_m": (1e-4, 1.0, "m"),
    "WingGeometry.tail_clamp_m": (-1.0, 1.0, "m"),
    "WingGeometry.side_clamp_m": (-1.0, 1.0, "m"),
    "WingGeometry.membrane_z_m": (-0.5, 0.5, "m"),
    # -- flight.AeroConfig (air: Mars' 0.02 to 10x sea level)
    "AeroConfig.air_density_kg_m3": (0.01, 20.0, "kg/m^3"),
    "AeroConfig.area_factor": (0.0, 10.0, ""),
    "AeroConfig.coef_scale_range": (0.0, 10.0, ""),
    "AeroConfig.wing_cd0": (0.0, 2.0, ""),
    "AeroConfig.wing_normal_coef_max": (0.0, 2.0, ""),
    # -- flight.ControlConfig
    "ControlConfig.roll_gains": (1e-3, 1e4, "1/s"),
    "ControlConfig.pitch_gains": (1e-3, 1e4, "1/s"),
    "ControlConfig.yaw_gains": (1e-3, 1e4, "1/s"),
    "ControlConfig.integral_limit_rad_s": (0.0, 100.0, "rad s"),
    "ControlConfig.tuned_phase_margin_deg": (10.0, 80.0, "deg"),
    "ControlConfig.gain_scale": (0.1, 10.0, ""),
    # -- flight.TrajectoryConfig (the CLI also checks the reference family's valid range, config/limits.py)
    "TrajectoryConfig.duration_s": (0.01, 60.0, "s"),
    "TrajectoryConfig.accel_pitch_deg": (-89.0, 0.0, "deg"),
    "TrajectoryConfig.decel_pitch_deg": (0.0, 89.0, "deg"),
    "TrajectoryConfig.accel_rise_fraction": FRACTION,
    "TrajectoryConfig.decel_rise_fraction": FRACTION,
    "TrajectoryConfig.rest_s": (0.0, 60.0, "s"),
    # -- flight.SimConfig
    "SimConfig.control_hz": (1.0, 1e5, "Hz"),
    "SimConfig.substeps": (1, 1000, ""),
    # -- task.RewardConfig, ManeuverConfig, EnvConfig
    "RewardConfig.speed_at_b": (-1e6, 1e6, ""),
    "RewardConfig.speed_decrease": (-1e6, 1e6, ""),
    "RewardConfig.action_rate": (-1e6, 1e6, ""),
    "ManeuverConfig.duration_range_s": (0.5, 5.0, "s"),
    "ManeuverConfig.duration_steps": (1, 10_000, ""),
    "ManeuverConfig.decel_pitch_range_deg": (1.0, 88.0, "deg"),
    "ManeuverConfig.decel_pitch_steps": (1, 10_000, ""),
    "ManeuverConfig.gust_peak_max_m_s": (0.0, 50.0, "m/s"),
    "ManeuverConfig.mass_scale_range": (0.1, 10.0, ""),
    "ManeuverConfig.servo_rate_scale_range": (0.05, 20.0, ""),
    "EnvConfig.num_envs": COUNT,
    "EnvConfig.durations_s": (0.01, 60.0, "s"),
    "EnvConfig.coef_repeat": COUNT,
    "EnvConfig.wind_w": (-50.0, 50.0, "m/s"),
    "EnvConfig.gust_peak_m_s": (-50.0, 50.0, "m/s"),
    "EnvConfig.history": (1, 1000, ""),
    "EnvConfig.max_episode_steps": (1, 10**9, ""),
    # -- learn.VaeConfig, PretrainConfig, TrainConfig, TriggerConfig
    "VaeConfig.d_model": (1, 65_536, ""),
    "VaeConfig.ff": (1, 1_048_576, ""),
    "VaeConfig.heads": (1, 1024, ""),
    "VaeConfig.layers": (1, 1024, ""),
    "VaeConfig.dropout": FRACTION,
    "VaeConfig.latent": (1, 65_536, ""),
    "VaeConfig.kl_weight": (0.0, 1e6, ""),
    "PretrainConfig.lr": (0.0, 10.0, ""),
    "PretrainConfig.warmup_steps": (0, 10**9, ""),
    "PretrainConfig.lr_final_ratio": (0.0, 1e3, ""),
    "PretrainConfig.batch_size": COUNT,
    "PretrainConfig.epochs": (0, 10**7, ""),
    "PretrainConfig.weight_decay": (0.0, 1e3, ""),
    "PretrainConfig.val_per_duration": (0, 10**6, ""),
    "PretrainConfig.seed": SEED,
    "PretrainConfig.eval_every": (1, 10**7, ""),
    "PretrainConfig.target_val_mse": (0.0, 1e6, ""),
    "PretrainConfig.prev_action_noise": (0.0, 10.0, ""),
    "PretrainConfig.onset_weight": (0.0, 1e6, ""),
    "PretrainConfig.onset_threshold": (0.0, 1.0, ""),
    "TrainConfig.duration_s": (0.5, 5.0, "s"),
    "TrainConfig.num_envs": COUNT,
    "TrainConfig.steps_per_env": (1, 10**6, ""),
    "TrainConfig.iterations": (0, 10**8, ""),
    "TrainConfig.minibatch_size": COUNT,
    "TrainConfig.epochs": (1, 10**4, ""),
    "TrainConfig.learning_rate": (0.0, 10.0, ""),
    "TrainConfig.desired_kl": (0.0, 1e3, ""),
    "TrainConfig.value_loss_coef": (0.0, 1e6, ""),
    "TrainConfig.gamma": FRACTION,
    "TrainConfig.lam": FRACTION,
    "TrainConfig.clip_param": (0.0, 100.0, ""),
    "TrainConfig.entropy_coef": (-1e3, 1e3, ""),
    "TrainConfig.hidden_dims": (1, 65_536, ""),
    "TrainConfig.init_std": (0.0, 100.0, ""),
    "TrainConfig.init_std_residual": (0.0, 100.0, ""),
    "TrainConfig.init_std_naive": (0.0, 100.0, ""),
    "TrainConfig.noise_correlation_steps": (0.0, 1e6, "steps"),
    "TrainConfig.c_aux": (0.0, 100.0, ""),
    "TrainConfig.critic_warmup_iterations": (0, 10**8, ""),
    "TrainConfig.max_episode_steps": (1, 10**9, ""),
    "TrainConfig.save_interval": (1, 10**8, ""),
    "TrainConfig.eval_every": (0, 10**8, ""),
    "TrainConfig.eval_episodes": (0, 10**8, ""),
    "TrainConfig.seed": SEED,
    "TriggerConfig.episodes": COUNT,
    "TriggerConfig.validation_episodes": COUNT,
    "TriggerConfig.window_s": (-60.0, 60.0, "s"),
    "TriggerConfig.generations": (0, 10**7, ""),
    "TriggerConfig.popsize": (1, 10**6, ""),
    "TriggerConfig.seed": SEED,
    # -- demos.PilotConfig, AugmentConfig
    "PilotConfig.reaction_delay_s": (0.0, 10.0, "s"),
    "PilotConfig.reaction_delay_std_s": (0.0, 10.0, "s"),
    "PilotConfig.anticipation_s": (-10.0, 10.0, "s"),
    "PilotConfig.anticipation_std_s": (0.0, 10.0, "s"),
    "PilotConfig.slew_time_s": (0.0, 10.0, "s"),
    "PilotConfig.slew_time_std_s": (0.0, 10.0, "s"),
    "PilotConfig.hold_open": FRACTION,
    "PilotConfig.hold_open_std": (0.0, 1.0, ""),
    "PilotConfig.fold_hesitation_s": (0.0, 10.0, "s"),
    "PilotConfig.fold_hesitation_std_s": (0.0, 10.0, "s"),
    "PilotConfig.seed": SEED,
    "AugmentConfig.copies": (0, 10**6, ""),
    "AugmentConfig.sigma_pos_m": (0.0, 1.0, "m"),
    "AugmentConfig.sigma_att_rad": (0.0, math.pi, "rad"),
    "AugmentConfig.lowpass_hz": (1e-3, 1e5, "Hz"),
    "AugmentConfig.lowpass_order": (1, 32, ""),
    "AugmentConfig.seed": SEED,
    "AugmentConfig.fps": (1.0, 1e5, "Hz"),
    # -- presets.Preset
    "Preset.copies": (0, 10**6, ""),
    "Preset.episodes": COUNT,
    "Preset.experiment_episodes": COUNT,
    "Preset.seeds": (1, 10**4, ""),
    "Preset.oracle_episodes": COUNT,
    "Preset.oracle_coarse": (1, 10**4, ""),
    "Preset.unseen_durations_s": (0.01, 60.0, "s"),
    "Preset.ensemble_members": (1, 10**4, ""),
    "Preset.ensemble_episodes": COUNT,
    "Preset.variant_durations_s": (0.01, 60.0, "s"),
    "Preset.video_fps": (0, 1000, "Hz"),
}
"""'Class.field' -> (lo, hi, unit): the closed interval every number of the field must lie in."""

SECTIONS = {"VehicleConfig": "vehicle", "ServoConfig": "servo", "WingGeometry": "wing", "AeroConfig": "aero",
            "ControlConfig": "control", "TrajectoryConfig": "trajectory", "SimConfig": "sim", "RewardConfig": "reward",
            "ManeuverConfig": "maneuvers", "EnvConfig": "env", "VaeConfig": "model", "PretrainConfig": "pretrain",
            "TrainConfig": "train", "TriggerConfig": "trigger", "PilotConfig": "pilot", "AugmentConfig": "augment",
            "Preset": "preset"}
"""How a config is named in messages (the key of its section in a config file)."""


def short(value: object, limit: int = 40) -> str:
    """repr(value), cut to `limit` characters: a message never formats an unbounded value."""
    if isinstance(value, int) and value.bit_length() > 128:
        return f"an integer of {value.bit_length()} bits"  # repr of a huge int is slow, or refused
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def check_ranges(cfg: object) -> None:
    """Every number of `cfg`'s fields finite and inside its RANGES entry (fields without one: finite)."""
    cls = type(cfg).__name__
    section = SECTIONS.get(cls, cls)
    for f in dataclasses.fields(cfg):  # type: ignore[arg-type]
        value = getattr(cfg, f.name)
        items = value if isinstance(value, tuple) else (value,)
        lo, hi, unit = RANGES.get(f"{cls}.{f.name}", (-INF, INF, ""))
        for i, v in enumerate(items):
            if not is_number(v):
                continue
            name = f"{section}.{f.name}" + (f"[{i}]" if isinstance(value, tuple) else "")
            span = f"[{lo:g}, {hi:g}]{' ' + unit if unit else ''}"
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"{name} = {short(v)} is not a finite number; set a value in {span}")
            if not lo <= v <= hi:
                raise ConfigError(f"{name} = {short(v)} is outside its physical range {span}; set a value in it")
