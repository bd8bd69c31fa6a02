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
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import FlightConfig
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
"""The calibrated fields of `FlightConfig`, as `section.field`, in the order of every parameter vector."""
CELLS = tuple(f"nominal T={t}" for t in DURATIONS_S) + tuple(f"gain T={t}" for t in DURATIONS_S)
"""Names of the six cells, in the order of `simulate_cells`' columns."""
DRONES_PER_MEMBER = 2 * len(DURATIONS_S)


def short_name(param: str) -> str:
    """'vehicle.thrust_max_n' -> 'thrust_max_n'."""
    return param.split(".", 1)[1]


def apply_params(flight: FlightConfig, params: Mapping[str, float]) -> FlightConfig:
    """The flight config with the calibrated fields set from `params` ({'vehicle.thrust_max_n': 4.1, ...};
    the short names 'thrust_max_n' work too). Unknown names raise ConfigError."""
    sections: dict[str, dict[str, float]] = {}
    for name, value in params.items():
        full = name if "." in name else next((p for p in PARAMS if short_name(p) == name), name)
        section, _, field = full.partition(".")
        if full not in PARAMS:
            raise ConfigError(f"unknown calibrated parameter {name!r}; use one of {', '.join(PARAMS)}")
        sections.setdefault(section, {})[field] = float(value)
    return dataclasses.replace(
        flight, **{s: dataclasses.replace(getattr(flight, s), **fields) for s, fields in sections.items()}
    )


def ensemble_model(model: FlightModel, flight: FlightConfig, theta: np.ndarray, repeat: int) -> FlightModel:
    """`model` (built from `flight`) with per-env parameters: env i gets row i // repeat of theta (P, len(PARAMS)).

    Only what the parameters change becomes per-env: thrust (the motors' ceiling and the controller's
    clipping limits, f_min = ratio x f_max), motor lag, body C_d A, rotor drag k_H, inflow sigma a, and the
    wing: the area factor as `wing_area_scale` = f / f_config on the effective-area table, the membrane's
    C_D0 per effective area as C_D0 / f (dynamics: C_D0 A_geo = (C_D0 / f) A_eff). With `control.design`
    'tuned' the controller's motor-lag compensation stays the one `model` was built with (designed for the
    base config's tau, i.e. the identified lag), while each member's motors have their own tau: a controller
    tuned for the nominal plant flying the perturbed ones."""
    theta = np.asarray(theta, dtype=np.float64)
    if theta.ndim != 2 or theta.shape[1] != len(PARAMS):
        raise ConfigError(f"theta must be (P, {len(PARAMS)}) in the order {PARAMS}, got shape {theta.shape}")
    like = model.pitch_ref

    def col(name: str) -> np.ndarray:
        return theta[:, PARAMS.index(name)]

    def per_env(values: np.ndarray) -> Tensor:
        return torch.as_tensor(values, dtype=torch.float64).repeat_interleave(repeat).to(like)

    area_factor = col("aero.area_factor")
    if flight.aero.area_factor <= 0:
        raise ConfigError("the base flight config needs aero.area_factor > 0 (the effective-area table is scaled)")
    if (area_factor <= 0).any():
        raise ConfigError("aero.area_factor must be > 0 in every parameter set")
    thrust = col("vehicle.thrust_max_n")
    dyn = dataclasses.replace(
        model.dyn,
        thrust_max_n=per_env(thrust),
        motor_tau_s=per_env(col("vehicle.motor_tau_s")),
        body_drag_cda_m2=per_env(col("vehicle.body_drag_cda_m2")),
        rotor_drag_kg_rad=per_env(col("vehicle.rotor_drag_kg_rad")),
        rotor_sigma_a=per_env(col("vehicle.rotor_sigma_a")),
        wing_area_scale=per_env(area_factor / flight.aero.area_factor),
        wing_cd0_per_area=per_env(col("aero.wing_cd0") / area_factor),
    )
    ratio = flight.vehicle.thrust_min_ratio
    ctrl = dataclasses.replace(model.ctrl, thrust_min_n=per_env(ratio * thrust), thrust_max_n=per_env(thrust))
    return dataclasses.replace(model, dyn=dyn, ctrl=ctrl)


def theta_of(flight: FlightConfig) -> np.ndarray:
    """The calibrated fields of a flight config as a parameter vector (len(PARAMS),)."""
    return np.array([getattr(getattr(flight, p.split(".")[0]), short_name(p)) for p in PARAMS], dtype=np.float64)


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
                 compile: bool = False, steps_per_call: int = multistep.DEFAULT_CHUNK) -> None:
        if batch_members < 1:
            raise ConfigError(f"batch_members must be >= 1, got {batch_members}")
        self.flight = flight
        self.dtype = getattr(torch, flight.sim.dtype)
        self.device = torch.device(flight.sim.device)
        self.model = FlightModel.build(flight, DURATIONS_S, device=self.device, dtype=self.dtype)
        self.batch_members = batch_members
        self.compile = compile
        self.steps_per_call = steps_per_call
        self._compiled: tuple[FlightModel, object] | None = None  # (model whose tensors are loaded, step)
        self.batches = 0
        """Batches flown so far (each batch_members x 6 drones)."""

    def simulate(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """{"cells": (P, 6), "v_B": (P, 6), "v_E": (P, 6)} in m/s for parameter sets theta (P, len(PARAMS));
        v_B, v_E columns in the env order of the module docstring (3 folded, then 3 opened at B)."""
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
        model = ensemble_model(self.model, self.flight, theta, DRONES_PER_MEMBER)
        if self.compile:
            if self._compiled is None:
                self._compiled = (model, self._build(model, compile=True))
            else:
                _load_params(self._compiled[0], model)
            model, step_fn = self._compiled
        else:
            step_fn = self._build(model, compile=False)
        fly = _fly if self.steps_per_call == 1 else _fly_chunks
        v_b, v_e = fly(model, step_fn, len(theta) * DRONES_PER_MEMBER, self.dtype, self.device)
        self.batches += 1
        return v_b.reshape(-1, DRONES_PER_MEMBER)[:p], v_e.reshape(-1, DRONES_PER_MEMBER)[:p]

    def _build(self, model: FlightModel, *, compile: bool):
        if self.steps_per_call == 1:
            return build_step_fn(model, compile=compile)
        return multistep.build_speed_fn(model, steps=self.steps_per_call, compile=compile)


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


def _fly(model: FlightModel, step_fn, n: int, dtype, device) -> tuple[np.ndarray, np.ndarray]:
    """v_B, v_E (n,) of the module docstring's layout, as float64 numpy."""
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
        wing_cmd = ((fs.step >= step_at_b) & opens).to(dtype)  # 0 until t_B, then 1 for the opening drones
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
