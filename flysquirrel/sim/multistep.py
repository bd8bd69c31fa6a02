"""Many control periods per call: the first episode of every env flown in chunks of K steps, one compiled
graph per chunk, with the paper's metrics summed on the way (the fast path of `rollout.fly_episode`).

The step of `sim.flight` costs a fixed ~280 us per call on this CPU (Python, dynamo guards, the wrapper's
kernel launches) on top of the physics: all of the time at N <= 256. A chunk flies K steps of the same
pure functions inside one graph, so the fixed cost is paid once per K steps (crazyflow compiles n steps of
its loop in one JAX call the same way). It needs a wing controller that is tensor code, known before the
flight: `OpenLoopWings`, a step window or a table of actions per env (the fixed modes, open-loop replays,
the oracle's and the trigger's schedules timed on each env's reference).

The chunk is the episode loop of `rollout.fly_episode` over the env's `step`, with the same arithmetic in
the same order, on the env's first episodes only: an env that has finished keeps flying the level,
force-free rest past the end of its reference (no autoreset), and every sum is masked from that step on.
Eager, it is the one-step path bit for bit; compiled, inductor fuses K steps differently from one
(tests/sim/test_multistep.py states the tolerance).

Compiling unrolls the K steps: compile time grows with K (~25 s per step on 2 loaded cores; README, Speed),
so K is a chunk, not the episode. Nothing here is CPU-only: on CUDA the chunk is one compiled graph as well,
replayed as a CUDA graph (`compile_options`; not yet run on a GPU).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from flysquirrel.sim.flight import (
    COMPILE_OPTIONS,
    FlightModel,
    FlightState,
    _canonical,
    _canonical_state,
    flight_step,
    reference_at,
)
from flysquirrel.sim.rotation import euler_from_quat

OPEN_THRESHOLD = 0.5
"""The wings count as opened at the first action a_t >= 0.5 (as rollout.OPEN_THRESHOLD)."""
DEFAULT_CHUNK = 8
"""Control steps per compiled call (README, Speed: compile time and speed against K on 2 cores)."""


def compile_options(device: torch.device | str) -> dict:
    """Inductor options of a compiled chunk: on a CPU the step's (`COMPILE_OPTIONS`, the C++ wrapper); on CUDA
    CUDA graphs (the chunk's kernel launches replayed as one graph: the fixed cost of a call on a GPU)."""
    if torch.device(device).type == "cuda":
        return {"triton.cudagraphs": True}
    return dict(COMPILE_OPTIONS)


def _mark_step(device: torch.device) -> None:
    """Before each call of a CUDA-graphed chunk: the previous outputs are consumed (cudagraph trees)."""
    if device.type == "cuda":
        torch.compiler.cudagraph_mark_step_begin()


@dataclass
class OpenLoopWings:
    """A wing controller that is a function of each env's step counter alone, (N,) per env:
    a_t = table[min(t, S - 1)] when a table (N, S) is given, else 1 for open_at <= t < close_at, else 0."""

    open_at: Tensor  # (N,) long, first control step with the wings open
    close_at: Tensor  # (N,) long, first control step closed again (a large number: never)
    table: Tensor | None = None  # (N, S) actions, one per control step
    dtype: torch.dtype = torch.float32  # of the actions

    def __call__(self, step: Tensor) -> Tensor:
        if self.table is not None:
            idx = step.clamp(max=self.table.shape[1] - 1).unsqueeze(-1)
            return self.table.gather(1, idx).squeeze(-1)
        return ((step >= self.open_at) & (step < self.close_at)).to(self.dtype)

    @staticmethod
    def cat(parts: list[OpenLoopWings], num_steps: int) -> OpenLoopWings:
        """The controllers of consecutive blocks of envs as one, exact for the steps t < num_steps: all
        windows stay a window; a mix becomes one table, each window written out over max(num_steps, the
        widest table) steps (a table holds its last value, a window need not)."""
        if all(p.table is None for p in parts):
            return OpenLoopWings(open_at=torch.cat([p.open_at for p in parts]),
                                 close_at=torch.cat([p.close_at for p in parts]), dtype=parts[0].dtype)
        width = max([num_steps] + [p.table.shape[1] for p in parts if p.table is not None])
        tables = [p.as_table(width) for p in parts]
        table = torch.cat([torch.cat((t, t[:, -1:].expand(-1, width - t.shape[1])), dim=1) for t in tables])
        zero = torch.zeros(table.shape[0], dtype=torch.long, device=table.device)
        return OpenLoopWings(open_at=zero, close_at=zero, table=table, dtype=parts[0].dtype)

    def as_table(self, num_steps: int) -> Tensor:
        """(N, S) actions: the table itself, or the window written out over num_steps steps."""
        if self.table is not None:
            return self.table
        step = torch.arange(num_steps, device=self.open_at.device)
        return ((step >= self.open_at[:, None]) & (step < self.close_at[:, None])).to(self.dtype)


@dataclass(frozen=True)
class EpisodeSpec:
    """What an episode of the env fixes for every step, (N,) per env: its reference steps and the reward."""

    step_at_b: Tensor  # long, control step of state B
    end_step: Tensor  # long, control steps of the episode (the end terminates)
    limit: Tensor  # long, end_step or a shorter time-out (truncates)
    coef_scale: Tensor  # (N, 2) k_L, k_D
    wind_fn: Callable[[Tensor], Tensor]  # step (N,) -> air velocity (N, 3) m/s, world
    reward_fn: Callable  # env.dense_terms or env.sparse_terms
    reward: object  # config.RewardConfig


@dataclass
class RolloutCarry:
    """The state of a rollout between chunks: the flight and the running sums of `rollout.fly_episode`."""

    fs: FlightState
    prev_action: Tensor  # (N,) a_{t-1}
    speed_at_b: Tensor  # (N,) m/s, the env's v_B so far
    done: Tensor  # (N,) bool, the first episode is over
    ret: Tensor  # (N,) summed reward
    sat_count: Tensor  # (N,) steps with a motor command clipped
    sq_err: Tensor  # (N,) rad^2, summed squared pitch error
    n_steps: Tensor  # (N,) steps flown
    accel_action_sum: Tensor  # (N,) summed action before B
    first_open: Tensor  # (N,) long, first step with a_t >= 0.5 (-1: none yet)
    v_b: Tensor  # (N,) m/s, v_B of the finished episode (NaN before)
    v_e: Tensor  # (N,) m/s
    decreased_velocity: Tensor  # (N,) m/s

    @staticmethod
    def initial(fs: FlightState, prev_action: Tensor, speed_at_b: Tensor) -> RolloutCarry:
        zeros = torch.zeros_like(prev_action)
        nan = torch.full_like(prev_action, math.nan)
        return RolloutCarry(
            fs=fs, prev_action=prev_action, speed_at_b=speed_at_b, done=torch.zeros_like(prev_action, dtype=torch.bool),
            ret=zeros, sat_count=zeros.clone(), sq_err=zeros.clone(), n_steps=zeros.clone(),
            accel_action_sum=zeros.clone(), first_open=torch.full_like(prev_action, -1, dtype=torch.long),
            v_b=nan, v_e=nan.clone(), decreased_velocity=nan.clone(),
        )


def rollout_step(c: RolloutCarry, wings: OpenLoopWings, spec: EpisodeSpec, *, model: FlightModel
                 ) -> tuple[RolloutCarry, dict[str, Tensor]]:
    """One control period of `env.step` + `rollout.fly_episode`'s sums, without the observation and the reset.

    Returns the carry and the step's log entries (the state after the step, the action, the clipping)."""
    fs = c.fs
    step_now = fs.step
    action = wings(step_now).clamp(0.0, 1.0)  # env.step's clip; fly_episode's own clamp is then a no-op
    speed_before = fs.vehicle.vel_w[:, 0]
    fs, _, saturated = flight_step(fs, action, spec.coef_scale, spec.wind_fn(step_now), model=model)
    speed = fs.vehicle.vel_w[:, 0]
    speed_at_b = torch.where(fs.step == spec.step_at_b, speed, c.speed_at_b)
    end = fs.step >= spec.end_step
    truncated = (fs.step >= spec.limit) & ~end
    t_speed, t_decrease = spec.reward_fn(spec.reward, speed_before, speed, step_now < spec.step_at_b,
                                         step_now + 1 == spec.step_at_b, end, speed_at_b)
    reward = t_speed + t_decrease + (-spec.reward.action_rate * (action - c.prev_action).abs())
    alive_b = ~c.done
    alive = alive_b.to(action.dtype)
    zero = torch.zeros_like(reward)
    # torch.where, not "* alive": a finished env flies on past its reference, its values must not leak in
    ret = c.ret + torch.where(alive_b, reward, zero)
    accel = c.accel_action_sum + torch.where(alive_b, action * (step_now < spec.step_at_b).to(action.dtype), zero)
    first_open = torch.where((c.first_open < 0) & (action >= OPEN_THRESHOLD) & alive_b, step_now, c.first_open)
    sat_count = c.sat_count + torch.where(alive_b, saturated.to(action.dtype), zero)
    n_steps = c.n_steps + alive
    finished = (end | truncated) & alive_b
    v_b = torch.where(finished, speed_at_b, c.v_b)
    v_e = torch.where(finished, speed, c.v_e)
    dv = torch.where(finished, speed_at_b - speed, c.decreased_velocity)
    _, pitch, _ = euler_from_quat(fs.vehicle.quat_wb)
    pitch_ref, _, _, _ = reference_at(model, fs.step, fs.dur_idx)
    err = pitch - pitch_ref
    sq_err = c.sq_err + torch.where(alive_b, err * err, zero)
    carry = RolloutCarry(fs=fs, prev_action=action, speed_at_b=speed_at_b, done=c.done | finished, ret=ret,
                         sat_count=sat_count, sq_err=sq_err, n_steps=n_steps, accel_action_sum=accel,
                         first_open=first_open, v_b=v_b, v_e=v_e, decreased_velocity=dv)
    return carry, {"pitch": pitch, "pitch_ref": pitch_ref, "wing_cmd": action, "saturated": saturated}


RolloutFn = Callable[[RolloutCarry, OpenLoopWings, EpisodeSpec], tuple[RolloutCarry, dict[str, Tensor] | None]]


def build_rollout_fn(model: FlightModel, *, steps: int = DEFAULT_CHUNK, compile: bool = False,
                     record: bool = False) -> RolloutFn:
    """chunk(carry, wings, spec) -> (carry, log): `steps` control periods of `rollout_step` in one call.

    log (record=True): the per-step entries and the states after each step, stacked (N, steps, ...); else None.
    compile=True: one torch.compile graph for the whole chunk (fullgraph, static shapes, the step's inductor
    options); a new batch size, K or controller kind (window / table) compiles again."""
    if steps < 1:
        raise ValueError(f"steps per call must be >= 1, got {steps}")

    def chunk(carry: RolloutCarry, wings: OpenLoopWings, spec: EpisodeSpec):
        frames = []
        for _ in range(steps):  # unrolled by dynamo: one graph of `steps` control periods
            carry, entries = rollout_step(carry, wings, spec, model=model)
            if record:
                v = carry.fs.vehicle
                frames.append({**entries, "pos_w": v.pos_w, "vel_w": v.vel_w, "quat_wb": v.quat_wb,
                               "thrust_n": v.thrust_n, "opening": v.wing_opening})
        if not record:
            return carry, None
        return carry, {k: torch.stack([f[k] for f in frames], dim=1) for k in frames[0]}

    if not compile:
        return chunk
    device = model.pitch_ref.device
    compiled = torch.compile(chunk, fullgraph=True, dynamic=False, isolate_recompiles=True,
                             options=compile_options(device))

    def call(carry: RolloutCarry, wings: OpenLoopWings, spec: EpisodeSpec):
        # the kernels are specialized to exact strides (build_step_fn): the first call's hover state and every
        # later chunk's outputs are handed over alike, never a second compilation
        carry = dataclasses.replace(carry, fs=_canonical_state(carry.fs))
        _mark_step(device)
        carry, log = compiled(carry, wings, dataclasses.replace(spec, coef_scale=_canonical(spec.coef_scale)))
        if log is not None and device.type == "cuda":  # a CUDA graph's outputs are overwritten by its next replay
            log = {k: v.clone() for k, v in log.items()}
        return carry, log

    return call


def build_speed_fn(model: FlightModel, *, steps: int = DEFAULT_CHUNK, compile: bool = False) -> Callable:
    """chunk(fs, v_b, v_e, wings, step_at_b, end_step, coef_scale, wind_w) -> (fs, v_b, v_e): `steps` control
    periods and the speeds v_B (world x at step_at_b) and v_E (at end_step), (N,) each, nothing else: the
    calibration's loop (experiments/calibration/model.py) K steps per call. chunk.steps is K."""
    if steps < 1:
        raise ValueError(f"steps per call must be >= 1, got {steps}")

    def chunk(fs: FlightState, v_b: Tensor, v_e: Tensor, wings: OpenLoopWings, step_at_b: Tensor,
              end_step: Tensor, coef_scale: Tensor, wind_w: Tensor):
        for _ in range(steps):
            fs, _, _ = flight_step(fs, wings(fs.step), coef_scale, wind_w, model=model)
            speed = fs.vehicle.vel_w[:, 0]
            v_b = torch.where(fs.step == step_at_b, speed, v_b)
            v_e = torch.where(fs.step == end_step, speed, v_e)
        return fs, v_b, v_e

    chunk.steps = steps
    if not compile:
        return chunk
    device = model.pitch_ref.device
    compiled = torch.compile(chunk, fullgraph=True, dynamic=False, isolate_recompiles=True,
                             options=compile_options(device))

    def call(fs, v_b, v_e, wings, step_at_b, end_step, coef_scale, wind_w):
        _mark_step(device)
        return compiled(_canonical_state(fs), v_b, v_e, wings, step_at_b, end_step, _canonical(coef_scale),
                        _canonical(wind_w))

    call.steps = steps
    return call


def fly_chunks(chunk_fn: RolloutFn, carry: RolloutCarry, wings: OpenLoopWings, spec: EpisodeSpec, *,
               max_steps: int, steps_per_call: int, on_log: Callable[[dict], None] | None = None,
               check: Callable[[RolloutCarry], None] | None = None) -> RolloutCarry:
    """Call `chunk_fn` until every env's first episode is over (or max_steps are flown): one host sync per
    chunk (all done? `check` sees the carry, e.g. to raise on a non-finite state)."""
    flown = 0
    while flown < max_steps:
        carry, log = chunk_fn(carry, wings, spec)
        flown += steps_per_call
        if on_log is not None:
            on_log(log)
        if check is not None:
            check(carry)
        if bool(carry.done.all()):
            break
    return carry


def nonfinite_envs(carry: RolloutCarry) -> Tensor:
    """(N,) bool: envs in their first episode with a non-finite state, or whose return went non-finite (a
    state that blew up and then ended inside the chunk)."""
    v = carry.fs.vehicle
    finite = torch.isfinite(v.vel_w).all(-1) & torch.isfinite(v.ang_vel_b).all(-1) & torch.isfinite(v.quat_wb).all(-1)
    return (~finite & ~carry.done) | ~torch.isfinite(carry.ret)


def build_multistep_fn(model: FlightModel, *, steps: int, compile: bool = False) -> Callable:
    """step(fs, wing_cmd, coef_scale, wind_w) -> fs after `steps` control periods with the same inputs: the
    simulator alone, K periods per call (what `flysquirrel bench sim --steps-per-call K` times, and crazyflow's
    `sim.step(n_steps)` does). Inputs are handed over component-major, as `build_step_fn` does."""
    if steps < 1:
        raise ValueError(f"steps per call must be >= 1, got {steps}")

    def multi(fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor) -> FlightState:
        for _ in range(steps):
            fs, _, _ = flight_step(fs, wing_cmd, coef_scale, wind_w, model=model)
        return fs

    if not compile:
        return multi
    device = model.pitch_ref.device
    compiled = torch.compile(multi, fullgraph=True, dynamic=False, isolate_recompiles=True,
                             options=compile_options(device))

    def call(fs: FlightState, wing_cmd: Tensor, coef_scale: Tensor, wind_w: Tensor) -> FlightState:
        _mark_step(device)
        return compiled(_canonical_state(fs), _canonical(wing_cmd), _canonical(coef_scale), _canonical(wind_w))

    return call
