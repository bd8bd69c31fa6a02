"""An event-triggered wing controller for the maneuver family, fitted by direct policy search (docs/generalist.md).

The policy reads the current state s_t (15 values: the paper's 12 and the maneuver's reference,
tasks.family.MANEUVER_NAMES)
at every control step and opens the wings the first time

    t - t_B  >=  clip(theta_0 + sum_i theta_i z_i(s_t), window_s)        z_i = (phi_i(s_t) - mean_i) / std_i

then keeps them open (the latch is the observed previous command, s_t's prev_action >= 0.5). phi (FEATURES) are the
reference (T, peak pitch and their products) and the measured flight state (body velocity, pitch rate, gravity in the
body frame): a heavier drone or a slower acceleration shows in them before B, so the opening time can follow what
the drone measures, not only the reference it was given. theta_i = 0 for i >= 1 is the fixed schedule "open at
t_B + theta_0" for every maneuver.

Why a direct search and not a gradient: the opening step is a step function of theta, and on this family the whole
headroom over the best fixed schedule is 0.007 of return (docs/generalist.md), far below what PPO's exploration
noise resolves. The search is exact instead: every training maneuver is flown once with the wings folded (recording
its states, which are what the policy sees up to its opening) and once per opening step of the window (the return
of opening there and never closing), so the return of any theta is a table look-up, J(theta) = mean_j
R_j(k_j(theta)); CMA-ES (the `cma` package) maximizes it from theta = (best fixed, 0, ...). The fitted theta is kept
only if it beats that start on a separate set of validation maneuvers, so the result is never worse than the best
fixed schedule it starts from on validation.

File ``policy.pt`` (torch.load(weights_only=True)): {"kind": "flysquirrel.triggerpolicy/1", "features", "theta",
"feature_mean", "feature_std", "window_s", "metrics"}.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrajectoryConfig, TriggerConfig, seeds
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.learn.vae import atomic_save
from flysquirrel.rollout import NEVER, fly_episode, fly_relative
from flysquirrel.tasks.brake import PREV_ACTION, STATE_DIM, STATE_NAMES
from flysquirrel.tasks.family import MANEUVER_NAMES

KIND = "flysquirrel.triggerpolicy/1"
STATE_NAMES_15 = (*STATE_NAMES, *MANEUVER_NAMES)
TIME_REL_B = STATE_NAMES_15.index("time_rel_b_s")
FEATURES = ("T", "pitch", "T^2", "T*pitch", "pitch^2", "vel_b_x", "vel_b_z", "ang_vel_b_y", "gravity_b_x",
            "gravity_b_z")
"""phi(s_t): the maneuver's reference (T s, peak pitch rad) to second order and the measured flight state."""


def features(states: Tensor) -> Tensor:
    """phi (FEATURES) of states (..., 15) -> (..., len(FEATURES))."""
    col = {name: states[..., STATE_NAMES_15.index(name)] for name in ("vel_b_x", "vel_b_z", "ang_vel_b_y",
                                                                      "gravity_b_x", "gravity_b_z")}
    t = states[..., STATE_NAMES_15.index("ref_duration_s")]
    p = states[..., STATE_NAMES_15.index("ref_decel_pitch")]
    return torch.stack((t, p, t * t, t * p, p * p, col["vel_b_x"], col["vel_b_z"], col["ang_vel_b_y"],
                        col["gravity_b_x"], col["gravity_b_z"]), dim=-1)


class TriggerPolicy:
    """windows (N, 3, 15) -> a_t (N,) in {0, 1} (module docstring). Deterministic and stateless (the latch is the
    observed previous command), so it flies anywhere a policy flies on the maneuver family."""

    state_dim = STATE_DIM + len(MANEUVER_NAMES)
    mode = "trigger"

    def __init__(self, theta: Sequence[float], feature_mean: Sequence[float], feature_std: Sequence[float],
                 window_s: tuple[float, float], metrics: dict | None = None) -> None:
        self.theta = torch.as_tensor(np.asarray(theta, dtype=np.float64))
        self.feature_mean = torch.as_tensor(np.asarray(feature_mean, dtype=np.float64))
        self.feature_std = torch.as_tensor(np.asarray(feature_std, dtype=np.float64))
        if self.theta.shape != (len(FEATURES) + 1,) or self.feature_mean.shape != (len(FEATURES),) \
                or self.feature_std.shape != (len(FEATURES),) or not bool((self.feature_std > 0).all()):
            raise DataError(f"trigger policy: theta needs {len(FEATURES) + 1} values, the feature mean and std "
                            f"{len(FEATURES)} each (std > 0)")
        self.window_s = (float(window_s[0]), float(window_s[1]))
        if not self.window_s[0] < self.window_s[1]:
            raise DataError(f"trigger policy: window_s {self.window_s} needs lo < hi")
        self.metrics = dict(metrics or {})

    def threshold_s(self, states: Tensor) -> Tensor:
        """The opening threshold on t - t_B, s, for states (..., 15)."""
        z = (features(states.to(torch.float64)) - self.feature_mean) / self.feature_std
        return (self.theta[0] + z @ self.theta[1:]).clamp(*self.window_s)

    def act(self, windows: Tensor) -> Tensor:
        s = windows.reshape(windows.shape[0], -1)[:, -self.state_dim:]  # s_t, the newest state (any history)
        fire = (s[:, TIME_REL_B].to(torch.float64) >= self.threshold_s(s)) | (s[:, PREV_ACTION] >= 0.5)
        return fire.to(windows.dtype)


def trigger_dict(policy: TriggerPolicy) -> dict:
    return {"kind": KIND, "features": list(FEATURES), "theta": policy.theta.clone(),
            "feature_mean": policy.feature_mean.clone(), "feature_std": policy.feature_std.clone(),
            "window_s": list(policy.window_s), "metrics": policy.metrics}


def save_trigger_policy(policy: TriggerPolicy, path: Path) -> None:
    """Write ``policy.pt`` atomically."""
    atomic_save(trigger_dict(policy), Path(path))


def trigger_from_dict(ckpt: dict, path: Path) -> TriggerPolicy:
    fix = "point to a policy.pt written by `flysquirrel train --task generalist --method trigger`"
    if list(ckpt.get("features", [])) != list(FEATURES):
        raise DataError(f"{path}: trigger policy with features {ckpt.get('features')}, this version reads "
                        f"{list(FEATURES)}; {fix}")
    try:
        return TriggerPolicy(ckpt["theta"].tolist(), ckpt["feature_mean"].tolist(), ckpt["feature_std"].tolist(),
                             tuple(ckpt["window_s"]), ckpt.get("metrics"))
    except (KeyError, TypeError, AttributeError) as err:
        raise DataError(f"{path}: inconsistent trigger-policy file ({type(err).__name__}: {err}); {fix}") from None


# ---------------------------------------------------------------------- the exact search


@dataclasses.dataclass(frozen=True)
class FamilyGrid:
    """E maneuvers, each flown folded and opened at each of K steps of the window (relative to its step at B):
    time_rel_b_s (E, K) and states (E, K, 15) of the folded flight at those steps (what a trigger sees before it
    fires), returns (E, K) of opening there and never closing."""

    rel_steps: np.ndarray
    time_rel_b_s: np.ndarray
    states: np.ndarray
    returns: np.ndarray
    seed: int

    @property
    def episodes(self) -> int:
        return int(self.returns.shape[0])


def fly_grid(maneuvers: ManeuverConfig, *, episodes: int, seed: int, window_s: tuple[float, float],
             flight: FlightConfig = FlightConfig(), trajectory: TrajectoryConfig = TrajectoryConfig(),
             max_envs: int = 16384, log: Callable[[str], None] | None = None) -> FamilyGrid:
    """The FamilyGrid of the E = `episodes` maneuvers `seed` draws (the env's own draws: every block of the batch
    meets the same maneuvers). The window's steps run one step past window_s on each side, so that the first
    step a threshold in window_s is reached at lies inside it."""
    dt = flight.sim.control_dt_s
    rel = np.arange(math.floor(window_s[0] / dt) - 1, math.ceil(window_s[1] / dt) + 2)
    cfg = EnvConfig(num_envs=episodes, maneuvers=maneuvers, trajectory=trajectory)
    env = FlySquirrelVecEnv(cfg, flight, seed=seed)
    states = torch.full((episodes, rel.size, env.state_dim), math.nan, dtype=torch.float64)

    def folded(obs: Tensor, step: Tensor) -> Tensor:
        k = step - env.step_at_b
        hit = (k >= int(rel[0])) & (k <= int(rel[-1]))
        if bool(hit.any()):
            rows = torch.nonzero(hit).reshape(-1)
            cols = k[rows] - int(rel[0])
            first = torch.isnan(states[rows, cols, 0])  # an env autoreset to its next episode is not recorded again
            rows, cols = rows[first], cols[first]
            states[rows, cols] = obs.reshape(-1, env.history, env.state_dim)[rows, -1].to(torch.float64)
        return torch.zeros(env.num_envs, dtype=env.dtype)

    fly_episode(env, folded, seed=seed, record=False)
    if bool(torch.isnan(states).any()):
        raise ConfigError(f"trigger window {window_s} s reaches outside some maneuver's flight; narrow it")
    opens = np.repeat(rel[:, None], episodes, axis=1)  # every opening step of the window for every maneuver
    grid_log = None if log is None else (lambda msg: log(f"trigger grid (seed {seed}): {msg}"))
    returns = fly_relative(opens, np.full_like(opens, NEVER), env_cfg=cfg, seed=seed, flight=flight,
                           max_envs=max_envs, log=grid_log)
    s = states.numpy()
    return FamilyGrid(rel_steps=rel, time_rel_b_s=s[..., TIME_REL_B], states=s,
                      returns=returns.T.astype(np.float64), seed=seed)


def opening_index(policy: TriggerPolicy, grid: FamilyGrid) -> np.ndarray:
    """(E,) the index into grid.rel_steps of the step each maneuver's trigger fires at (the wings are folded up to
    there, so the folded flight's states are what the policy sees)."""
    z = (features(torch.as_tensor(grid.states)) - policy.feature_mean) / policy.feature_std
    return _first_fire(policy.theta.numpy(), z.numpy(), grid, policy.window_s)


def grid_return(policy: TriggerPolicy, grid: FamilyGrid) -> np.ndarray:
    """(E,) the return each maneuver of the grid gets with `policy` (exact, a look-up)."""
    return grid.returns[np.arange(grid.episodes), opening_index(policy, grid)]


def _first_fire(theta: np.ndarray, z: np.ndarray, grid: FamilyGrid, window_s: tuple[float, float]) -> np.ndarray:
    fire = grid.time_rel_b_s >= np.clip(theta[0] + z @ theta[1:], *window_s)
    if not fire[:, -1].all():
        raise ConfigError("trigger: a threshold inside the window never fired on the grid (the grid does not span "
                          "its window); fly the grid with the policy's window_s")
    return fire.argmax(axis=1)


def fit_trigger(train: FamilyGrid, validation: FamilyGrid, *, window_s: tuple[float, float], seed: int = 0,
                generations: int = 150, popsize: int = 24, sigma0_s: float = 0.01,
                log: Callable[[str], None] | None = None) -> tuple[TriggerPolicy, dict]:
    """CMA-ES on J_train(theta) from theta = (the best fixed threshold on the training grid, 0, ...); the result is
    the fitted theta if it beats that start on the validation grid, else the start. Returns (policy, summary)."""
    import cma

    say = log or (lambda msg: None)
    feats = features(torch.as_tensor(train.states)).numpy().reshape(-1, len(FEATURES))
    mean, std = feats.mean(axis=0), feats.std(axis=0)
    std = np.where(std > 1e-12, std, 1.0)

    def policy(theta) -> TriggerPolicy:
        return TriggerPolicy(theta, mean, std, window_s)

    z_train = (feats.reshape(train.states.shape[:2] + (-1,)) - mean) / std
    rows = np.arange(train.episodes)

    def j_train(theta) -> float:
        return float(train.returns[rows, _first_fire(np.asarray(theta), z_train, train, window_s)].mean())

    fixed_candidates = np.unique(train.time_rel_b_s[(train.time_rel_b_s >= window_s[0])
                                                    & (train.time_rel_b_s <= window_s[1])])
    thetas0 = [np.r_[c, np.zeros(len(FEATURES))] for c in fixed_candidates]
    j0 = [j_train(t) for t in thetas0]
    start = thetas0[int(np.argmax(j0))]
    es = cma.CMAEvolutionStrategy(start, sigma0_s, {"popsize": popsize, "maxiter": generations,
                                                     "seed": seeds.stream(seed, seeds.CMA), "verbose": -9})
    history = []
    best_theta, best_j = start, max(j0)
    while not es.stop():
        xs = es.ask()
        js = [j_train(x) for x in xs]
        es.tell(xs, [-j for j in js])
        k = int(np.argmax(js))
        if js[k] > best_j:
            best_theta, best_j = np.asarray(xs[k]), js[k]
        history.append({"generation": es.countiter, "best_train_return": best_j,
                        "mean_train_return": float(np.mean(js))})
        if es.countiter % 25 == 0:
            say(f"trigger CMA-ES generation {es.countiter}: best train return {best_j:.4f} "
                f"(start {max(j0):.4f})")
    r_val_start = grid_return(policy(start), validation)
    r_val_fit = grid_return(policy(best_theta), validation)
    gain = r_val_fit - r_val_start
    keep = bool(gain.mean() > 0.0)
    chosen = best_theta if keep else start
    summary = {
        "train_episodes": train.episodes, "validation_episodes": validation.episodes,
        "train_seed": train.seed, "validation_seed": validation.seed, "window_s": list(window_s),
        "start_threshold_s": float(start[0]),
        "train_return": {"start": float(max(j0)), "fitted": best_j},
        "validation_return": {"start": float(r_val_start.mean()), "fitted": float(r_val_fit.mean()),
                              "fitted_minus_start": float(gain.mean()),
                              "se": float(gain.std(ddof=1) / math.sqrt(gain.size)) if gain.size > 1 else None},
        "kept": "fitted" if keep else "start (the fit did not beat the best fixed schedule on validation)",
        "theta": [float(x) for x in chosen], "features": list(FEATURES),
    }
    say(f"trigger: validation return {r_val_fit.mean():.4f} fitted vs {r_val_start.mean():.4f} best fixed "
        f"({gain.mean():+.4f}); kept the {'fitted' if keep else 'start'}")
    return TriggerPolicy(chosen, mean, std, window_s, metrics=summary), {**summary, "cma_history": history}


def train_trigger(cfg: TriggerConfig, *, out: Path, flight: FlightConfig = FlightConfig(),
                  maneuvers: ManeuverConfig = ManeuverConfig(), log: Callable[[str], None] | None = None) -> dict:
    """Fly the training and validation grids, fit, and write policy.pt, summary.json and metrics.csv (the CMA-ES
    history) into the run folder `out` (prepared by the caller). Returns the summary."""
    import time

    from flysquirrel.io import write_json, write_text

    say = log or (lambda msg: None)
    start = time.perf_counter()
    grids = {}
    for name, episodes, seed in (("training", cfg.episodes, cfg.seed),
                                 ("validation", cfg.validation_episodes, seeds.stream(cfg.seed, seeds.VALIDATION))):
        say(f"trigger: flying {episodes} {name} maneuvers (seed {seed}) folded and at every opening step ...")
        grids[name] = fly_grid(maneuvers, episodes=episodes, seed=seed, window_s=cfg.window_s, flight=flight,
                               log=say)
    policy, summary = fit_trigger(grids["training"], grids["validation"], window_s=cfg.window_s, seed=cfg.seed,
                                  generations=cfg.generations, popsize=cfg.popsize, log=say)
    history = summary.pop("cma_history")
    summary["episodes_flown"] = sum(g.returns.size + g.episodes for g in grids.values())
    summary["wall_s"] = time.perf_counter() - start
    policy.metrics = dict(summary)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    save_trigger_policy(policy, out / "policy.pt")
    write_json(out / "summary.json", summary)
    rows = ["generation,best_train_return,mean_train_return"]
    rows += [f"{h['generation']},{h['best_train_return']!r},{h['mean_train_return']!r}" for h in history]
    write_text(out / "metrics.csv", "\n".join(rows) + "\n")
    return summary
