"""Evaluate wing controllers the two ways the paper does (§IV), on the same randomized drones.

closed loop  each controller flies `episodes` randomized drones (k_L, k_D ~ U(0.5, 1.5) per drone;
             the same seed, hence the same draws, for every controller) and reacts to what it sees.
open loop    the paper's real-flight protocol (Table III): the action sequence the controller
             commands on the nominal drone (k_L = k_D = 1) in simulation is replayed step by step,
             blind, on the same randomized drones.
'nominal'    the drone with its wings always folded, in both tables (the paper's baseline column).

Metrics per entry: mean, std (population, NaN-aware) and n (the finite count: the opening time is
NaN when the wings never open) over the episodes. Everything returned is plain JSON.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import torch

from flysquirrel.config import EnvConfig, FlightConfig
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.eval.controllers import FOLDED, Factory, check_schedule, schedule_factory
from flysquirrel.rollout import EpisodeMetrics, FlightLog, fly_episode, open_loop
from flysquirrel.sim.multistep import OpenLoopWings

NOMINAL = "nominal"


def nominal_flight(
    factory: Factory, *, duration_s: float, flight: FlightConfig = FlightConfig()
) -> tuple[dict[str, float], FlightLog, np.ndarray]:
    """One drone, nominal coefficients, closed loop: (metrics, log, the commanded schedule (K,)).

    The schedule is log.wing_cmd[0], the clipped a_t of every control step: replayed with
    `schedule_wings` on the same nominal drone it flies the same flight, bit for bit.
    """
    check_duration(duration_s)
    return nominal_flights({"flight": factory}, duration_s=duration_s, flight=flight)["flight"]


class BlockEnv:
    """What a Factory reads from an env, for the rows lo:hi of a batched env (one controller's block)."""

    def __init__(self, env: FlySquirrelVecEnv, lo: int, hi: int) -> None:
        self.num_envs, self.device, self.dtype = hi - lo, env.device, env.dtype
        self.model, self.cfg, self.flight, self.state_dim = env.model, env.cfg, env.flight, env.state_dim
        self.history = env.history
        self._env, self._rows = env, slice(lo, hi)

    @property
    def fs(self):
        fs = self._env.fs
        return SimpleNamespace(dur_idx=fs.dur_idx[self._rows], step=fs.step[self._rows])


def fly_blocks(
    factories: dict[str, Factory],
    *,
    duration_s: float,
    episodes: int,
    seed: int = 0,
    flight: FlightConfig = FlightConfig(),
    randomize: bool = True,
    record: bool = False,
    model=None,
) -> dict[str, tuple[EpisodeMetrics, FlightLog | None]]:
    """Fly every controller on `episodes` drones in ONE batch of C x episodes envs (block c = controller
    c; each block meets the same k_L, k_D draws, env.coef_repeat): one rollout instead of C, which is
    what costs at small batches (the step is overhead-bound). Returns name -> (per-env metrics, log).
    `model`: a FlightModel for the C x episodes envs with per-env physics (experiments.ensemble), else `flight`'s."""
    names = list(factories)
    c, e = len(names), episodes
    env = FlySquirrelVecEnv(
        EnvConfig(num_envs=c * e, durations_s=(duration_s,), randomize_coefs=randomize, coef_repeat=c),
        flight,
        model=model,
        seed=seed,
    )
    ctrls = [factories[name](BlockEnv(env, i * e, (i + 1) * e)) for i, name in enumerate(names)]

    def wings(obs, step):
        return torch.cat([ctrl(obs[i * e : (i + 1) * e], step[i * e : (i + 1) * e]).reshape(e)
                          for i, ctrl in enumerate(ctrls)])

    if all(getattr(ctrl, "open_loop", None) is not None for ctrl in ctrls):  # fly_episode's many-steps path
        num_steps = int(env.model.num_steps.max())
        open_loop(wings, lambda: OpenLoopWings.cat([ctrl.open_loop() for ctrl in ctrls], num_steps))
    metrics, log = fly_episode(env, wings, seed=seed, record=record)
    out = {}
    for i, name in enumerate(names):
        rows = slice(i * e, (i + 1) * e)
        out[name] = (metrics.rows(rows), None if log is None else log.rows(rows))
    return out


def nominal_flights(
    factories: dict[str, Factory], *, duration_s: float, flight: FlightConfig = FlightConfig()
) -> dict[str, tuple[dict[str, float], FlightLog, np.ndarray]]:
    """`nominal_flight` for several controllers in one batch: name -> (metrics, log, schedule (K,))."""
    flown = fly_blocks(factories, duration_s=duration_s, episodes=1, flight=flight, randomize=False, record=True)
    return {
        name: ({k: float(v[0]) for k, v in m.as_dict().items()}, log, log.wing_cmd[0].copy())
        for name, (m, log) in flown.items()
    }


def evaluate(
    controllers: dict[str, Factory],
    *,
    duration_s: float,
    episodes: int = 256,
    seed: int = 0,
    flight: FlightConfig = FlightConfig(),
    open_loop: bool = True,
    schedules: dict[str, np.ndarray] | None = None,
    progress: Callable[[str], None] | None = None,
    logs: dict | None = None,
    per_episode: tuple[str, ...] = (),
) -> dict:
    """Closed loop (and open loop) metrics of each controller and of the nominal drone (wings folded).

    controllers: name -> factory, flown closed loop and, with open_loop, replayed open loop from their
    nominal-drone flight. schedules: name -> actions (K,), one per 240 Hz control step, replayed open
    loop only (e.g. the pilots' recorded actions). Returns
    {"duration_s", "episodes", "seed", "num_steps", "closed_loop": {name: {metric: {mean, std, n}}},
     "open_loop": {...}, "nominal_drone": {name: {metric: value}}, "wall_s"}
    where nominal_drone holds the single nominal-coefficient flight each open-loop schedule came from
    (with `logs`, a dict, their FlightLogs are put there by name). All controllers fly side by side in
    one batch (fly_blocks), each on the same coefficient draws.
    """
    check_duration(duration_s)
    if int(episodes) != episodes or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    episodes = int(episodes)
    schedules = dict(schedules or {})
    if NOMINAL in controllers or NOMINAL in schedules:
        raise ConfigError(f"{NOMINAL!r} is reserved for the folded-wing baseline; rename that controller")
    clash = set(controllers) & set(schedules)
    if clash:
        raise ConfigError(f"names used both as controller and schedule: {sorted(clash)}; rename one")
    say = progress or (lambda msg: None)
    start = time.perf_counter()
    probe = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(duration_s,), randomize_coefs=False), flight)
    num_steps = int(probe.model.num_steps[0])
    for name, sched in schedules.items():
        schedules[name] = check_schedule(sched, num_steps, f"schedule {name!r}")
    entries = {NOMINAL: FOLDED, **controllers}
    result: dict = {
        "duration_s": float(duration_s),
        "episodes": episodes,
        "seed": seed,
        "num_steps": num_steps,
        "closed_loop": {},
        "open_loop": {},
        "nominal_drone": {},
    }
    say(f"closed loop: {', '.join(entries)}")
    flown = fly_blocks(entries, duration_s=duration_s, episodes=episodes, seed=seed, flight=flight)
    result["closed_loop"] = {name: m.summary() for name, (m, _) in flown.items()}
    if per_episode:  # the raw values, for paired differences (same drones, same order in every block)
        result["per_episode"] = {name: {k: getattr(m, k).tolist() for k in per_episode} for name, (m, _) in
                                 flown.items()}
    replays: dict[str, Factory] = {}
    if open_loop:
        say("open loop: nominal-drone flights")
        nominal = nominal_flights(entries, duration_s=duration_s, flight=flight)
        for name, (metrics, log, sched) in nominal.items():
            result["nominal_drone"][name] = {k: _json_float(v) for k, v in metrics.items()}
            replays[name] = schedule_factory(sched)
            if logs is not None:
                logs[name] = log
    replays.update({name: schedule_factory(sched) for name, sched in schedules.items()})
    if replays:
        say(f"open loop: replaying {', '.join(replays)}")
        flown = fly_blocks(replays, duration_s=duration_s, episodes=episodes, seed=seed, flight=flight)
        result["open_loop"] = {name: m.summary() for name, (m, _) in flown.items()}
    result["wall_s"] = time.perf_counter() - start
    return result


def check_duration(duration_s: float) -> None:
    """ConfigError unless T is a finite number > 0 s."""
    try:
        ok = math.isfinite(float(duration_s)) and float(duration_s) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"duration must be > 0 s, got {duration_s!r}; use e.g. 2.0, 2.3 or 2.6")


def _json_float(x: float) -> float | None:
    """NaN (e.g. the opening time of wings that never open) -> None, so the JSON stays strict."""
    return float(x) if math.isfinite(x) else None
