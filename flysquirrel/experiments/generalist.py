"""Beyond the paper: one closed-loop wing controller for a family of maneuvers (issue 12 item 6; docs/generalist.md).

The family (config.task.ManeuverConfig, drawn per episode): reference duration T 1.8-3.0 s and peak deceleration
pitch 50-80 deg (a 13 x 7 grid of references), a head- or tail-wind 1-cosine gust during the braking (|peak| <= 2
m/s), mass +-10 %, servo speed +-30 %, and the paper's lift/drag randomization. Every controller flies the same
E test maneuvers (seeded by seed + TEST_SEED_OFFSET: disjoint from the training draws, seed, and from the
validation draws, seed + 10000), side by side in one batch:

    nominal      wings always folded (the baseline of every gain)
    open         wings always open
    after-b      open at each maneuver's own t_B
    best fixed   open at t_B + delta for the one delta that maximizes the mean return over the test maneuvers
                 (a 1-D search, eval.oracle.search_family; chosen on the test draws themselves: the best any
                 single schedule can do there, a bound the learned controllers do not get)
    base         the pretrained Transformer-VAE alone (it sees the paper's 12 values of each state)
    generalist   the policy under test (`flysquirrel train --task generalist`)
    oracle       per maneuver, the best step schedule found with knowledge of that maneuver's draw (its
                 reference, gust, mass, servo speed and coefficients), eval.oracle.search_family

Cells: the return R of the env (5 v_B + 10 (v_B - v_E) - 0.275 sum |a_t - a_{t-1}|) and v_B - v_E, their paired
differences (same maneuvers) with standard errors, and each controller's share of the oracle's gain over
nominal, (X - nominal) / (oracle - nominal) x 100, on R and on v_B - v_E (the oracle maximizes R, so a
controller that brakes harder at the cost of v_B can pass 100 % on v_B - v_E).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping

import numpy as np
import torch

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrajectoryConfig, seeds
from flysquirrel.env import STATE_DIM, FlySquirrelVecEnv
from flysquirrel.errors import ConfigError
from flysquirrel.eval.controllers import Factory, policy_factory
from flysquirrel.eval.evaluate import BlockEnv
from flysquirrel.eval.oracle import search_family
from flysquirrel.experiments import cell, check_episodes, make_table
from flysquirrel.rollout import NEVER, EpisodeMetrics, fly_episode, paired_stats, relative_wings, stats

TEST_SEED_OFFSET = seeds.TEST
"""The test maneuvers are seeded by seed + this (config/seeds.py; training: seed, validation: seed + 10000)."""
ROWS = ("nominal", "open", "after-b", "best fixed", "base", "generalist", "oracle")
"""The table's built-in rows, in order (base only when the policy has one); further policies follow."""
COLUMNS = ("controller", "R", "R − nominal", "se(R − nominal)", "R − best fixed", "se(R − best fixed)",
           "v_B − v_E [m/s]", "(v_B − v_E) − nominal [m/s]", "se((v_B − v_E) − nominal)",
           "share of oracle gain, R [%]", "share of oracle gain, v_B − v_E [%]", "opening − t_B [s]")


class StatePrefix:
    """Flies a policy that reads the first `state_dim` values of each state (the base, a paper policy: 12) in an
    env whose states carry more (the maneuver's reference appended, tasks.family.MANEUVER_NAMES)."""

    state_dim = None
    """Any env state of at least `prefix` values (eval.controllers.policy_factory's check)."""

    def __init__(self, policy, state_dim: int) -> None:
        self.policy, self.prefix = policy, int(state_dim)

    def act(self, windows: torch.Tensor) -> torch.Tensor:
        return self.policy.act(windows[..., : self.prefix])


def flyable(policy) -> StatePrefix:
    """`policy` behind a StatePrefix of its own state size (WingPolicy.state_dim; 12 for anything else)."""
    return StatePrefix(policy, getattr(policy, "state_dim", STATE_DIM))


def relative_factory(open_rel_b, close_rel_d=NEVER) -> Factory:
    """A step schedule timed on each maneuver's reference (rollout.relative_wings): one offset for all
    maneuvers or one per maneuver, control steps."""

    def make(env) -> Callable:
        n = env.num_envs
        as_t = lambda x: torch.as_tensor(np.broadcast_to(np.asarray(x), (n,)).copy(), device=env.device)  # noqa: E731
        return relative_wings(env, as_t(open_rel_b), as_t(close_rel_d))

    return make


def fly_family(factories: Mapping[str, Factory], *, env_cfg: EnvConfig, seed: int,
               flight: FlightConfig) -> dict[str, EpisodeMetrics]:
    """Every controller on the same env_cfg.num_envs = E maneuvers, in one batch of C x E envs (block c =
    controller c, env j of every block = maneuver j): name -> its metrics (E,)."""
    names, e = list(factories), env_cfg.num_envs
    env = FlySquirrelVecEnv(dataclasses.replace(env_cfg, num_envs=len(names) * e, coef_repeat=len(names)), flight,
                            seed=seed)
    ctrls = [factories[name](BlockEnv(env, i * e, (i + 1) * e)) for i, name in enumerate(names)]

    def wings(obs, step):
        return torch.cat([ctrl(obs[i * e: (i + 1) * e], step[i * e: (i + 1) * e]).reshape(e)
                          for i, ctrl in enumerate(ctrls)])

    metrics, _ = fly_episode(env, wings, seed=seed, record=False)
    return {name: metrics.rows(slice(i * e, (i + 1) * e)) for i, name in enumerate(names)}


def run_generalist(
    policy,
    *,
    base=None,
    others: Mapping[str, object] | None = None,
    episodes: int = 256,
    seed: int = 0,
    flight: FlightConfig = FlightConfig(),
    maneuvers: ManeuverConfig = ManeuverConfig(),
    coarse: int = 4,
    open_window_s: tuple[float, float] = (-0.6, 0.3),
    trajectory: TrajectoryConfig = TrajectoryConfig(),
    log: Callable[[str], None] | None = None,
) -> dict:
    """The generalist table (module docstring) for `policy` (a WingPolicy; its base flies as the base row unless
    `base` is given) and further policies `others` (name -> policy), on `episodes` test maneuvers."""
    check_episodes(episodes)
    others = dict(others or {})
    clash = set(others) & set(ROWS)
    if clash:
        raise ConfigError(f"policy names {sorted(clash)} are built-in rows of the generalist table; rename them")
    say = log or (lambda msg: None)
    start = time.perf_counter()
    test_seed = seed + TEST_SEED_OFFSET
    env_cfg = EnvConfig(num_envs=episodes, maneuvers=maneuvers, trajectory=trajectory)
    say(f"oracle: searching step schedules on {episodes} test maneuvers ...")
    found = search_family(maneuvers, episodes=episodes, seed=test_seed, flight=flight, coarse=coarse,
                          open_window_s=open_window_s, trajectory=trajectory)
    fixed, oracle = found["fixed"], found["oracle"]
    base = base if base is not None else getattr(policy, "base", None)
    factories: dict[str, Factory] = {
        "nominal": relative_factory(NEVER),
        "open": relative_factory(-NEVER),
        "after-b": relative_factory(0),
        "best fixed": relative_factory(fixed["open_rel_b_steps"]),
    }
    if base is not None:
        factories["base"] = policy_factory(flyable(base))
    factories["generalist"] = policy_factory(flyable(policy))
    factories["oracle"] = relative_factory(
        oracle["open_rel_b_steps"], [NEVER if c is None else c for c in oracle["close_rel_d_steps"]])
    factories.update({name: policy_factory(flyable(p)) for name, p in others.items()})
    say(f"flying {', '.join(factories)} on the test maneuvers ...")
    flown = fly_family(factories, env_cfg=env_cfg, seed=test_seed, flight=flight)
    ret = {name: m.episode_return for name, m in flown.items()}
    dv = {name: m.decreased_velocity for name, m in flown.items()}
    replay_diff = float(np.max(np.abs(ret["oracle"] - np.asarray(oracle["returns"]))))
    gain_r = float(np.mean(ret["oracle"] - ret["nominal"]))
    gain_dv = float(np.mean(dv["oracle"] - dv["nominal"]))
    rows, data_rows = [], {}
    for name, m in flown.items():
        vs_nominal = {"return": paired_stats(ret[name], ret["nominal"]),
                      "decreased_velocity": paired_stats(dv[name], dv["nominal"])}
        vs_fixed = {"return": paired_stats(ret[name], ret["best fixed"]),
                    "decreased_velocity": paired_stats(dv[name], dv["best fixed"])}
        vs_oracle = {"return": paired_stats(ret[name], ret["oracle"]),
                     "decreased_velocity": paired_stats(dv[name], dv["oracle"])}
        share = {"return": _share(vs_nominal["return"]["mean"], gain_r),
                 "decreased_velocity": _share(vs_nominal["decreased_velocity"]["mean"], gain_dv)}
        summary = {k: stats(getattr(m, k)) for k in ("episode_return", "decreased_velocity", "v_B", "v_E",
                                                     "opening_time_rel_b_s", "mean_action_accel")}
        data_rows[name] = {**summary, "vs_nominal": vs_nominal, "vs_best_fixed": vs_fixed, "vs_oracle": vs_oracle,
                           "oracle_share_pct": share}
        rows.append([_label(name, fixed), cell(summary["episode_return"]["mean"]),
                     cell(vs_nominal["return"]["mean"]), cell(vs_nominal["return"]["se"]),
                     cell(vs_fixed["return"]["mean"]), cell(vs_fixed["return"]["se"]),
                     cell(summary["decreased_velocity"]["mean"]), cell(vs_nominal["decreased_velocity"]["mean"]),
                     cell(vs_nominal["decreased_velocity"]["se"]), cell(share["return"]),
                     cell(share["decreased_velocity"]), cell(summary["opening_time_rel_b_s"]["mean"])])
    description = (
        f"The generalist on {episodes} test maneuvers of the family (seed {test_seed}): T uniform on "
        f"{maneuvers.duration_range_s[0]:g}-{maneuvers.duration_range_s[1]:g} s ({maneuvers.duration_steps} values), "
        f"peak deceleration pitch {maneuvers.decel_pitch_range_deg[0]:g}-{maneuvers.decel_pitch_range_deg[1]:g} deg "
        f"({maneuvers.decel_pitch_steps} values), a braking gust of peak U(-{maneuvers.gust_peak_max_m_s:g}, "
        f"{maneuvers.gust_peak_max_m_s:g}) m/s, mass x U{tuple(maneuvers.mass_scale_range)}, servo speed x "
        f"U{tuple(maneuvers.servo_rate_scale_range)}, lift/drag x U(0.5, 1.5); every controller on the same "
        f"maneuvers. R = 5 v_B + 10 (v_B - v_E) - 0.275 sum |a_t - a_(t-1)|; differences are paired, with standard "
        f"errors. Best fixed: open at t_B {fixed['open_rel_b_s']:+.3f} s for every maneuver (the best single "
        "opening time relative to B on these maneuvers). Oracle: per maneuver, the best step schedule found "
        "knowing that maneuver's reference and disturbances. Share of oracle gain = (X - nominal) / (oracle - "
        "nominal) x 100."
    )
    data = {
        "episodes": episodes, "seed": seed, "test_seed": test_seed, "maneuvers": dataclasses.asdict(maneuvers),
        "best_fixed_open_rel_b_s": fixed["open_rel_b_s"], "best_fixed_candidates": fixed["candidates"],
        "oracle_gain": {"return": gain_r, "decreased_velocity": gain_dv},
        "oracle_schedules": {"open_rel_b_steps": oracle["open_rel_b_steps"],
                             "close_rel_d_steps": oracle["close_rel_d_steps"]},
        "oracle_replay_max_abs_diff": replay_diff, "schedules_flown": found["schedules_flown"],
        "controllers": data_rows, "draws": found["maneuvers"],
        "per_episode": {name: {"return": ret[name].tolist(), "decreased_velocity": dv[name].tolist()}
                        for name in flown},
        "wall_s": time.perf_counter() - start,
    }
    return make_table("Generalist wing controller on the maneuver family", description, COLUMNS, rows, data)


def _share(gain: float | None, oracle_gain: float) -> float | None:
    """gain / oracle_gain x 100; None when either is missing or the oracle gains nothing."""
    if gain is None or not abs(oracle_gain) > 1e-9:
        return None
    return 100.0 * gain / oracle_gain


def _label(name: str, fixed: dict) -> str:
    if name == "best fixed":
        return f"best fixed (open at t_B {fixed['open_rel_b_s']:+.3f} s)"
    return {"nominal": "nominal (folded)", "open": "always open", "after-b": "open at t_B (after-b)",
            "oracle": "oracle (per maneuver)"}.get(name, name)


# ---------------------------------------------------------------------- the out folder

RESULTS_NAME, TABLE_NAME, PLOT_NAME = "results.json", "table.md", "generalist.png"
"""The files `write_generalist` puts in the out folder."""


def markdown_table(table: dict) -> str:
    """The table dict as a GitHub markdown table, with its title and description."""

    def fmt(x) -> str:  # 4 decimals below 0.1: the margins over the best fixed schedule are ~0.002 of return
        if isinstance(x, float):
            return f"{x:.4f}" if 0 < abs(x) < 0.1 else f"{x:.3f}"
        return str(x)

    lines = [f"### {table['title']}", "", "| " + " | ".join(table["columns"]) + " |",
             "|" + "|".join("---" for _ in table["columns"]) + "|"]
    lines += ["| " + " | ".join(fmt(c) for c in row) + " |" for row in table["rows"]]
    return "\n".join([*lines, "", table["description"], ""])


def plot_generalist(table: dict, path) -> None:
    """Three panels from the table's data: every controller's gain over folded on R and on v_B - v_E (paired
    mean +- 1 standard error, the oracle's gain dashed), and the generalist's paired difference to the best fixed
    schedule per test maneuver against the maneuver's duration (colour: the braking gust). Written atomically."""
    from matplotlib.figure import Figure

    from flysquirrel.io import atomic_path

    data = table["data"]
    ctrl = data["controllers"]
    names = [n for n in ctrl if n != "nominal"]
    fig = Figure(figsize=(11.0, 3.6), constrained_layout=True)
    axes = fig.subplots(1, 3)
    for ax, key, label in ((axes[0], "return", "R − folded"), (axes[1], "decreased_velocity",
                                                               "(v_B − v_E) − folded [m/s]")):
        means = [ctrl[n]["vs_nominal"][key]["mean"] for n in names]
        ses = [ctrl[n]["vs_nominal"][key]["se"] or 0.0 for n in names]
        colors = ["C3" if n == "generalist" else "C2" if n == "oracle" else "C1" if n == "best fixed" else "C0"
                  for n in names]
        ax.bar(range(len(names)), [m if m is not None else 0.0 for m in means], yerr=ses, color=colors, capsize=3)
        ax.axhline(data["oracle_gain"][key], color="C2", ls="--", lw=1)
        ax.set_xticks(range(len(names)), names, rotation=35, ha="right", fontsize=8)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        finite = [m for m in means if m is not None]
        if finite:  # zoom on the learned and scheduled controllers (always open may lose far more)
            top = max(finite + [data["oracle_gain"][key]])
            ax.set_ylim(min(0.0, min(finite)) - 0.1 * abs(top), 1.15 * top)
    per = data["per_episode"]
    diff = np.asarray(per["generalist"]["return"], dtype=float) - np.asarray(per["best fixed"]["return"], dtype=float)
    draws = data["draws"]
    gust = max(float(data["maneuvers"]["gust_peak_max_m_s"]), 1e-3)
    sc = axes[2].scatter(draws["duration_s"], diff, c=draws["gust_peak_m_s"], cmap="coolwarm", s=10,
                         vmin=-gust, vmax=gust)
    axes[2].axhline(0.0, color="k", lw=0.8)
    axes[2].set_xlabel("reference duration T [s]", fontsize=9)
    axes[2].set_ylabel("R(generalist) − R(best fixed)", fontsize=9)
    axes[2].grid(alpha=0.3)
    fig.colorbar(sc, ax=axes[2], label="braking gust peak [m/s] (+ tail wind)")
    fig.suptitle(f"generalist on {data['episodes']} test maneuvers of the family (paired, ± 1 s.e.; dashed: "
                 "per-maneuver oracle)", fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120, format="png")


def write_generalist(table: dict, out) -> dict[str, str]:
    """results.json (the table dict), table.md and generalist.png into the folder `out`, all at once
    (io.atomic_dir: a failure leaves `out` as it was). The caller checks consent to replace `out`."""
    from pathlib import Path

    from flysquirrel.io import atomic_dir, write_json, write_text

    out = Path(out)
    with atomic_dir(out) as tmp:
        write_json(tmp / RESULTS_NAME, table)
        write_text(tmp / TABLE_NAME, markdown_table(table))
        plot_generalist(table, tmp / PLOT_NAME)
    return {name: str(out / name) for name in (RESULTS_NAME, TABLE_NAME, PLOT_NAME)}
