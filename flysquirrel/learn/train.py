"""Residual (and naive) PPO for the wing controller on rsl_rl 5.5.1 (paper §III-B, SPEC §8).

The loop is rsl_rl's OnPolicyRunner.learn written out (act -> env.step -> process_env_step ->
compute_returns -> update, the same calls) so that this project controls what the runner does not
offer: an exact resume (the checkpoint holds the env, the RNG states and the value normalizer, so a
run killed with SIGKILL and resumed ends where an uninterrupted run would), atomic checkpoints, a
progress bar with v_B / v_E, the critic warm-up, and gloo for the 2-process CPU test of the
multi-GPU path. The algorithm, models, storage, normalizers and multi-GPU reductions are rsl_rl's.

Run folder: config.json, checkpoint.pt (latest, atomic), policy.pt (the deployable WingPolicy),
metrics.csv (one row per iteration), tb/ (TensorBoard), summary.json.

This module is the loop; its logging sinks (metrics.csv, TensorBoard, progress and log lines) are
learn/logger.py and what a checkpoint holds and restores is learn/checkpoint.py.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import io
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from flysquirrel.config import EnvConfig, FlightConfig, ManeuverConfig, TrainConfig, seeds
from flysquirrel.env import FlySquirrelVecEnv
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import write_json
from flysquirrel.learn.checkpoint import CHECKPOINT_KIND, restore, save_checkpoint
from flysquirrel.learn.logger import TrainLogger, progress_line, read_metrics  # noqa: F401  (re-exported)
from flysquirrel.learn.policy import WingPolicy, policy_dict, save_wing_policy
from flysquirrel.learn.ppo import WingPPO
from flysquirrel.learn.task import WingTaskEnv
from flysquirrel.learn.vae import atomic_save, frozen, load_base_policy, read_torch_file
from flysquirrel.rollout import fly_episode, policy_wings
from flysquirrel.sim.control import ControllerState
from flysquirrel.sim.dynamics import VehicleState
from flysquirrel.sim.flight import FlightState
from flysquirrel.tasks.family import ManeuverDraw

RUN_FILES = ("checkpoint.pt", "policy.pt", "metrics.csv", "summary.json", "config.json", "tb")


def rsl_rl_config(cfg: TrainConfig) -> dict:
    """The runner-style dict rsl_rl's constructors read (actor, critic, algorithm)."""
    num_mb = cfg.num_envs * cfg.steps_per_env // cfg.minibatch_size
    return {
        "num_steps_per_env": cfg.steps_per_env,
        "obs_groups": {"actor": ["policy"], "critic": ["policy"]},
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.hidden_dims),
            "activation": cfg.activation,
            "obs_normalization": True,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": cfg.resolved_init_std},
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(cfg.hidden_dims),
            "activation": cfg.activation,
            "obs_normalization": True,
        },
        "algorithm": {
            "class_name": "flysquirrel.learn.ppo:WingPPO",
            "num_learning_epochs": cfg.epochs,
            "num_mini_batches": num_mb,
            "clip_param": cfg.clip_param,
            "gamma": cfg.gamma,
            "lam": cfg.lam,
            "value_loss_coef": cfg.value_loss_coef,
            "entropy_coef": cfg.entropy_coef,
            "learning_rate": cfg.learning_rate,
            "max_grad_norm": 1.0,
            "schedule": "adaptive",
            "desired_kl": cfg.desired_kl,
            "value_normalization": cfg.value_normalization,
            "exploration_noise": cfg.exploration_noise,
            "noise_correlation_steps": cfg.noise_correlation_steps,
            "num_envs": cfg.num_envs,
            "noise_seed": seeds.stream(cfg.seed, seeds.NOISE),
        },
    }


def distributed_info() -> dict | None:
    """torchrun's environment -> rsl_rl's multi_gpu cfg (None when not distributed)."""
    world = int(os.getenv("WORLD_SIZE", "1"))
    if world <= 1:
        return None
    return {
        "global_rank": int(os.getenv("RANK", "0")),
        "local_rank": int(os.getenv("LOCAL_RANK", "0")),
        "world_size": world,
    }


def init_distributed(multi: dict | None, device: str) -> str:
    """Start the process group (gloo on CPU, nccl on CUDA: rsl_rl's runner only knows nccl) and return
    this rank's device."""
    if multi is None:
        return device
    if device.startswith("cuda"):
        device = f"cuda:{multi['local_rank']}"
        torch.cuda.set_device(multi["local_rank"])
    if not torch.distributed.is_initialized():
        backend = "nccl" if device.startswith("cuda") else "gloo"
        torch.distributed.init_process_group(backend, rank=multi["global_rank"], world_size=multi["world_size"])
    return device


def zero_last_layer(model) -> None:
    """Residual starts at zero: the actor's last Linear is zero, so iteration 0 flies the base alone."""
    last = [m for m in model.mlp if isinstance(m, torch.nn.Linear)][-1]
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.zeros_(last.bias)


@dataclass
class TrainResult:
    out: Path
    iterations: int
    wall_s: float
    last: dict
    history: list


def train(
    cfg: TrainConfig,
    *,
    out: Path,
    base_path: Path | None = None,
    resume: bool = False,
    progress: bool = True,
    flight: FlightConfig | None = None,
    log: Callable[[str], None] | None = None,
) -> TrainResult:
    """Train one wing policy into `out`; see the module docstring for the folder's contents.

    progress: a tqdm bar (on a terminal); log: called with one line every tenth of the run (plain logs)."""
    out = Path(out)
    multi = distributed_info()
    rank = multi["global_rank"] if multi else 0
    device = init_distributed(multi, cfg.device)
    if cfg.mode == "residual" and base_path is None:
        raise ConfigError("residual mode needs --base PATH (a model.pt from `flysquirrel pretrain`)")
    base = load_base_policy(base_path).to(device) if cfg.mode == "residual" else None
    ckpt_path = out / "checkpoint.pt"
    checkpoint = _load_checkpoint(ckpt_path, cfg) if resume else None

    torch.manual_seed(cfg.seed + rank)
    flight = flight or FlightConfig()
    flight = dataclasses.replace(flight, sim=dataclasses.replace(flight.sim, device=device))
    drone = FlySquirrelVecEnv(task_env_config(cfg, cfg.num_envs), flight,
                              seed=seeds.stream(cfg.seed, seeds.TRAIN_RANK * rank))
    env = WingTaskEnv(drone, mode=cfg.mode, base=base, c_aux=cfg.resolved_c_aux, penalty_on=cfg.penalty_on)
    train_cfg = rsl_rl_config(cfg)
    train_cfg["multi_gpu"] = multi
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the models
        alg = WingPPO.construct_algorithm(env.get_observations(), env, train_cfg, device)
    if cfg.mode == "residual":
        zero_last_layer(alg.get_policy())
    start_it, history, best = 0, [], None
    if checkpoint is not None:
        start_it, history, best = restore(checkpoint, alg, env)
    elif cfg.stagger:
        gen = torch.Generator(device=device)
        gen.manual_seed(seeds.stream(cfg.seed, seeds.STAGGER + rank))
        with torch.inference_mode():
            env.stagger(gen)
    if multi:
        alg.broadcast_parameters()

    desc = f"{cfg.mode} T={cfg.duration_s}" if cfg.task_name == "brake" else f"{cfg.mode} {cfg.task}"
    logger = TrainLogger(out, rank=rank, history=history, start_it=start_it, total=cfg.iterations, desc=desc,
                         progress=progress, log=log)
    obs = env.get_observations()
    alg.train_mode()
    t_start = time.perf_counter()
    row: dict = history[-1] if history else {}
    for it in range(start_it, cfg.iterations):
        validation: dict = {}
        if rank == 0 and cfg.eval_every:  # row it: the policy that collects iteration it (it = 0: PPO's start)
            validation = dict.fromkeys(VALIDATION_KEYS, math.nan)
            if it % cfg.eval_every == 0:
                validation = validate(snapshot_policy(alg, cfg, base), cfg, flight)
                best = _better(best, validation, it, alg, cfg, base)
        t0 = time.perf_counter()
        env.base_time_s = env.env_time_s = 0.0
        with torch.inference_mode():
            for _ in range(cfg.steps_per_env):
                actions = alg.act(obs)
                obs, rewards, dones, extras = env.step(actions, mean_actions=alg.transition.distribution_params[0])
                alg.process_env_step(obs, rewards, dones, extras)
            alg.compute_returns(obs)
        t1 = time.perf_counter()
        alg.critic_only = it < cfg.critic_warmup_iterations
        losses = alg.update()
        t2 = time.perf_counter()
        row = _iteration_row(it, env, alg, losses, collect_s=t1 - t0, update_s=t2 - t1, prev=row)
        done_it = it + 1
        row.update(validation)
        if best is not None:
            row["best_val_return"], row["best_iteration"] = best["val_return"], float(best["iteration"])
        history.append(row)
        logger.iteration(it, row)
        if rank == 0 and (done_it % cfg.save_interval == 0 or done_it == cfg.iterations):
            save_checkpoint(ckpt_path, cfg=cfg, iteration=done_it, history=history, alg=alg, env=env, best=best)
    logger.close_bar()
    final_validation = None
    if rank == 0 and cfg.eval_every:  # the last iterate is a candidate too
        final_validation = validate(snapshot_policy(alg, cfg, base), cfg, flight)
        best = _better(best, final_validation, cfg.iterations, alg, cfg, base)
    wall = time.perf_counter() - t_start
    logger.close()
    if rank == 0:
        _write_policies(out, alg, cfg, base, best, final_validation, row, wall)
    if multi and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    return TrainResult(out=out, iterations=cfg.iterations, wall_s=wall, last=row, history=history)


def _write_policies(out: Path, alg, cfg: TrainConfig, base, best: dict | None, final_validation: dict | None,
                    row: dict, wall: float) -> None:
    """policy_last.pt, policy.pt (the best validated snapshot, or the last with select_best off) and summary.json."""
    last = snapshot_policy(alg, cfg, base).cpu()
    meta = {"last": row, "iterations": cfg.iterations}
    save_wing_policy(last, out / "policy_last.pt", metrics={**meta, "snapshot": "last"})
    if cfg.select_best and best is not None:
        chosen = {"snapshot": "best", "iteration": best["iteration"], "val_return": best["val_return"]}
        atomic_save({**best["policy"], "metrics": {**meta, **chosen}}, out / "policy.pt")
    else:
        chosen = {"snapshot": "last", "iteration": cfg.iterations,
                  "val_return": final_validation["val_return"] if final_validation else None}
        save_wing_policy(last, out / "policy.pt", metrics={**meta, **chosen})
    # the best validated snapshot over every candidate, the last iterate included (the last loop row's
    # best_val_return / best_iteration are from before the final validation)
    best_seen = None if best is None else {"iteration": best["iteration"], "val_return": best["val_return"]}
    summary = {"config": dataclasses.asdict(cfg), "iterations": cfg.iterations, "wall_s": wall, "last": row,
               "final_validation": final_validation, "best": best_seen, "policy": chosen}
    write_json(out / "summary.json", summary)


VALIDATION_KEYS = ("val_return", "val_v_B", "val_decreased_velocity", "val_mean_action_accel",
                   "val_opening_time_rel_b_s", "val_reward_speed_at_b", "val_reward_speed_decrease",
                   "val_reward_action_rate")


def task_env_config(cfg: TrainConfig, num_envs: int, *, max_episode_steps: bool = True) -> EnvConfig:
    """The env of the training's task: the reference of cfg.duration_s (paper), or the maneuver family of
    ManeuverConfig() with the reference observed (generalist)."""
    return EnvConfig(
        num_envs=num_envs, durations_s=(cfg.duration_s,), randomize_coefs=cfg.randomize_coefs,
        max_episode_steps=cfg.max_episode_steps if max_episode_steps else None,
        maneuvers=ManeuverConfig() if cfg.task_name == "family" else None,
    )


def snapshot_policy(alg, cfg: TrainConfig, base) -> WingPolicy:
    """The deterministic controller of the current actor (its mean a_aux, composed with the base): a copy,
    frozen, on the actor's device."""
    actor = alg.get_policy()
    obs_dim = actor.obs_normalizer._mean.numel()
    history = task_env_config(cfg, 1).history  # the task's: what the env stacked
    return frozen(WingPolicy(
        mode=cfg.mode, c_aux=cfg.resolved_c_aux, mlp=copy.deepcopy(actor.mlp),
        obs_mean=actor.obs_normalizer._mean.detach().clone(), obs_std=actor.obs_normalizer._std.detach().clone(),
        obs_eps=actor.obs_normalizer.eps, base=base, duration_s=cfg.duration_s if cfg.task_name == "brake" else None,
        hidden_dims=cfg.hidden_dims, activation=cfg.activation, state_dim=obs_dim // history, history=history,
    ))


def validate(policy: WingPolicy, cfg: TrainConfig, flight: FlightConfig) -> dict[str, float]:
    """The policy flown deterministically on the fixed validation draws (lift/drag coefficients, and for the
    generalist the maneuvers): the paper's return and its terms (dense form: 5 v_B + 10 (v_B - v_E) + the
    action-rate term), v_B, v_B - v_E, the wing before B."""
    env = FlySquirrelVecEnv(
        task_env_config(cfg, cfg.eval_episodes, max_episode_steps=False), flight,
        seed=cfg.seed + seeds.VALIDATION,
    )
    m, _ = fly_episode(env, policy_wings(policy, env), seed=cfg.seed + seeds.VALIDATION, record=False)
    w = env.cfg.reward
    speed_term = w.speed_at_b * float(np.mean(m.v_B))
    decrease_term = w.speed_decrease * float(np.mean(m.decreased_velocity))
    ret = float(np.mean(m.episode_return))
    opening = m.opening_time_rel_b_s[np.isfinite(m.opening_time_rel_b_s)]
    return {"val_return": ret, "val_v_B": float(np.mean(m.v_B)),
            "val_decreased_velocity": float(np.mean(m.decreased_velocity)),
            "val_mean_action_accel": float(np.mean(m.mean_action_accel)),
            "val_opening_time_rel_b_s": float(opening.mean()) if opening.size else math.nan,
            "val_reward_speed_at_b": speed_term, "val_reward_speed_decrease": decrease_term,
            "val_reward_action_rate": ret - speed_term - decrease_term}


def _better(best: dict | None, validation: dict, iteration: int, alg, cfg: TrainConfig, base) -> dict:
    """The best validated snapshot so far ({"iteration", "val_return", "policy": its policy.pt dict}); a
    later one must beat it strictly."""
    if best is not None and not validation["val_return"] > best["val_return"]:
        return best
    return {"iteration": iteration, "val_return": validation["val_return"],
            "policy": policy_dict(snapshot_policy(alg, cfg, base).cpu())}


CHECKPOINT_TYPES: tuple[type, ...] = (FlightState, VehicleState, ControllerState, ManeuverDraw)
"""The only classes a checkpoint may hold besides tensors and plain containers (the env's state dataclasses of
tensors): torch.load(weights_only=True) rebuilds these and refuses every other global, so no file runs code."""


def read_checkpoint(path: Path, device: str = "cpu") -> dict:
    """A training checkpoint of this version; DataError naming the file when it is missing, unreadable or
    of another kind."""
    if not path.exists():
        raise DataError(f"{path}: no checkpoint to resume from; start the run without --resume")
    return _checked(read_torch_file(path, missing="no checkpoint to resume from; start the run without --resume",
                                    unreadable="corrupt checkpoint ({error}); delete it and rerun without --resume",
                                    allow=CHECKPOINT_TYPES, map_location=device), path)


def _checked(ckpt: object, path: Path) -> dict:
    if not isinstance(ckpt, dict) or ckpt.get("kind") != CHECKPOINT_KIND:
        kind = ckpt.get("kind") if isinstance(ckpt, dict) else None
        raise DataError(
            f"{path}: not a training checkpoint of this version (kind {str(kind)[:60]!r}, expected "
            f"{CHECKPOINT_KIND!r}); delete it and rerun without --resume"
        )
    if not isinstance(ckpt.get("config"), dict):
        raise DataError(f"{path}: training checkpoint without its config; delete it and rerun without --resume")
    return ckpt


def changed_settings(ckpt: dict, cfg: TrainConfig) -> list[str]:
    """The TrainConfig fields whose values differ between a checkpoint and `cfg` (empty: it can resume)."""
    return sorted(k for k, v in dataclasses.asdict(cfg).items() if ckpt["config"].get(k) != v)


def checkpoint_resumable(path: Path, cfg: TrainConfig) -> bool:
    """Whether `path` is a checkpoint of this version trained with exactly `cfg` (False when there is none
    or it is of another kind or config; an unreadable file is a DataError, never silently replaced)."""
    if not Path(path).exists():
        return False
    ckpt = read_torch_file(path, missing="no checkpoint", allow=CHECKPOINT_TYPES, map_location=cfg.device,
                           unreadable="corrupt checkpoint ({error}); delete it to start the run over")
    return (isinstance(ckpt, dict) and ckpt.get("kind") == CHECKPOINT_KIND and isinstance(ckpt.get("config"), dict)
            and not changed_settings(ckpt, cfg))


def _load_checkpoint(path: Path, cfg: TrainConfig) -> dict:
    ckpt = read_checkpoint(path, cfg.device)
    changed = changed_settings(ckpt, cfg)
    if changed:
        raise ConfigError(
            f"{path}: the checkpoint was trained with other settings ({', '.join(changed)}); "
            "resume with the same flags or use a new --out"
        )
    return ckpt


def _iteration_row(it: int, env, alg, losses: dict, *, collect_s: float, update_s: float, prev: dict) -> dict:
    """One metrics row; episode stats carry the previous value when no episode ended this iteration."""
    fin = env.pop_finished()
    row: dict = {"iteration": it}
    for k, v in fin.items():
        row[k] = float(v.mean()) if v.numel() else float(prev.get(k, math.nan))
    row["episodes"] = float(fin["v_B"].numel())
    for k, v in env.pop_term_means(env.num_envs * alg.storage.num_transitions_per_env).items():
        row[f"reward_{k}"] = v
    row.update({f"loss_{k}": float(v) for k, v in losses.items()})
    row["learning_rate"] = float(alg.learning_rate)
    row["action_std"] = float(alg.get_policy().distribution.std_param.detach().mean())
    row["collect_s"], row["update_s"] = collect_s, update_s
    row["env_s"], row["base_s"] = env.env_time_s, env.base_time_s
    return row


def run_config(cfg: TrainConfig, base_path: Path | None, flight: FlightConfig = FlightConfig()) -> dict:
    """The run folder's config.json: the training config, the base it started from and the flight config
    (`--config config.json` flies the same drone)."""
    return {"train": dataclasses.asdict(cfg), "base": str(base_path) if base_path else None,
            "flight": dataclasses.asdict(flight)}
