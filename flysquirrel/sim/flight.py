"""The closed loop of one 240 Hz control period: reference -> backstepping -> mixer -> physics.

`FlightModel` bundles what never changes during a run (parameters and reference tables, built once);
`flight_step` is the pure batched step every other stage (env, `fly`, calibration, evaluation) calls.
Each env flies one of the model's reference durations (`dur_idx`), at its own step counter.
`build_step_fn` binds a model to the step, eager or compiled (chosen once, at construction).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.config import FlightConfig, TrajectoryConfig
from flysquirrel.sim.control import ControllerState, ControlParams, control_step
from flysquirrel.sim.dynamics import DynamicsParams, VehicleState, physics_step, rotor_momentum_sum
from flysquirrel.sim.params import VehicleParams
from flysquirrel.sim.rotation import component_major, stack_last
from flysquirrel.sim.trajectory import ReferenceTimes, reference_table


@dataclass(frozen=True)
class FlightModel:
    """Parameters and reference tables, (D, K) for D durations padded to the longest K steps."""

    dyn: DynamicsParams
    ctrl: ControlParams
    durations_s: tuple[float, ...]
    times: tuple[ReferenceTimes, ...]
    pitch_ref: Tensor  # (D, K) rad
    pitch_rate_ref: Tensor  # (D, K) rad/s
    pitch_acc_ref: Tensor  # (D, K) rad/s^2
    force_ref: Tensor  # (D, K) F_x,ref / (m g), dimensionless
    num_steps: Tensor  # (D,) long, control steps of the episode (phases 1-4 and the rest)
    step_at_b: Tensor  # (D,) long, index of the first step at or after t_B (end of acceleration)
    dt_s: float

    @staticmethod
    def build(
        cfg: FlightConfig,
        durations_s: Sequence[float],
        *,
        trajectory: TrajectoryConfig | None = None,
        device=None,
        dtype=torch.float32,
    ) -> FlightModel:
        """The model for the paper's four-phase references of these durations (sim.trajectory)."""
        base = trajectory or TrajectoryConfig()
        weight_n = cfg.vehicle.weight_n
        tables = [
            reference_table(
                dataclasses.replace(base, duration_s=float(d)),
                weight_n=weight_n,
                dt_s=cfg.sim.control_dt_s,
                device=device,
                dtype=dtype,
            )
            for d in durations_s
        ]
        return FlightModel.from_rows(
            cfg,
            durations_s=durations_s,
            times=[t.times for t in tables],
            pitch=[t.pitch for t in tables],
            pitch_rate=[t.pitch_rate for t in tables],
            pitch_acc=[t.pitch_acc for t in tables],
            force_ref=[t.force_x_n / weight_n for t in tables],
            step_at_b=[t.step_at_b for t in tables],
            device=device,
            dtype=dtype,
        )

    @staticmethod
    def from_rows(
        cfg: FlightConfig,
        *,
        durations_s: Sequence[float],
        times: Sequence[ReferenceTimes],
        pitch: Sequence[Tensor],
        pitch_rate: Sequence[Tensor],
        pitch_acc: Sequence[Tensor],
        force_ref: Sequence[Tensor],
        step_at_b: Sequence[int],
        device=None,
        dtype=torch.float32,
    ) -> FlightModel:
        """The model for any references given as rows (K_d,) per reference at the control steps: pitch,
        its rate and acceleration, F_x,ref / (m g); padded with a level, force-free rest to the longest."""
        k_max = max(r.shape[0] for r in pitch) + 1  # +1: the lookup at the final state stays in range

        def pad(rows: Sequence[Tensor]) -> Tensor:
            out = torch.zeros(len(rows), k_max, device=device, dtype=dtype)  # rest: zero force, level
            for i, r in enumerate(rows):
                out[i, : r.shape[0]] = r
            return out

        return FlightModel(
            dyn=DynamicsParams.from_config(cfg, device=device, dtype=dtype),
            ctrl=ControlParams.from_config(cfg.vehicle, cfg.control, device=device, dtype=dtype,
                                            control_dt_s=cfg.sim.control_dt_s),
            durations_s=tuple(float(d) for d in durations_s),
            times=tuple(times),
            pitch_ref=pad(pitch),
            pitch_rate_ref=pad(pitch_rate),
            pitch_acc_ref=pad(pitch_acc),
            force_ref=pad(force_ref),
            num_steps=torch.tensor([r.shape[0] for r in pitch], device=device),
            step_at_b=torch.tensor(list(step_at_b), device=device),
            dt_s=cfg.sim.control_dt_s,
        )


@dataclass
class FlightState:
    """Vehicle and controller state plus each env's position in its reference."""

    vehicle: VehicleState
    ctrl: ControllerState
    step: Tensor  # (N,) long, control steps since the start of the episode
    dur_idx: Tensor  # (N,) long, which reference duration this env flies

    @staticmethod
    def initial(model: FlightModel, dur_idx: Tensor) -> FlightState:
        n = dur_idx.shape[0]
        dtype, device = model.pitch_ref.dtype, model.pitch_ref.device
        return FlightState(
            vehicle=VehicleState.hover(n, model.dyn, device=device, dtype=dtype),
            ctrl=ControllerState.zeros(n, device=device, dtype=dtype),
            step=torch.zeros(n, dtype=torch.long, device=device),
            dur_idx=dur_idx.to(device),
        )


def reference_at(model: FlightModel, step: Tensor, dur_idx: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """(pitch, pitch_rate, pitch_acc, force/(m g)) of each env's reference at its step, (N,) each."""
    num_k = model.pitch_ref.shape[1]
    flat = dur_idx * num_k + step.clamp(max=num_k - 1)  # row-major index into the (D, K) tables
    return tuple(
        table.reshape(-1).index_select(0, flat)
        for table in (model.pitch_ref, model.pitch_rate_ref, model.pitch_acc_ref, model.force_ref)
    )


def flight_step(
    fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor, *, model: FlightModel
) -> tuple[FlightState, Tensor, Tensor]:
    """One control period. wing_cmd (N,) in [0, 1]; coef_scale (N, 2) = (k_L, k_D); wind_w (N, 3) m/s.

    1. reference at the current step (roll and yaw references are zero),
    2. integral backstepping + collective thrust + mixer with clipping (the saturation),
    3. physics: servo, then substeps of motor lag and rigid body.
    Returns the new state, the motor commands (N, 4) N and whether a motor was clipped (N,) bool.
    """
    pitch, pitch_rate, pitch_acc, _ = reference_at(model, fs.step, fs.dur_idx)
    zero = torch.zeros_like(pitch)
    ref_att = stack_last(zero, pitch, zero)
    ref_rate = stack_last(zero, pitch_rate, zero)
    ref_acc = stack_last(zero, pitch_acc, zero)
    v = fs.vehicle
    thrust_cmd, ctrl, diag = control_step(
        v.quat_wb,
        v.ang_vel_b,
        ref_att,
        ref_rate,
        ref_acc,
        fs.ctrl,
        rotor_momentum_sum(v.thrust_n, params=model.dyn),
        params=model.ctrl,
        dt=model.dt_s,
        thrust_n=v.thrust_n,
    )
    vehicle = physics_step(v, thrust_cmd, wing_cmd, coef_scale, wind_w, params=model.dyn)
    return (
        FlightState(vehicle=vehicle, ctrl=ctrl, step=fs.step + 1, dur_idx=fs.dur_idx),
        thrust_cmd,
        diag["saturated"],
    )


StepFn = Callable[..., tuple[FlightState, Tensor, Tensor]]
"""step(fs, wing_cmd, coef_scale, wind_w, vehicle=None) -> (fs, thrust_cmd, saturated): `flight_step` with its model
bound; `vehicle` (sim.params.VehicleParams, (N,) tensors) replaces the model's mass and servo rate per env."""

# Inductor options of the compiled step. The C++ wrapper calls the fused kernel without the Python
# wrapper's per-buffer work: measured -20 % time per step at N = 256 and -3 to -6 % at N = 4096 on
# 2 CPU cores, for ~10 s more compilation.
COMPILE_OPTIONS = {"cpp_wrapper": True}


def build_step_fn(model: FlightModel, *, compile: bool = False) -> StepFn:
    """`flight_step` with the model bound, eager or compiled.

    The per-env vehicle parameters (`vehicle`, sim.params.VehicleParams) are an input of the step, not part
    of the bound model: a task that draws a mass or a servo rate per episode writes them by mask at reset and
    the same step (one compiled graph) flies every draw. vehicle=None flies the model's own parameters.

    compile=True: torch.compile (inductor, one graph, static shapes) fuses the whole control period
    into vectorized C++ loops over the envs, ~3x faster than eager at N = 4096 on a CPU (`flysquirrel
    bench sim`). The first call compiles (~20-30 s on 2 cores); a new batch size or dtype compiles
    again. The kernels are specialized to exact strides, so every input is handed over
    component-major (rotation.py, layout): a free re-stride when the memory order already is, a copy
    otherwise, never a silent recompilation because a caller built a tensor row-major.
    """

    def step(fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor,
             vehicle: VehicleParams | None = None):
        bound = model if vehicle is None else dataclasses.replace(model, dyn=vehicle.apply(model.dyn))
        return flight_step(fs, wing_cmd, coef_scale, wind_w, model=bound)

    if not compile:
        last: list = [None, None]  # (vehicle, model with it): derived again only when the env wrote new values

        def eager_step(fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor,
                       vehicle: VehicleParams | None = None):
            if vehicle is None:
                return flight_step(fs, wing_cmd, coef_scale, wind_w, model=model)
            if last[0] is not vehicle:
                last[:] = vehicle, dataclasses.replace(model, dyn=vehicle.apply(model.dyn))
            return flight_step(fs, wing_cmd, coef_scale, wind_w, model=last[1])

        return eager_step
    # isolate_recompiles: each model's step has its own cache (the default shares one, 8 entries deep,
    # between all models built in the process, after which it would silently run eager)
    compiled = torch.compile(
        step, fullgraph=True, dynamic=False, isolate_recompiles=True, options=COMPILE_OPTIONS
    )

    def compiled_step(fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor,
                      vehicle: VehicleParams | None = None):
        if vehicle is not None:
            vehicle = VehicleParams(_canonical(vehicle.mass_kg), _canonical(vehicle.servo_rate_per_s))
        return compiled(_canonical_state(fs), _canonical(wing_cmd), _canonical(coef_scale), _canonical(wind_w),
                        vehicle)

    return compiled_step


_VEHICLE_FIELDS = tuple(f.name for f in dataclasses.fields(VehicleState))


def _canonical_state(fs: FlightState) -> FlightState:
    """fs with every tensor at its canonical strides (`_canonical`); fs itself when they all are."""
    v = fs.vehicle
    vehicle = {name: _canonical(getattr(v, name)) for name in _VEHICLE_FIELDS}
    chi, step, dur_idx = _canonical(fs.ctrl.chi), _canonical(fs.step), _canonical(fs.dur_idx)
    if (
        chi is fs.ctrl.chi
        and step is fs.step
        and dur_idx is fs.dur_idx
        and all(x is getattr(v, name) for name, x in vehicle.items())
    ):
        return fs
    return FlightState(VehicleState(**vehicle), ControllerState(chi=chi), step, dur_idx)


def _canonical(x: Tensor) -> Tensor:
    """x with the exact strides of its component-major layout: (1,) for (N,), (1, N) for (N, k)."""
    strides = (1,) if x.dim() == 1 else (1, x.shape[0])
    if x.stride() == strides:
        return x
    if (x if x.dim() == 1 else x.mT).is_contiguous():  # same memory order (size-1 dims aside)
        return x.as_strided(x.shape, strides)
    return x.contiguous() if x.dim() == 1 else component_major(x)
