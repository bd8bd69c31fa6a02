"""Residual (and naive) PPO for the wing controller on rsl_rl 5.5.1 (paper §III-B, SPEC §8).

The loop is rsl_rl's OnPolicyRunner.learn written out (act -> env.step -> process_env_step ->
compute_returns -> update, the same calls) so that this project controls what the runner does not
offer: an exact resume (the checkpoint holds the env, the RNG states and the value normalizer, so a
run killed with SIGKILL and resumed ends where an uninterrupted run would), atomic checkpoints, a
progress bar with v_B / v_E, the critic warm-up, and gloo for the 2-process CPU test of the
multi-GPU path. The algorithm, models, storage, normalizers and multi-GPU reductions are rsl_rl's.

Run folder: config.json, checkpoint.pt (latest, atomic), policy.pt (the deployable WingPolicy),
metrics.csv (one row per iteration), tb/ (TensorBoard), summary.json.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import io
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from flysquirrel.errors import ConfigError

PAPER_C_AUX = {2.0: 0.75, 2.3: 0.75, 2.6: 1.0}
CHECKPOINT_KIND = "flysquirrel.train-checkpoint/2"
"""/2: the env's state nested under "env" (FlySquirrelVecEnv.state_dict)."""


@dataclass(frozen=True)
class TrainConfig:
    """One policy for one reference duration. Defaults are the paper's (appendix / §III-B)."""

    mode: str = "residual"
    """'residual' (PPO on top of the frozen base) or 'naive' (PPO alone, a = sigmoid(a_aux))."""
    duration_s: float = 2.3
    """Reference duration T, s (one policy per duration, as the paper)."""
    num_envs: int = 4096
    """Parallel drones (paper: 4096)."""
    steps_per_env: int = 12
    """Rollout length per iteration, control steps (paper: 12 = 0.05 s at 240 Hz)."""
    iterations: int = 500
    """PPO iterations."""
    minibatch_size: int = 8192
    """Samples per minibatch (paper: 8192); num_envs * steps_per_env must be a multiple."""
    epochs: int = 8
    """Passes over each rollout (rl_games' mini-epochs: 8)."""
    learning_rate: float = 1e-3
    """Initial Adam learning rate, adapted to desired_kl (rl_games default 1e-3)."""
    desired_kl: float = 0.016
    """Target KL of rsl_rl's adaptive learning-rate schedule (rl_games default 0.016)."""
    value_loss_coef: float = 2.0
    """Weight of the value loss (rl_games default 2)."""
    gamma: float = 0.99
    """Discount per control step; the dense telescoped reward carries the credit to early steps."""
    lam: float = 0.95
    """GAE lambda."""
    clip_param: float = 0.2
    entropy_coef: float = 0.0
    """Entropy bonus (0: the residual's exploration is its std alone)."""
    hidden_dims: tuple[int, ...] = (128, 64, 32)
    """Actor and critic MLPs (paper: [128, 64, 32])."""
    activation: str = "elu"
    init_std: float | None = None
    """Initial std of a_aux; None: 0.3 residual (small, iteration 0 flies the base), 1.0 naive."""
    c_aux: float | None = None
    """Residual scale; None: the paper's 0.75 / 0.75 / 1.0 for 2.0 / 2.3 / 2.6 s."""
    critic_warmup_iterations: int = 10
    """First iterations in which only the critic learns."""
    value_normalization: bool = True
    randomize_coefs: bool = True
    """Lift/drag coefficient randomization during training (paper: on)."""
    stagger: bool = True
    """Desynchronize the episodes once before training (see rl_env.WingTaskEnv.stagger)."""
    save_interval: int = 10
    """Checkpoint every this many iterations (and at the end)."""
    seed: int = 0
    device: str = "cpu"
    """'cpu' or 'cuda' (or 'cuda:K'); the simulator and PPO run there."""

    def __post_init__(self) -> None:
        if self.mode not in ("residual", "naive"):
            raise ConfigError(f"unknown mode {self.mode!r}; use --mode residual or --mode naive")
        if not 0.5 <= self.duration_s <= 5.0:
            raise ConfigError(f"duration {self.duration_s} s is outside 0.5..5 s; the paper's are 2.0, 2.3, 2.6")
        if self.c_aux is None and round(self.duration_s, 3) not in PAPER_C_AUX and self.mode == "residual":
            raise ConfigError(
                f"duration {self.duration_s} s has no paper c_aux (2.0, 2.3, 2.6 have); pass --c-aux VALUE"
            )
        for name in ("num_envs", "steps_per_env", "iterations", "minibatch_size", "epochs", "save_interval"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        if (self.num_envs * self.steps_per_env) % self.minibatch_size:
            raise ConfigError(
                f"num_envs * steps_per_env = {self.num_envs * self.steps_per_env} is not a multiple of "
                f"minibatch_size {self.minibatch_size}; change one of them"
            )
        if not (0 < self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ConfigError(f"need 0 < gamma <= 1 and 0 <= lam <= 1, got {self.gamma}, {self.lam}")

    @property
    def resolved_c_aux(self) -> float:
        return self.c_aux if self.c_aux is not None else PAPER_C_AUX.get(round(self.duration_s, 3), 0.75)

    @property
    def resolved_init_std(self) -> float:
        if self.init_std is not None:
            return self.init_std
        return 0.3 if self.mode == "residual" else 1.0


# paper: the paper's scale (a GPU); default: this 2-core CPU, ~2 min per policy, which still learns the
# behaviour; smoke: tests and CI.
PRESETS: dict[str, dict] = {
    "paper": dict(num_envs=4096, steps_per_env=12, minibatch_size=8192, iterations=1500),
    "default": dict(num_envs=256, steps_per_env=24, minibatch_size=1536, iterations=150, epochs=5),
    "smoke": dict(num_envs=32, steps_per_env=12, minibatch_size=128, iterations=4, epochs=2,
                  critic_warmup_iterations=1, save_interval=1),
}


def preset_config(preset: str, **overrides) -> TrainConfig:
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}")
    return TrainConfig(**{**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}})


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
    flight=None,
) -> TrainResult:
    """Train one wing policy into `out`; see the module docstring for the folder's contents."""
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from flysquirrel.config import FlightConfig
    from flysquirrel.env import EnvConfig, FlySquirrelVecEnv
    from flysquirrel.learn.ppo import WingPPO
    from flysquirrel.learn.rl_env import WingTaskEnv
    from flysquirrel.learn.vae import atomic_save, load_base_policy
    from flysquirrel.learn.wing_policy import WingPolicy, save_wing_policy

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
    env_cfg = EnvConfig(
        num_envs=cfg.num_envs, durations_s=(cfg.duration_s,), randomize_coefs=cfg.randomize_coefs
    )
    drone = FlySquirrelVecEnv(env_cfg, flight, seed=cfg.seed + 1000 * rank)
    env = WingTaskEnv(drone, mode=cfg.mode, base=base, c_aux=cfg.resolved_c_aux)
    train_cfg = rsl_rl_config(cfg)
    train_cfg["multi_gpu"] = multi
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints the models
        alg = WingPPO.construct_algorithm(env.get_observations(), env, train_cfg, device)
    if cfg.mode == "residual":
        zero_last_layer(alg.get_policy())
    start_it, history = 0, []
    if checkpoint is not None:
        alg.load(checkpoint["alg"], None, True)
        env.load_state_dict(checkpoint["env"])
        torch.set_rng_state(checkpoint["torch_rng"])
        start_it, history = checkpoint["iteration"], checkpoint["history"]
    elif cfg.stagger:
        gen = torch.Generator(device=device)
        gen.manual_seed(cfg.seed + 7 + rank)
        with torch.inference_mode():
            env.stagger(gen)
    if multi:
        alg.broadcast_parameters()

    writer = SummaryWriter(str(out / "tb"), purge_step=start_it) if rank == 0 else None
    csv_path = out / "metrics.csv"
    if rank == 0:
        _rewrite_csv(csv_path, history)
    obs = env.get_observations()
    alg.train_mode()
    t_start = time.perf_counter()
    bar = tqdm(
        total=cfg.iterations,
        initial=start_it,
        disable=not progress or rank != 0,
        desc=f"{cfg.mode} T={cfg.duration_s}",
        unit="it",
        dynamic_ncols=True,
    )
    row: dict = history[-1] if history else {}
    for it in range(start_it, cfg.iterations):
        t0 = time.perf_counter()
        env.base_time_s = env.env_time_s = 0.0
        with torch.inference_mode():
            for _ in range(cfg.steps_per_env):
                actions = alg.act(obs)
                obs, rewards, dones, extras = env.step(actions)
                alg.process_env_step(obs, rewards, dones, extras)
            alg.compute_returns(obs)
        t1 = time.perf_counter()
        alg.critic_only = it < cfg.critic_warmup_iterations
        losses = alg.update()
        t2 = time.perf_counter()
        row = _iteration_row(it, env, alg, losses, collect_s=t1 - t0, update_s=t2 - t1, prev=row)
        history.append(row)
        if rank == 0:
            _append_csv(csv_path, row)
            for k, v in row.items():
                if k != "iteration" and isinstance(v, float) and math.isfinite(v):
                    writer.add_scalar(_tb_name(k), v, it)
            bar.set_postfix(
                ret=f"{row['return']:.2f}", vB=f"{row['v_B']:.2f}", vE=f"{row['v_E']:.2f}",
                dv=f"{row['decreased_velocity']:.3f}", refresh=False,
            )
            bar.update(1)
            done_it = it + 1
            if done_it % cfg.save_interval == 0 or done_it == cfg.iterations:
                state = {
                    "kind": CHECKPOINT_KIND,
                    "config": dataclasses.asdict(cfg),
                    "iteration": done_it,
                    "history": history,
                    "alg": alg.save(),
                    "env": env.state_dict(),
                    "torch_rng": torch.get_rng_state(),
                }
                atomic_save(state, ckpt_path)
    bar.close()
    wall = time.perf_counter() - t_start
    if rank == 0:
        writer.close()
        actor = alg.get_policy()
        policy = WingPolicy(
            mode=cfg.mode,
            c_aux=cfg.resolved_c_aux,
            mlp=actor.mlp,
            obs_mean=actor.obs_normalizer._mean.detach().cpu(),
            obs_std=actor.obs_normalizer._std.detach().cpu(),
            obs_eps=actor.obs_normalizer.eps,
            base=base,
            duration_s=cfg.duration_s,
            hidden_dims=cfg.hidden_dims,
            activation=cfg.activation,
        ).cpu()
        save_wing_policy(policy, out / "policy.pt", metrics={"last": row, "iterations": cfg.iterations})
        summary = {"config": dataclasses.asdict(cfg), "iterations": cfg.iterations, "wall_s": wall, "last": row}
        from flysquirrel.io import write_json

        write_json(out / "summary.json", summary)
    if multi and torch.distributed.is_initialized():
        torch.distributed.destroy_process_group()
    return TrainResult(out=out, iterations=cfg.iterations, wall_s=wall, last=row, history=history)


def _load_checkpoint(path: Path, cfg: TrainConfig) -> dict:
    from flysquirrel.errors import DataError

    if not path.exists():
        raise DataError(f"{path}: no checkpoint to resume from; start the run without --resume")
    try:
        ckpt = torch.load(path, map_location=cfg.device, weights_only=False)
    except Exception as err:
        raise DataError(
            f"{path}: corrupt checkpoint ({type(err).__name__}); delete it and rerun without --resume"
        ) from None
    if not isinstance(ckpt, dict) or ckpt.get("kind") != CHECKPOINT_KIND:
        kind = ckpt.get("kind") if isinstance(ckpt, dict) else None
        raise DataError(
            f"{path}: not a training checkpoint of this version (kind {kind!r}, expected {CHECKPOINT_KIND!r}); "
            "delete it and rerun without --resume"
        )
    if ckpt["config"] != dataclasses.asdict(cfg):
        changed = sorted(k for k, v in dataclasses.asdict(cfg).items() if ckpt["config"].get(k) != v)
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
    n = env.num_envs * alg.storage.num_transitions_per_env
    for k, v in env.term_sums.items():
        row[f"reward_{k}"] = v / n
    env.term_sums = dict.fromkeys(env.term_sums, 0.0)
    row.update({f"loss_{k}": float(v) for k, v in losses.items()})
    row["learning_rate"] = float(alg.learning_rate)
    row["action_std"] = float(alg.get_policy().distribution.std_param.detach().mean())
    row["collect_s"], row["update_s"] = collect_s, update_s
    row["env_s"], row["base_s"] = env.env_time_s, env.base_time_s
    return row


def _tb_name(key: str) -> str:
    for prefix, group in (("loss_", "Loss/"), ("reward_", "Reward/")):
        if key.startswith(prefix):
            return group + key[len(prefix):]
    if key.endswith("_s"):
        return "Perf/" + key
    return "Episode/" + key


def _rewrite_csv(path: Path, history: list[dict]) -> None:
    from flysquirrel.io import atomic_path

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "w", newline="") as f:
            if history:
                w = csv.DictWriter(f, fieldnames=list(history[0]))
                w.writeheader()
                w.writerows(history)


def _append_csv(path: Path, row: dict) -> None:
    new = not path.exists() or path.stat().st_size == 0
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(row))
        if new:
            w.writeheader()
        w.writerow(row)


def run_config(cfg: TrainConfig, base_path: Path | None) -> dict:
    """The run folder's config.json: the training config and the base it started from."""
    return {"train": dataclasses.asdict(cfg), "base": str(base_path) if base_path else None}
