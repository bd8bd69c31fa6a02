"""The six Table III cells of many parameter sets in one batch of the simulator.

A parameter set ("member") fixes the calibrated fields of the flight config (`PARAMS`). Every member
flies the paper's three references (T = 2.0, 2.3, 2.6 s) twice, wings always folded and wings opened
at t_B, with nominal flat-plate coefficients (k_L = k_D = 1): 6 drones per member, env
i = 6 p + j flies member p, j < 3 folded with duration j, j >= 3 opened at B with duration j - 3.
The members differ only in per-env physical parameters (`DynamicsParams` and the controller's thrust
limits, via `dataclasses.replace`, as `reality_gap.gap_model`); the flight is deterministic, so a
member's six numbers are a function of its parameters alone.

    cells (P, 6) = [nominal(2.0), nominal(2.3), nominal(2.6), gain(2.0), gain(2.3), gain(2.6)]
    nominal = v_B - v_E folded;  gain = (v_B - v_E opened at B) - nominal   (m/s)

v_B is the forward speed (world x) at the first step at or after t_B and v_E the speed at the end of
the episode (phases 1-4 and the 0.5 s rest), exactly as `rollout.fly_episode` measures them.

Two parameter sets (`MODEL_PARAMS`): 'v2' (`PARAMS`, the committed posterior) and 'v3' (`PARAMS_V3`, issue
17): the prop's thrust coefficient instead of the thrust (f_max = C_T rho n^2 D^4 at the base config's
loaded rotor speed, `config.flight.prop_thrust_n`), the roll/pitch gain scale, the vortex-ring depth, and
the residual column's stand-in as an open-loop opening schedule per T: the opening drones command
level L_T from t_B + delay_T on (`SCHEDULE_PARAMS`, nuisance parameters; delay 0 and level 1 is v2's
"opened fully at B"). The command ramps over the one control step in which t_B + delay falls, so the
cells are continuous in the delay.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import FlightConfig
from flysquirrel.config.flight import prop_thrust_n
from flysquirrel.errors import ConfigError
from flysquirrel.paper import DURATIONS_S
from flysquirrel.sim import multistep
from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn

PARAMS = (
    "vehicle.thrust_max_n",
    "vehicle.motor_tau_s",
    "vehicle.body_drag_cda_m2",
    "vehicle.rotor_drag_kg_rad",
    "vehicle.rotor_sigma_a",
    "aero.area_factor",
    "aero.wing_cd0",
)
"""The calibrated fields of `FlightConfig` (v2), as `section.field`, in the order of every parameter vector."""
SCHEDULE_PARAMS = tuple(f"schedule.delay_s_T{t}" for t in DURATIONS_S) + tuple(
    f"schedule.level_T{t}" for t in DURATIONS_S)
"""v3's opening schedule per duration: delay after t_B (s) and opening level (0-1); not config fields."""
PARAMS_V3 = (
    "vehicle.prop_thrust_coef",
    "vehicle.motor_tau_s",
    "vehicle.body_drag_cda_m2",
    "control.gain_scale",
    "vehicle.vrs_depth",
    "aero.area_factor",
) + SCHEDULE_PARAMS
"""v3 (issue 17): the physical parameters, then the schedule's nuisance parameters."""
MODEL_PARAMS = {"v2": PARAMS, "v3": PARAMS_V3}
"""The parameter vector of each calibration model."""
CELLS = tuple(f"nominal T={t}" for t in DURATIONS_S) + tuple(f"gain T={t}" for t in DURATIONS_S)
"""Names of the six cells, in the order of `simulate_cells`' columns."""
DRONES_PER_MEMBER = 2 * len(DURATIONS_S)


def short_name(param: str) -> str:
    """'vehicle.thrust_max_n' -> 'thrust_max_n'."""
    return param.split(".", 1)[1]


_CONFIG_PARAMS = tuple(dict.fromkeys(p for p in PARAMS + PARAMS_V3 if not p.startswith("schedule.")))


def apply_params(flight: FlightConfig, params: Mapping[str, float]) -> FlightConfig:
    """The flight config with the calibrated fields set from `params` ({'vehicle.thrust_max_n': 4.1, ...};
    the short names 'thrust_max_n' work too; v3's schedule entries are not config fields and are skipped).
    Unknown names raise ConfigError."""
    sections: dict[str, dict[str, float]] = {}
    for name, value in params.items():
        full = name if "." in name else next((p for p in _CONFIG_PARAMS if short_name(p) == name), name)
        if full in SCHEDULE_PARAMS:
            continue
        section, _, field = full.partition(".")
        if full not in _CONFIG_PARAMS:
            raise ConfigError(f"unknown calibrated parameter {name!r}; use one of {', '.join(_CONFIG_PARAMS)}")
        sections.setdefault(section, {})[field] = float(value)
    return dataclasses.replace(
        flight, **{s: dataclasses.replace(getattr(flight, s), **fields) for s, fields in sections.items()}
    )


def ensemble_model(model: FlightModel, flight: FlightConfig, theta: np.ndarray, repeat: int,
                   params: tuple[str, ...] = PARAMS) -> FlightModel:
    """`model` (built from `flight`) with per-env parameters: env i gets row i // repeat of theta (P, len(params)).

    Only what the parameters change becomes per-env: thrust (the motors' ceiling and the controller's
    clipping limits, f_min = ratio x f_max; v3: from the prop's C_T at the base config's loaded rotor speed),
    motor lag, body C_d A, rotor drag k_H, inflow sigma a, the vortex-ring depth, the roll/pitch gain scale,
    and the wing: the area factor as `wing_area_scale` = f / f_config on the effective-area table, the
    membrane's C_D0 per effective area as C_D0 / f (dynamics: C_D0 A_geo = (C_D0 / f) A_eff). v3's schedule
    columns are not physics and are ignored here. With `control.design` 'tuned' the controller's motor-lag
    compensation stays the one `model` was built with (designed for the base config's tau, i.e. the
    identified lag), while each member's motors have their own tau: a controller tuned for the nominal plant
    flying the perturbed ones."""
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim != 2 or theta.shape[1] != len(params):
        raise ConfigError(f"theta must be (P, {len(params)}) in the order {params}, got shape {theta.shape}")
    like = model.pitch_ref

    def col(name: str) -> np.ndarray:
        return theta[:, params.index(name)]

    def per_env(values: np.ndarray) -> Tensor:
        return torch.as_tensor(values, dtype=torch.float64).repeat_interleave(repeat).to(like)

    dyn: dict[str, Tensor] = {}
    if "aero.area_factor" in params:
        area_factor = col("aero.area_factor")
        if flight.aero.area_factor <= 0:
            raise ConfigError("the base flight config needs aero.area_factor > 0 (the effective-area table is scaled)")
        if (area_factor <= 0).any():
            raise ConfigError("aero.area_factor must be > 0 in every parameter set")
        cd0 = col("aero.wing_cd0") if "aero.wing_cd0" in params else flight.aero.wing_cd0
        dyn["wing_area_scale"] = per_env(area_factor / flight.aero.area_factor)
        dyn["wing_cd0_per_area"] = per_env(cd0 / area_factor)
    thrust = None
    if "vehicle.thrust_max_n" in params:
        thrust = col("vehicle.thrust_max_n")
    elif "vehicle.prop_thrust_coef" in params:
        v = flight.vehicle
        if v.rotor_model != "prop":
            raise ConfigError("vehicle.prop_thrust_coef is calibrated on a base config with vehicle.rotor_model "
                              "'prop' (e.g. config.flight.plausible_drone())")
        thrust = prop_thrust_n(thrust_coef=col("vehicle.prop_thrust_coef"), rotor_radius_m=v.rotor_radius_m,
                               rotor_speed_rad_s=v.rotor_speed_max_rad_s,
                               air_density_kg_m3=flight.aero.air_density_kg_m3)
    if thrust is not None:
        dyn["thrust_max_n"] = per_env(thrust)
    for name, field in (("vehicle.motor_tau_s", "motor_tau_s"), ("vehicle.body_drag_cda_m2", "body_drag_cda_m2"),
                        ("vehicle.rotor_drag_kg_rad", "rotor_drag_kg_rad"), ("vehicle.rotor_sigma_a", "rotor_sigma_a"),
                        ("vehicle.vrs_depth", "vrs_depth")):
        if name in params:
            dyn[field] = per_env(col(name))
    if "vehicle.vrs_depth" in params and flight.vehicle.descent_model != "bounded":
        raise ConfigError("vehicle.vrs_depth is calibrated on a base config with vehicle.descent_model 'bounded'")
    # the order of the fields replaced is the v2 order (thrust first): replace computes the same derived values
    order = ("thrust_max_n", "motor_tau_s", "body_drag_cda_m2", "rotor_drag_kg_rad", "rotor_sigma_a",
             "wing_area_scale", "wing_cd0_per_area", "vrs_depth")
    out = dataclasses.replace(model, dyn=dataclasses.replace(model.dyn, **{k: dyn[k] for k in order if k in dyn}))
    ctrl: dict[str, Tensor] = {}
    if thrust is not None:
        ratio = flight.vehicle.thrust_min_ratio
        ctrl |= {"thrust_min_n": per_env(ratio * thrust), "thrust_max_n": per_env(thrust)}
    if "control.gain_scale" in params:
        ctrl["gains"] = _scaled_gains(flight, col("control.gain_scale"), repeat).to(like)
    return dataclasses.replace(out, ctrl=dataclasses.replace(model.ctrl, **ctrl)) if ctrl else out


def _scaled_gains(flight: FlightConfig, scale: np.ndarray, repeat: int) -> Tensor:
    """(N, 3, 3) float64 gains with roll/pitch (c1, c2, lambda) x (k, k, k^2) (ControlConfig.gain_scale), per env."""
    c = flight.control
    base = torch.tensor((c.roll_gains, c.pitch_gains, c.yaw_gains), dtype=torch.float64)  # unscaled
    k = torch.as_tensor(scale, dtype=torch.float64).repeat_interleave(repeat)  # (N,)
    one = torch.ones_like(k)
    row = torch.stack((k, k, k * k), dim=-1)  # (N, 3)
    factor = torch.stack((row, row, torch.stack((one, one, one), dim=-1)), dim=1)  # (N, 3, 3)
    return base * factor


def theta_of(flight: FlightConfig, params: tuple[str, ...] = PARAMS) -> np.ndarray:
    """The calibrated fields of a flight config as a parameter vector (len(params),); v3's schedule entries
    get v2's behaviour (delay 0 s, level 1: opened fully at B)."""
    def value(p: str) -> float:
        if p.startswith("schedule."):
            return 0.0 if ".delay_s_" in p else 1.0
        return getattr(getattr(flight, p.split(".")[0]), short_name(p))

    return np.array([value(p) for p in params], dtype=np.float64)


class CellModel:
    """Simulates the six cells of many members; the reference tables are built once.

    flight: the base config (everything that is not calibrated: geometry, gains, numerics).
    batch_members: members flown at once (fewer are padded with copies of the last one, more fly in
    further batches). compile: torch.compile the step once for this batch size (~1 min on 2 cores, then
    ~3x faster than eager); every later batch loads its parameters into the compiled model's tensors in
    place (`_load_params`), so the compiled step is reused, not rebuilt (a new model would compile anew).
    steps_per_call: control steps per call (`sim.multistep.build_speed_fn`; 1: `build_step_fn`, one per call).
    Eager, every K flies the same numbers bit for bit; compiled, K steps are one graph (the fixed cost of a
    call paid once per K steps: 4.9x faster per batch at K = 8, the cells identical; compiling takes longer
    with K, ~3.5 min at K = 8 on a quiet core, up to 12 min on a loaded machine: README, Speed).
    """

    def __init__(self, flight: FlightConfig = FlightConfig(), *, batch_members: int = 256,
                 compile: bool = False, steps_per_call: int = multistep.DEFAULT_CHUNK,
                 params: tuple[str, ...] = PARAMS) -> None:
        if batch_members < 1:
            raise ConfigError(f"batch_members must be >= 1, got {batch_members}")
        if tuple(params) not in MODEL_PARAMS.values():
            raise ConfigError(f"params must be one of the calibration models' sets {tuple(MODEL_PARAMS)}")
        self.params = tuple(params)
        self.flight = flight
        self.dtype = getattr(torch, flight.sim.dtype)
        self.device = torch.device(flight.sim.device)
        self.model = FlightModel.build(flight, DURATIONS_S, device=self.device, dtype=self.dtype)
        self.batch_members = batch_members
        self.compile = compile
        self.steps_per_call = steps_per_call
        self.chunked = steps_per_call > 1 and self.params == PARAMS
        """K steps per call (`multistep.build_speed_fn`): v2's opening at B; v3's schedule flies one step a call."""
        self._compiled: tuple[FlightModel, object] | None = None  # (model whose tensors are loaded, step)
        self.batches = 0
        """Batches flown so far (each batch_members x 6 drones)."""

    def simulate(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """{"cells": (P, 6), "v_B": (P, 6), "v_E": (P, 6)} in m/s for parameter sets theta (P, len(params));
        v_B, v_E columns in the env order of the module docstring (3 folded, then 3 opened at B or by the
        v3 schedule). The one evaluation entry point of the calibration."""
        theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        b = self.batch_members
        parts = [self._batch(theta[i : i + b]) for i in range(0, len(theta), b)]
        empty = np.zeros((0, DRONES_PER_MEMBER))
        v_b = np.concatenate([p[0] for p in parts]) if parts else empty
        v_e = np.concatenate([p[1] for p in parts]) if parts else empty
        dv = v_b - v_e
        d = len(DURATIONS_S)
        cells = np.concatenate((dv[:, :d], dv[:, d:] - dv[:, :d]), axis=1)
        return {"cells": cells, "v_B": v_b, "v_E": v_e}

    def _batch(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = len(theta)
        if self.compile and p < self.batch_members:  # the compiled step has one batch size: pad
            theta = np.concatenate((theta, np.repeat(theta[-1:], self.batch_members - p, axis=0)))
        model = ensemble_model(self.model, self.flight, theta, DRONES_PER_MEMBER, self.params)
        schedule = self._schedule(theta, model) if self.params != PARAMS else None
        if self.compile:
            if self._compiled is None:
                self._compiled = (model, self._build(model, compile=True))
            else:
                _load_params(self._compiled[0], model)
            model, step_fn = self._compiled
        else:
            step_fn = self._build(model, compile=False)
        n = len(theta) * DRONES_PER_MEMBER
        if self.chunked:
            v_b, v_e = _fly_chunks(model, step_fn, n, self.dtype, self.device)
        else:
            v_b, v_e = _fly(model, step_fn, n, self.dtype, self.device, schedule)
        self.batches += 1
        return v_b.reshape(-1, DRONES_PER_MEMBER)[:p], v_e.reshape(-1, DRONES_PER_MEMBER)[:p]

    def _build(self, model: FlightModel, *, compile: bool):
        if not self.chunked:
            return build_step_fn(model, compile=compile)
        return multistep.build_speed_fn(model, steps=self.steps_per_call, compile=compile)

    def _schedule(self, theta: np.ndarray, model: FlightModel) -> tuple[Tensor, Tensor]:
        """(opening step s_open (n,) in control steps, level (n,)) of every drone: t_B + delay_T for the opening
        drones of member p, duration T (module docstring); the folded drones' entries are never used."""
        d = len(DURATIONS_S)
        k = self.params.index(SCHEDULE_PARAMS[0])
        delay, level = theta[:, k : k + d], theta[:, k + d : k + 2 * d]  # (P, 3) each
        # env order per member: 3 folded (zeros), 3 opening
        zeros = np.zeros_like(delay)
        delay_env = np.concatenate((zeros, delay), axis=1).reshape(-1)
        level_env = np.concatenate((zeros, level), axis=1).reshape(-1)
        like = model.pitch_ref
        dur_idx = torch.arange(len(delay_env), device=like.device) % DRONES_PER_MEMBER % d
        start = model.step_at_b[dur_idx].to(like.dtype) + torch.as_tensor(delay_env / model.dt_s).to(like)
        return start, torch.as_tensor(level_env).to(like)


def _fly_chunks(model: FlightModel, chunk_fn, n: int, dtype, device) -> tuple[np.ndarray, np.ndarray]:
    """`_fly` with a `multistep.build_speed_fn` chunk: the same wing rule as an OpenLoopWings step window."""
    d = len(DURATIONS_S)
    j = torch.arange(n, device=device) % DRONES_PER_MEMBER
    dur_idx = j % d
    step_at_b = model.step_at_b[dur_idx]
    end_step = model.num_steps[dur_idx]
    never = torch.full_like(step_at_b, 2**40)  # a step never reached: no opening (folded drones), no closing
    wings = multistep.OpenLoopWings(open_at=torch.where(j >= d, step_at_b, never), close_at=never, dtype=dtype)
    fs = FlightState.initial(model, dur_idx)
    coef_scale = torch.ones(n, 2, device=device, dtype=dtype)  # k_L = k_D = 1
    wind_w = torch.zeros(n, 3, device=device, dtype=dtype)
    v_b = torch.zeros(n, device=device, dtype=dtype)
    v_e = torch.zeros(n, device=device, dtype=dtype)
    for _ in range(0, int(end_step.max()), chunk_fn.steps):  # steps past an end change neither speed
        fs, v_b, v_e = chunk_fn(fs, v_b, v_e, wings, step_at_b, end_step, coef_scale, wind_w)
    return v_b.double().cpu().numpy(), v_e.double().cpu().numpy()



def _fly(model: FlightModel, step_fn, n: int, dtype, device,
         schedule: tuple[Tensor, Tensor] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """v_B, v_E (n,) of the module docstring's layout, as float64 numpy. schedule: v3's (s_open, level) (n,)
    each: the opening drones command level x clamp(k + 1 - s_open, 0, 1) at step k; None: 1 from t_B on."""
    d = len(DURATIONS_S)
    j = torch.arange(n, device=device) % DRONES_PER_MEMBER
    dur_idx = j % d
    opens = j >= d
    step_at_b = model.step_at_b[dur_idx]
    end_step = model.num_steps[dur_idx]
    fs = FlightState.initial(model, dur_idx)
    coef_scale = torch.ones(n, 2, device=device, dtype=dtype)  # k_L = k_D = 1
    wind_w = torch.zeros(n, 3, device=device, dtype=dtype)
    v_b = torch.zeros(n, device=device, dtype=dtype)
    v_e = torch.zeros(n, device=device, dtype=dtype)
    for _ in range(int(end_step.max())):
        if schedule is None:
            wing_cmd = ((fs.step >= step_at_b) & opens).to(dtype)  # 0 until t_B, then 1 for the opening drones
        else:
            ramp = ((fs.step + 1).to(dtype) - schedule[0]).clamp(0.0, 1.0)
            wing_cmd = torch.where(opens, schedule[1] * ramp, torch.zeros_like(ramp))
        fs, _, _ = step_fn(fs, wing_cmd, coef_scale, wind_w)
        speed = fs.vehicle.vel_w[:, 0]
        v_b = torch.where(fs.step == step_at_b, speed, v_b)
        v_e = torch.where(fs.step == end_step, speed, v_e)
    return v_b.double().cpu().numpy(), v_e.double().cpu().numpy()


def _load_params(dst: FlightModel, src: FlightModel) -> None:
    """Copy src's per-env parameter tensors (and everything derived from them) into dst's, in place.

    dst and src come from `ensemble_model` of the same base model and batch size, so they differ only in
    tensor values; a differing number, flag or shape (e.g. a term switched off by a zero) is an error."""
    for dst_params, src_params in ((dst.dyn, src.dyn), (dst.ctrl, src.ctrl)):
        for f in dataclasses.fields(dst_params):
            a, b = getattr(dst_params, f.name), getattr(src_params, f.name)
            pairs = list(zip(a, b, strict=True)) if isinstance(a, tuple) else [(a, b)]
            for x, y in pairs:
                if isinstance(x, Tensor):
                    if not isinstance(y, Tensor) or x.shape != y.shape:
                        raise ConfigError(f"calibration batch: {f.name} changed its shape; rebuild the CellModel")
                    x.copy_(y)
                elif not callable(x) and x != y:
                    raise ConfigError(f"calibration batch: {f.name} changed from {x!r} to {y!r}; rebuild the CellModel")


def simulate_members(members: Sequence[Mapping[str, float]], flight: FlightConfig = FlightConfig()) -> np.ndarray:
    """The six cells (len(members), 6) of members given as {param: value} dicts (missing fields: flight's)."""
    theta = np.stack([theta_of(apply_params(flight, m)) for m in members])
    return CellModel(flight, batch_members=max(1, len(members))).simulate(theta)["cells"]
