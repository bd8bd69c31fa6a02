"""The oracle: the best open-loop wing schedule, the yardstick for every controller's gain over nominal.

Family: step schedules a_t = 1 for t_open <= t < t_close, else 0, on the 240 Hz control grid (t_close may
be "never"): the shape the paper's residual policy and the pilots fly, and the optimum the reward favours
(each switch costs the action-rate penalty once; a partial opening only trades drag before B for drag after
it). Every candidate flies the same drones side by side (one batch, the same lift/drag draws), and is
scored on the reward PPO optimizes, R = 5 v_B + 10 (v_B - v_E) - 0.275 sum |a_t - a_{t-1}| (the env's own
episode return). The search is exact on the grid, in three passes:

    1. t_open every `coarse` steps over t_B + open_window_s, never closing;
    2. t_open at every step within +-coarse of the best;
    3. t_close every `coarse` steps after the opening (and "never"), then every step around the best.

`search(..., randomize=False, episodes=1)` is the oracle of the nominal drone; with randomized draws it is
the best single schedule for the drone population (what an open-loop controller can do at most). The
schedule is found on one set of draws (`seed`) and is then flown like any controller on the test draws
(`schedule_factory(result["schedule"])`).

The maneuver family (`search_family`, EnvConfig.maneuvers; docs/generalist.md): each maneuver flies its own
reference, so a schedule is timed relative to that reference, t_open = t_B + open and t_close = t_D + close
(`relative_wings`). All maneuvers x candidates fly in one batch (block c = candidate c, env j of a block =
maneuver j, the same draws in every block), in passes:

    1. open every `coarse` steps over t_B + open_window_s, never closing (shared by all maneuvers);
    2. every step within +-coarse of the best mean: the best single fixed schedule of the family (1-D);
    3. per maneuver, every step within +-coarse of its own best opening;
    4. per maneuver, closing every `coarse` steps from t_D - 4 coarse to the end, then every step around
       its best.

The per-maneuver oracle is, for each maneuver, the best of every schedule it flew (the fixed schedule's
included), so it is never below the fixed schedule on any maneuver: it knows that maneuver's disturbance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, RewardConfig, TrajectoryConfig, seeds
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.rollout import NEVER, fly_episode, fly_relative, schedule_wings, stats


def step_schedule(num_steps: int, open_step: int, close_step: int | None = None) -> np.ndarray:
    """(num_steps,) float64: 1 for open_step <= k < close_step (None: to the end), else 0."""
    a = np.zeros(num_steps)
    a[max(open_step, 0) : num_steps if close_step is None else max(close_step, 0)] = 1.0
    return a


def fly_schedules(schedules: np.ndarray, *, duration_s: float, episodes: int, seed: int,
                  flight: FlightConfig, randomize: bool, reward: RewardConfig, fast: bool = True) -> np.ndarray:
    """Episode returns (C, episodes) of C schedules (C, K), all flown in one batch on the same draws.
    fast: many steps per call (rollout.fly_episode's open-loop path, the same returns bit for bit)."""
    c = schedules.shape[0]
    env = FlySquirrelVecEnv(
        EnvConfig(num_envs=c * episodes, durations_s=(duration_s,), randomize_coefs=randomize, coef_repeat=c,
                  reward=reward),
        flight, seed=seed,
    )
    rows = np.repeat(schedules, episodes, axis=0)  # env i flies schedule i // episodes
    metrics, _ = fly_episode(env, schedule_wings(rows, env), seed=seed, record=False, fast=fast)
    return metrics.episode_return.reshape(c, episodes)


def search(
    duration_s: float,
    *,
    episodes: int = 64,
    seed: int = 1000,
    flight: FlightConfig = FlightConfig(),
    randomize: bool = True,
    reward: RewardConfig = RewardConfig(),
    open_window_s: tuple[float, float] = (-0.6, 0.3),
    coarse: int = 4,
    close: bool = True,
    fast: bool = True,
) -> dict:
    """The best step schedule (module docstring): {"open_step", "close_step", "open_rel_b_s",
    "close_rel_d_s", "return" (stats over the search draws), "schedule" (K,) list, "candidates"}.
    fast: fly the candidates many steps per call (`fly_schedules`; the same result bit for bit)."""
    if episodes < 1 or coarse < 1:
        raise ConfigError(f"oracle: episodes and coarse must be >= 1, got {episodes}, {coarse}")
    probe = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(duration_s,), randomize_coefs=False), flight)
    k, dt = int(probe.model.num_steps[0]), probe.model.dt_s
    step_at_b = int(probe.model.step_at_b[0])
    step_at_d = math.ceil(probe.model.times[0].t_d / dt - 1e-9)
    kw = {"duration_s": duration_s, "episodes": episodes, "seed": seed, "flight": flight, "randomize": randomize,
          "reward": reward, "fast": fast}
    tried: dict[tuple[int, int | None], np.ndarray] = {}

    def best_of(pairs: Sequence[tuple[int, int | None]]) -> tuple[int, int | None]:
        new = [p for p in dict.fromkeys(pairs) if p not in tried]
        if new:
            returns = fly_schedules(np.stack([step_schedule(k, o, c) for o, c in new]), **kw)
            tried.update(zip(new, returns, strict=True))
        return max(pairs, key=lambda p: float(tried[p].mean()))

    lo = max(1, step_at_b + round(open_window_s[0] / dt))
    hi = min(k - 1, step_at_b + round(open_window_s[1] / dt))
    o, _ = best_of([(s, None) for s in range(lo, hi + 1, coarse)])
    o, _ = best_of([(s, None) for s in range(max(lo, o - coarse), min(hi, o + coarse) + 1)])
    c = None
    if close:
        _, c = best_of([(o, None), *((o, s) for s in range(max(o + 1, step_at_d - 4 * coarse), k, coarse))])
        if c is not None:
            _, c = best_of([(o, None), *((o, s) for s in range(max(o + 1, c - coarse), min(k, c + coarse + 1)))])
    best = (o, c)
    return {
        "duration_s": float(duration_s),
        "randomized": randomize,
        "episodes": episodes,
        "seed": seed,
        "open_step": o,
        "close_step": c,
        "open_rel_b_s": (o - step_at_b) * dt,
        "close_rel_d_s": None if c is None else (c - step_at_d) * dt,
        "return": stats(tried[best]),
        "schedule": step_schedule(k, o, c).tolist(),
        "candidates": [{"open_rel_b_s": (p[0] - step_at_b) * dt,
                        "close_rel_d_s": None if p[1] is None else (p[1] - step_at_d) * dt,
                        "return_mean": float(r.mean())} for p, r in sorted(tried.items(), key=lambda x: x[0][0])],
    }


def refine_cmaes(duration_s: float, start: dict, *, episodes: int = 64, seed: int = 1000,
                 flight: FlightConfig = FlightConfig(), reward: RewardConfig = RewardConfig(),
                 generations: int = 12, popsize: int = 12) -> dict:
    """CMA-ES (the `cma` package) over a wider family than steps, started at the step oracle `start`: an
    opening ramp from t_open over `ramp` s up to `level`, held until t_close (continuous times, the schedule
    sampled on the control grid). Returns the best found with its returns; when it does not beat the step
    schedule, that is the evidence the step family holds the optimum."""
    import cma

    probe = FlySquirrelVecEnv(EnvConfig(num_envs=1, durations_s=(duration_s,), randomize_coefs=False), flight)
    k, dt = int(probe.model.num_steps[0]), probe.model.dt_s
    t = np.arange(k) * dt
    t_close0 = (start["close_step"] or k) * dt

    def schedule(x: np.ndarray) -> np.ndarray:
        t_open, ramp, level, t_close = x[0], max(x[1], 1e-3), float(np.clip(x[2], 0.0, 1.0)), x[3]
        a = level * np.clip((t - t_open) / ramp, 0.0, 1.0)
        return np.where(t < t_close, a, 0.0)

    x0 = [start["open_step"] * dt, 0.01, 1.0, t_close0]
    es = cma.CMAEvolutionStrategy(x0, 0.05, {"popsize": popsize, "maxiter": generations,
                                             "seed": seeds.stream(seed, seeds.CMA), "verbose": -9,
                                             "bounds": [[0, 1e-3, 0, 0], [k * dt, 0.5, 1, k * dt]]})
    best_x, best_r = np.asarray(x0), -np.inf
    while not es.stop():
        xs = es.ask()
        returns = fly_schedules(np.stack([schedule(np.asarray(x)) for x in xs]), duration_s=duration_s,
                                episodes=episodes, seed=seed, flight=flight, randomize=True, reward=reward)
        means = returns.mean(axis=1)
        es.tell(xs, (-means).tolist())
        if means.max() > best_r:
            best_r, best_x = float(means.max()), np.asarray(xs[int(means.argmax())])
    return {"x": {"t_open_s": float(best_x[0]), "ramp_s": float(best_x[1]), "level": float(best_x[2]),
                  "t_close_s": float(best_x[3])}, "return_mean": best_r,
            "step_return_mean": start["return"]["mean"], "schedule": schedule(best_x).tolist(),
            "evaluations": int(es.countevals)}




# ---------------------------------------------------------------------- the maneuver family


def maneuver_draws(env_cfg: EnvConfig, *, seed: int, flight: FlightConfig) -> dict[str, list[float]]:
    """The E = env_cfg.num_envs maneuvers the seed draws (what every block of a family flight meets)."""
    env = FlySquirrelVecEnv(env_cfg, flight, seed=seed)
    env.reset(seed=seed)
    m, refs = env.maneuver, env.cfg.maneuvers.references
    idx = m.ref_idx.tolist()
    return {"duration_s": [refs[i][0] for i in idx], "decel_pitch_deg": [refs[i][1] for i in idx],
            "mass_scale": m.mass_scale.tolist(), "servo_rate_scale": m.servo_rate_scale.tolist(),
            "gust_peak_m_s": m.gust_peak_m_s.tolist(), "k_L": env.coef_scale[:, 0].tolist(),
            "k_D": env.coef_scale[:, 1].tolist()}


def search_family(
    maneuvers: ManeuverConfig = ManeuverConfig(),
    *,
    episodes: int = 256,
    seed: int = 20_000,
    flight: FlightConfig = FlightConfig(),
    randomize: bool = True,
    reward: RewardConfig = RewardConfig(),
    open_window_s: tuple[float, float] = (-0.6, 0.3),
    coarse: int = 4,
    close: bool = True,
    trajectory: TrajectoryConfig = TrajectoryConfig(),
    fast: bool = True,
) -> dict:
    """The best single fixed schedule of the family and the per-maneuver oracle on E = episodes maneuver draws
    (module docstring). Returns {"fixed": {"open_rel_b_steps", "open_rel_b_s", "returns" (E,), "return",
    "candidates"}, "oracle": {"open_rel_b_steps" (E,), "close_rel_d_steps" (E,, None: never), "returns" (E,),
    "return"}, "maneuvers": maneuver_draws, "schedules_flown"}. fast: as `search`."""
    if episodes < 1 or coarse < 1:
        raise ConfigError(f"oracle: episodes and coarse must be >= 1, got {episodes}, {coarse}")
    env_cfg = EnvConfig(num_envs=episodes, randomize_coefs=randomize, reward=reward, maneuvers=maneuvers,
                        trajectory=trajectory)
    dt = flight.sim.control_dt_s
    lo, hi = round(open_window_s[0] / dt), round(open_window_s[1] / dt)
    e = episodes
    opens: list[np.ndarray] = []  # (C, E) per pass, with their closes and returns
    closes: list[np.ndarray] = []
    returns: list[np.ndarray] = []

    def fly(o: np.ndarray, c: np.ndarray) -> np.ndarray:
        r = fly_relative(o, c, env_cfg=env_cfg, seed=seed, flight=flight, fast=fast)
        opens.append(o), closes.append(c), returns.append(r)
        return r

    def shared(offsets) -> np.ndarray:  # the same opening for every maneuver, never closing: (C, E)
        return np.repeat(np.asarray(offsets, dtype=np.int64)[:, None], e, axis=1)

    coarse_open = np.arange(lo, hi + 1, coarse)
    r1 = fly(shared(coarse_open), np.full((coarse_open.size, e), NEVER))
    best = int(coarse_open[int(r1.mean(axis=1).argmax())])
    fine = np.array([s for s in range(max(lo, best - coarse), min(hi, best + coarse) + 1) if s not in coarse_open])
    r2 = fly(shared(fine), np.full((fine.size, e), NEVER)) if fine.size else np.zeros((0, e))
    fixed_open = np.concatenate((coarse_open, fine))
    fixed_ret = np.concatenate((r1, r2))
    f = int(fixed_ret.mean(axis=1).argmax())
    order = np.argsort(fixed_open)

    # 3. per maneuver, every step around its own best opening
    own = fixed_open[fixed_ret.argmax(axis=0)]  # (E,)
    shifts = np.array([k for k in range(-coarse, coarse + 1) if k != 0])
    fly(np.clip(own[None, :] + shifts[:, None], lo, hi), np.full((shifts.size, e), NEVER))

    def best_so_far() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        o, c, r = np.concatenate(opens), np.concatenate(closes), np.concatenate(returns)
        k = r.argmax(axis=0)
        cols = np.arange(e)
        return o[k, cols], c[k, cols], r[k, cols]

    o_best, c_best, r_best = best_so_far()
    if close:  # 4. closing times for each maneuver's best opening
        rest = round(env_cfg.trajectory.rest_s / dt)
        close_at = np.arange(-4 * coarse, rest, coarse)
        fly(np.repeat(o_best[None, :], close_at.size, axis=0), np.repeat(close_at[:, None], e, axis=1))
        o_best, c_best, r_best = best_so_far()
        closing = c_best != NEVER
        if closing.any():
            c_fine = np.where(closing[None, :], c_best[None, :] + shifts[:, None], NEVER)
            fly(np.repeat(o_best[None, :], shifts.size, axis=0), c_fine)
            o_best, c_best, r_best = best_so_far()
    return {
        "episodes": e,
        "seed": seed,
        "randomized": randomize,
        "open_window_s": list(open_window_s),
        "coarse": coarse,
        "fixed": {
            "open_rel_b_steps": int(fixed_open[f]),
            "open_rel_b_s": float(fixed_open[f] * dt),
            "returns": fixed_ret[f].tolist(),
            "return": stats(fixed_ret[f]),
            "at_window_edge": bool(fixed_open[f] in (lo, hi)),
            "candidates": [{"open_rel_b_s": float(fixed_open[i] * dt), "return_mean": float(fixed_ret[i].mean())}
                           for i in order],
        },
        "oracle": {
            "open_rel_b_steps": o_best.tolist(),
            "close_rel_d_steps": [None if c == NEVER else int(c) for c in c_best],
            "returns": r_best.tolist(),
            "return": stats(r_best),
            "at_window_edge": int(np.isin(o_best, (lo, hi)).sum()),
        },
        "maneuvers": maneuver_draws(env_cfg, seed=seed, flight=flight),
        "schedules_flown": int(sum(r.size for r in returns)),
    }
