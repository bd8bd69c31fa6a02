"""Fly one episode in every env of a `FlySquirrelVecEnv` with a wing controller, and measure it.

A wing controller is any callable (obs (N, D), step (N,) long) -> wing command (N,) in [0, 1]:
fixed modes, an open-loop schedule (the paper's real-flight protocol) or a policy.
The metrics (`EpisodeMetrics`) are the paper's: v_B (forward speed at the end of acceleration), v_E (at
the end), decreased_velocity = v_B - v_E (Table III), plus saturation, tracking and when the wings open.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import EnvConfig, FlightConfig
from flysquirrel.env import FlySquirrelVecEnv, dense_terms, nonfinite_message, sparse_terms
from flysquirrel.errors import ConfigError, DataError, SimulationError
from flysquirrel.io import save_npz
from flysquirrel.sim import multistep
from flysquirrel.sim.flight import FlightState, reference_at
from flysquirrel.sim.multistep import OpenLoopWings
from flysquirrel.sim.rotation import euler_from_quat
from flysquirrel.tasks.brake import BrakeTask

WingController = Callable[[Tensor, Tensor], Tensor]
FIXED_MODES = ("folded", "open", "after-b")
OPEN_THRESHOLD = 0.5
"""The wings count as opened at the first action a_t >= 0.5."""


@dataclass
class EpisodeMetrics:
    """The paper's metrics of each env's first episode, numpy arrays (N,)."""

    v_B: np.ndarray
    """Forward speed at state B (end of acceleration), m/s."""
    v_E: np.ndarray
    """Forward speed at the end of the episode, m/s."""
    decreased_velocity: np.ndarray
    """v_B - v_E, m/s (Table III)."""
    t_B: np.ndarray
    """Time of state B, s."""
    saturation_fraction: np.ndarray
    """Share of the control steps with a motor command clipped."""
    pitch_rmse_deg: np.ndarray
    """RMS pitch tracking error, deg."""
    mean_action_accel: np.ndarray
    """Mean wing command during the acceleration (before B)."""
    opening_time_rel_b_s: np.ndarray
    """First a_t >= 0.5 minus t_B, s (NaN: the wings never opened)."""
    episode_return: np.ndarray
    """The env's reward summed over the episode: the paper's R = 5 v_B + 10 (v_B - v_E) - 0.275 sum |a_t -
    a_{t-1}| (dense form; what PPO maximizes)."""

    def rows(self, rows: slice | np.ndarray) -> EpisodeMetrics:
        """The metrics of some envs."""
        return EpisodeMetrics(**{k: v[rows] for k, v in self.as_dict().items()})

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def summary(self) -> dict[str, dict]:
        """{metric: stats(values)} for every metric."""
        return {k: stats(v) for k, v in self.as_dict().items()}


METRICS = tuple(f.name for f in dataclasses.fields(EpisodeMetrics))
METRIC_LABELS = {
    "v_B": "v_B [m/s]",
    "v_E": "v_E [m/s]",
    "decreased_velocity": "v_B − v_E [m/s]",
    "t_B": "t_B [s]",
    "saturation_fraction": "saturated steps",
    "pitch_rmse_deg": "pitch RMSE [deg]",
    "mean_action_accel": "mean a before B",
    "opening_time_rel_b_s": "opening − t_B [s]",
    "episode_return": "return R",
}
"""A human label with its unit for each metric (tables, reports)."""


def stats(values) -> dict:
    """{"mean", "std" (population), "n"} over the finite values; mean and std None when there are none.

    The one summary statistic of the package (NaN-aware: an opening time is NaN when the wings never
    open); JSON-strict (no NaN)."""
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    finite = x[np.isfinite(x)]
    n = int(finite.size)
    return {"mean": float(finite.mean()) if n else None, "std": float(finite.std()) if n else None, "n": n}


def paired_stats(a, b) -> dict:
    """The per-episode difference a - b over the same episodes: {"mean", "se" (std / sqrt(n), sample std),
    "n"}; None entries when fewer than 2 finite pairs (a NaN in either drops the pair)."""
    d = np.asarray(a, dtype=np.float64).reshape(-1) - np.asarray(b, dtype=np.float64).reshape(-1)
    d = d[np.isfinite(d)]
    n = int(d.size)
    if n < 2:
        return {"mean": float(d.mean()) if n else None, "se": None, "n": n}
    return {"mean": float(d.mean()), "se": float(d.std(ddof=1) / np.sqrt(n)), "n": n}


def pooled_stats(groups: list[dict]) -> dict:
    """`stats` of the union of equal-weight groups from their own `stats` (exact for the population std):
    e.g. three pilot recordings replayed on the same drones, pooled into one Table III cell."""
    cells = [g for g in groups if g["mean"] is not None]
    if not cells:
        return dict(groups[0])
    n = sum(c["n"] for c in cells)
    mean = sum(c["mean"] * c["n"] for c in cells) / n
    second = sum((c["std"] ** 2 + c["mean"] ** 2) * c["n"] for c in cells) / n
    return {"mean": mean, "std": float(np.sqrt(max(second - mean**2, 0.0))), "n": n}


@dataclass
class FlightLog:
    """Time series of the first episode of each env, numpy, K control steps, K + 1 states."""

    time_s: np.ndarray  # (K + 1,)
    pos_w: np.ndarray  # (N, K + 1, 3) m
    vel_w: np.ndarray  # (N, K + 1, 3) m/s
    quat_wb: np.ndarray  # (N, K + 1, 4)
    pitch: np.ndarray  # (N, K + 1) rad
    pitch_ref: np.ndarray  # (N, K + 1) rad
    thrust_n: np.ndarray  # (N, K + 1, 4) N, actual motor thrust
    opening: np.ndarray  # (N, K + 1) actual wing opening
    wing_cmd: np.ndarray  # (N, K) commanded action a_t
    saturated: np.ndarray  # (N, K) bool, a motor command was clipped

    def rows(self, rows: slice | np.ndarray) -> FlightLog:
        """The log of some envs (time_s is shared)."""
        return FlightLog(**{k: v if k == "time_s" else v[rows] for k, v in dataclasses.asdict(self).items()})

    def save(self, path: Path) -> Path:
        """A compressed .npz of the arrays (atomic); `FlightLog.load` reads it back."""
        return save_npz(path, **dataclasses.asdict(self))

    @staticmethod
    def load(path: Path) -> FlightLog:
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:  # arrays only: no object arrays, no pickle
                return FlightLog(**{k: z[k] for k in z.files})
        except (OSError, ValueError, TypeError, EOFError, KeyError, zipfile.BadZipFile) as err:  # truncated too
            raise DataError(f"{path}: not a flight log ({type(err).__name__}); point to a results/flights/*.npz "
                            "written by `flysquirrel reproduce`") from None


def open_loop(ctrl: WingController, spec: Callable[[], OpenLoopWings]) -> WingController:
    """ctrl, marked as tensor code of the step counter alone: `spec()` (called after the reset) is the same
    controller as an `OpenLoopWings`, which `fly_episode` flies many steps per call (sim.multistep)."""
    ctrl.open_loop = spec
    return ctrl


def _window(env, open_at: Tensor, close_at: Tensor) -> OpenLoopWings:
    n = env.num_envs
    return OpenLoopWings(open_at=torch.as_tensor(open_at, device=env.device).expand(n).contiguous(),
                         close_at=torch.as_tensor(close_at, device=env.device).expand(n).contiguous(), dtype=env.dtype)


def fixed_wings(mode: str, env: FlySquirrelVecEnv) -> WingController:
    """'folded' (0), 'open' (1) or 'after-b' (0 until t_B, then 1)."""
    never = torch.tensor(NEVER)
    if mode == "folded":
        return open_loop(lambda obs, step: torch.zeros(env.num_envs, device=env.device, dtype=env.dtype),
                         lambda: _window(env, never, never))
    if mode == "open":
        return open_loop(lambda obs, step: torch.ones(env.num_envs, device=env.device, dtype=env.dtype),
                         lambda: _window(env, -never, never))
    if mode == "after-b":
        step_at_b = env.model.step_at_b[env.fs.dur_idx]
        return open_loop(lambda obs, step: (step >= step_at_b).to(env.dtype), lambda: _window(env, step_at_b, never))
    raise ConfigError(f"unknown fixed wing mode {mode!r}; use one of {', '.join(FIXED_MODES)}")


def schedule_wings(schedule: np.ndarray, env: FlySquirrelVecEnv) -> WingController:
    """Open-loop replay of an action sequence (K,) or (N, K), one value per control step."""
    sched = torch.as_tensor(np.asarray(schedule), device=env.device, dtype=env.dtype)
    if sched.dim() == 1:
        sched = sched.expand(env.num_envs, -1)
    k = sched.shape[1]

    def ctrl(obs: Tensor, step: Tensor) -> Tensor:
        idx = step.clamp(max=k - 1).unsqueeze(-1)
        return sched.gather(1, idx).squeeze(-1)

    def spec() -> OpenLoopWings:
        zero = torch.zeros(env.num_envs, dtype=torch.long, device=env.device)
        return OpenLoopWings(open_at=zero, close_at=zero, table=sched.contiguous(), dtype=env.dtype)

    return open_loop(ctrl, spec)


def policy_wings(policy, env: FlySquirrelVecEnv) -> WingController:
    """Closed loop: a policy maps the stacked observation (N, history, 12) -> action (N,) in [0, 1].

    The policy sees its own previous actions (a_{t-1} is part of s_t), as at deployment.
    """
    history = env.history

    def ctrl(obs: Tensor, step: Tensor) -> Tensor:
        with torch.inference_mode():
            return policy.act(obs.reshape(env.num_envs, history, -1)).reshape(env.num_envs).to(env.dtype)

    return ctrl


def fly_episode(
    env: FlySquirrelVecEnv, wings: WingController, *, seed: int | None = None, record: bool = True,
    fast: bool = True, steps_per_call: int = multistep.DEFAULT_CHUNK, compile: bool = False,
) -> tuple[EpisodeMetrics, FlightLog | None]:
    """Reset, fly until every env finished its first episode, return per-env metrics and the log.

    fast: an open-loop controller (`open_loop`: the fixed modes, schedules, relative windows) on the env
    itself flies `steps_per_call` steps per call (`fly_open_loop`): the same metrics and log, bit for bit
    eager (tests/test_rollout_fast.py); compile=True compiles that chunk (worth it for long runs only: it
    compiles once per batch size and controller kind). Any other controller, and an env built with
    compile=True (its compiled step beats an eager chunk at large N) unless compile=True here, step the env
    one step per call.
    """
    if env.cfg.autoreset != "same-step":  # (it reads SAME_STEP's info["final_info"])
        raise ConfigError(f"fly_episode needs autoreset='same-step', got {env.cfg.autoreset!r}")
    if fast and _fast_path_applies(env, wings, record, compiled_env_ok=compile):
        before = copy.deepcopy(env.state_dict())  # (the chunk may write the state in place)
        try:
            return fly_open_loop(env, wings, seed=seed, record=record, steps_per_call=steps_per_call,
                                 compile=compile)
        except SimulationError:  # a chunk sees the state only at its end: fly it again step by step, so the
            env.load_state_dict(before)  # error names the first quantity that went non-finite, at its step
    obs, _ = env.reset(seed=seed)
    n = env.num_envs
    steps = int(env.model.num_steps[env.fs.dur_idx].max())
    done = torch.zeros(n, dtype=torch.bool, device=env.device)
    kw = {"device": env.device, "dtype": env.dtype}
    episode = {k: torch.full((n,), math.nan, **kw) for k in ("v_B", "v_E", "decreased_velocity")}
    sat_count, sq_err, n_steps, ret = (torch.zeros(n, **kw) for _ in range(4))
    step_at_b = env.model.step_at_b[env.fs.dur_idx]
    # t_B of the first episodes, read now: an env that finishes early is autoreset to its next episode, which
    # may fly another reference (EnvConfig.maneuvers)
    t_b = np.array([env.model.times[int(i)].t_b for i in env.fs.dur_idx.cpu()])
    accel_action_sum = torch.zeros(n, **kw)
    first_open = torch.full((n,), -1, dtype=torch.long, device=env.device)  # first step with a_t >= 0.5
    frames: list[dict[str, Tensor]] = []
    if record:
        frames.append(_frame(env, env.fs))
    for _ in range(steps):
        step_now = env.fs.step.clone()
        action = wings(obs, step_now).reshape(n)
        obs, reward, term, trunc, info = env.step(action)
        alive = (~done).to(env.dtype)
        ret += reward * alive
        a = action.clamp(0.0, 1.0)
        accel_action_sum += a * alive * (step_now < step_at_b).to(env.dtype)
        first_open = torch.where((first_open < 0) & (a >= OPEN_THRESHOLD) & ~done, step_now, first_open)
        sat_count += env.last_saturated.to(env.dtype) * alive
        n_steps += alive
        if record:
            frames[-1]["wing_cmd"] = a
            frames[-1]["saturated"] = env.last_saturated
        fs = env.final_flight_state  # the state before the autoreset
        if "final_info" in info:
            final = info["final_info"]
            first = final["_flysquirrel"] & ~done
            for key in episode:
                episode[key] = torch.where(first, final["flysquirrel"][key], episode[key])
            done = done | final["_flysquirrel"]
        if record:
            frames.append(_frame(env, fs))
        err = _pitch_error(env, fs)
        sq_err += err * err * alive
        if bool(done.all()):
            break
    opened = first_open.cpu().numpy()
    t_open = np.where(opened >= 0, opened * env.model.dt_s, np.nan)
    metrics = EpisodeMetrics(
        **{k: v.cpu().numpy() for k, v in episode.items()},
        t_B=t_b,
        saturation_fraction=(sat_count / n_steps).cpu().numpy(),
        pitch_rmse_deg=np.degrees(torch.sqrt(sq_err / n_steps).cpu().numpy()),
        mean_action_accel=(accel_action_sum / step_at_b.to(env.dtype)).cpu().numpy(),
        opening_time_rel_b_s=t_open - t_b,
        episode_return=ret.cpu().numpy(),
    )
    return metrics, (_stack(frames, env.model.dt_s) if record else None)


def _fast_path_applies(env, wings: WingController, record: bool, compiled_env_ok: bool = False) -> bool:
    """The env's own step (not a subclass' or a block view's, nor a compiled env's unless compiled_env_ok) and
    a controller marked `open_loop`; with a log, every env must end at the same step (the one-step path logs
    the autoreset episodes past an early end)."""
    if getattr(wings, "open_loop", None) is None or type(env) is not FlySquirrelVecEnv:
        return False
    if type(env.task) is not BrakeTask or env._vehicle or env.cfg.wings != "symmetric":
        return False  # the chunk repeats the paper task's reward and one wing command on the model's own vehicle
    if not compiled_env_ok and getattr(env._step_fn, "__name__", "") == "compiled_step":
        return False  # FlySquirrelVecEnv(compile=True): its compiled step beats an eager chunk at large N
    if not record:
        return True
    limit = _limit(env)
    return bool((limit == limit[0]).all())


def _limit(env: FlySquirrelVecEnv) -> Tensor:
    m = env.cfg.max_episode_steps
    return env.end_step if m is None else env.end_step.clamp(max=m)


def fly_open_loop(env: FlySquirrelVecEnv, wings: WingController, *, seed: int | None = None, record: bool = True,
                  steps_per_call: int = multistep.DEFAULT_CHUNK, compile: bool = False,
                  ) -> tuple[EpisodeMetrics, FlightLog | None]:
    """`fly_episode` of an `open_loop` controller, `steps_per_call` control steps per call (sim.multistep),
    without the env's observation, reset and per-step host sync. The env is reset and left at the state of
    the last step flown (no autoreset: finished envs fly on in the rest past their reference)."""
    env.reset(seed=seed)
    ol = wings.open_loop()
    steps = int(env.model.num_steps[env.fs.dur_idx].max())
    t_b = np.array([env.model.times[int(i)].t_b for i in env.fs.dur_idx.cpu()])
    spec = multistep.EpisodeSpec(
        step_at_b=env.step_at_b, end_step=env.end_step, limit=_limit(env), coef_scale=env.coef_scale,
        wind_fn=env.wind_at, reward_fn=dense_terms if env.cfg.reward.form == "dense" else sparse_terms,
        reward=env.cfg.reward,
    )
    chunk = multistep.build_rollout_fn(env.model, steps=steps_per_call, compile=compile, record=record)
    carry = multistep.RolloutCarry.initial(env.fs, env.prev_action, env.speed_at_b)
    frames: list[dict[str, Tensor]] = [_frame(env, env.fs)] if record else []

    def check(c: multistep.RolloutCarry) -> None:
        bad = multistep.nonfinite_envs(c)
        if bool(bad.any()):
            raise SimulationError(nonfinite_message(c.fs, bad))

    logs: list[dict[str, Tensor]] = []
    carry = multistep.fly_chunks(chunk, carry, ol, spec, max_steps=steps, steps_per_call=steps_per_call,
                                 on_log=logs.append if record else None, check=check)
    env.fs, env.prev_action, env.speed_at_b = carry.fs, carry.prev_action, carry.speed_at_b
    opened = carry.first_open.cpu().numpy()
    t_open = np.where(opened >= 0, opened * env.model.dt_s, np.nan)
    n_steps = carry.n_steps
    metrics = EpisodeMetrics(
        v_B=carry.v_b.cpu().numpy(), v_E=carry.v_e.cpu().numpy(),
        decreased_velocity=carry.decreased_velocity.cpu().numpy(),
        t_B=t_b,
        saturation_fraction=(carry.sat_count / n_steps).cpu().numpy(),
        pitch_rmse_deg=np.degrees(torch.sqrt(carry.sq_err / n_steps).cpu().numpy()),
        mean_action_accel=(carry.accel_action_sum / env.step_at_b.to(env.dtype)).cpu().numpy(),
        opening_time_rel_b_s=t_open - t_b,
        episode_return=carry.ret.cpu().numpy(),
    )
    if not record:
        return metrics, None
    flown = int(n_steps.max())  # every env ends at that step (_fast_path_applies)
    return metrics, _log_of_chunks(frames[0], logs, flown, env.model.dt_s)


def _log_of_chunks(first: dict[str, Tensor], logs: list[dict[str, Tensor]], flown: int, dt_s: float) -> FlightLog:
    """The FlightLog of the initial frame and the chunks' stacked logs (N, K, ...), cut at `flown` steps."""

    def cat(key: str) -> np.ndarray:
        return torch.cat([log[key] for log in logs], dim=1)[:, :flown].cpu().numpy()

    def states(key: str) -> np.ndarray:
        return np.concatenate((first[key].unsqueeze(1).cpu().numpy(), cat(key)), axis=1)

    return FlightLog(
        time_s=np.arange(flown + 1) * dt_s,
        pos_w=states("pos_w"), vel_w=states("vel_w"), quat_wb=states("quat_wb"), pitch=states("pitch"),
        pitch_ref=states("pitch_ref"), thrust_n=states("thrust_n"), opening=states("opening"),
        wing_cmd=cat("wing_cmd"), saturated=cat("saturated"),
    )


def _pitch_error(env: FlySquirrelVecEnv, fs: FlightState) -> Tensor:
    _, pitch, _ = euler_from_quat(fs.vehicle.quat_wb)
    ref, _, _, _ = reference_at(env.model, fs.step, fs.dur_idx)
    return pitch - ref


def _frame(env: FlySquirrelVecEnv, fs: FlightState) -> dict[str, Tensor]:
    v = fs.vehicle
    _, pitch, _ = euler_from_quat(v.quat_wb)
    ref, _, _, _ = reference_at(env.model, fs.step, fs.dur_idx)
    return {
        "pos_w": v.pos_w,
        "vel_w": v.vel_w,
        "quat_wb": v.quat_wb,
        "pitch": pitch,
        "pitch_ref": ref,
        "thrust_n": v.thrust_n,
        "opening": v.wing_opening,
    }


def _stack(frames: list[dict[str, Tensor]], dt_s: float) -> FlightLog:
    """Frames of states (K + 1) with the per-step entries (K) stored on the first K frames."""

    def states(key: str) -> np.ndarray:
        return torch.stack([f[key] for f in frames], dim=1).cpu().numpy()

    def steps(key: str) -> np.ndarray:
        return torch.stack([f[key] for f in frames[:-1]], dim=1).cpu().numpy()

    return FlightLog(
        time_s=np.arange(len(frames)) * dt_s,
        pos_w=states("pos_w"),
        vel_w=states("vel_w"),
        quat_wb=states("quat_wb"),
        pitch=states("pitch"),
        pitch_ref=states("pitch_ref"),
        thrust_n=states("thrust_n"),
        opening=states("opening"),
        wing_cmd=steps("wing_cmd"),
        saturated=steps("saturated"),
    )


# ---------------------------------------------------------------------- schedules timed on each env's reference

NEVER = 1_000_000
"""A closing offset past the end of every episode: the wings never close."""


def step_at_d_table(model) -> Tensor:
    """(R,) long: the first control step at or after t_D of each reference of a flight model."""
    return torch.tensor([math.ceil(t.t_d / model.dt_s - 1e-9) for t in model.times], device=model.step_at_b.device)


def relative_wings(env, open_rel_b: Tensor, close_rel_d: Tensor) -> WingController:
    """Step schedules timed on each env's own reference, (N,) long offsets in control steps:
    a_t = 1 for step_at_b + open_rel_b <= k < step_at_d + close_rel_d (NEVER: no closing), else 0. The reference
    is read from the env at every step (an env or an eval.evaluate.BlockEnv), so it follows the episode's draw."""
    at_d = step_at_d_table(env.model)

    def ctrl(obs: Tensor, step: Tensor) -> Tensor:
        idx = env.fs.dur_idx
        return ((step >= env.model.step_at_b[idx] + open_rel_b) & (step < at_d[idx] + close_rel_d)).to(env.dtype)

    def spec() -> OpenLoopWings:  # the first episode's reference (read after the reset)
        idx = env.fs.dur_idx
        return _window(env, env.model.step_at_b[idx] + open_rel_b, at_d[idx] + close_rel_d)

    return open_loop(ctrl, spec)


def fly_relative(open_rel_b: np.ndarray, close_rel_d: np.ndarray, *, env_cfg: EnvConfig, seed: int,
                 flight: FlightConfig, max_envs: int = 16384, log: Callable[[str], None] | None = None,
                 fast: bool = True) -> np.ndarray:
    """Episode returns (C, E) of C x E relative step schedules (offsets (C, E), env_cfg.num_envs = E maneuvers):
    schedule (c, j) flies maneuver j, every block c meets the same draws. Batches of at most max_envs envs, each
    reported to `log`. fast: many steps per call (`fly_episode`; the same returns bit for bit)."""
    c, e = open_rel_b.shape
    per = max(1, max_envs // e)
    out = []
    for lo in range(0, c, per):
        rows = slice(lo, min(c, lo + per))
        k = rows.stop - rows.start
        env = FlySquirrelVecEnv(dataclasses.replace(env_cfg, num_envs=k * e, coef_repeat=k), flight, seed=seed)
        o, c_ = (torch.as_tensor(np.asarray(x[rows]).reshape(-1), device=env.device) for x in (open_rel_b, close_rel_d))
        metrics, _ = fly_episode(env, relative_wings(env, o, c_), seed=seed, record=False, fast=fast)
        out.append(metrics.episode_return.reshape(k, e))
        if log is not None:
            log(f"{rows.stop}/{c} schedules flown on {e} maneuvers")
    return np.concatenate(out)
