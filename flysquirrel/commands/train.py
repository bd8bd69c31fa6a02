"""`flysquirrel train`: residual (or naive) PPO for one reference duration (paper §III-B; SPEC §8).

Also `bench_train` for `flysquirrel bench train`: the wall time of one PPO iteration and where it goes.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from flysquirrel.commands import set_threads
from flysquirrel.errors import ConfigError

RUN_FILES = ("checkpoint.pt", "policy.pt", "metrics.csv", "summary.json", "config.json", "tb")


@dataclass(frozen=True)
class TrainArgs:
    """Train the wing controller with PPO on rsl_rl (residual on top of the pretrained base, or naive)."""

    mode: Literal["residual", "naive"] = "residual"
    """'residual': a = clip(a_base + c_aux tanh(a_aux), 0, 1) on the frozen base; 'naive': a = sigmoid(a_aux)."""
    duration: float = 2.3
    """Reference duration T, s (the paper: 2.0, 2.3, 2.6; others need --c-aux)."""
    base: Path | None = None
    """Base policy (model.pt from `flysquirrel pretrain`); required for --mode residual."""
    preset: Literal["default", "paper", "smoke"] = "default"
    """'paper': 4096 envs, 12-step rollouts, minibatch 8192 (a GPU); 'default': this 2-core CPU (~2 min);
    'smoke': seconds, for tests."""
    out: Path | None = None
    """Run folder (default runs/train/<mode>-T<duration>)."""
    resume: bool = False
    """Continue from the run folder's last checkpoint (same flags); ends where an uninterrupted run would."""
    force: bool = False
    """Replace an earlier run in --out."""
    seed: int = 0
    iterations: int | None = None
    """Override the preset's PPO iterations."""
    num_envs: int | None = None
    """Override the preset's number of parallel drones (keep num_envs x steps a multiple of the minibatch)."""
    c_aux: float | None = None
    """Override the residual scale (paper: 0.75, 0.75, 1.0 for 2.0, 2.3, 2.6 s)."""
    device: str = "cpu"
    """'cpu' or 'cuda'; under torchrun each rank takes cuda:LOCAL_RANK (CPU ranks use gloo)."""
    threads: int | None = None
    """torch CPU threads (None: torch's default)."""
    progress: bool = True
    """Show the progress bar."""


def default_out(mode: str, duration: float) -> Path:
    return Path("runs/train") / f"{mode}-T{duration:.2f}"


def run_folder(args: TrainArgs) -> Path:
    out = Path(args.out) if args.out is not None else default_out(args.mode, args.duration)
    if args.resume and args.force:
        raise ConfigError("--resume and --force exclude each other; keep one")
    existing = [name for name in RUN_FILES if (out / name).exists()]
    if existing and not args.resume:
        if not args.force:
            raise ConfigError(
                f"run folder {out} already holds a run ({existing[0]}); pass --resume to continue it, "
                "--force to replace it, or pick another --out"
            )
        for name in existing:
            p = out / name
            shutil.rmtree(p) if p.is_dir() else p.unlink()
    return out


def run(args: TrainArgs) -> int:
    import os

    import torch

    from flysquirrel.io import write_json
    from flysquirrel.learn.train import preset_config, train

    set_threads(args.threads)
    if args.mode == "residual" and args.base is None:
        raise ConfigError("--mode residual needs --base PATH (a model.pt from `flysquirrel pretrain`)")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    cfg = preset_config(
        args.preset,
        mode=args.mode,
        duration_s=args.duration,
        seed=args.seed,
        iterations=args.iterations,
        num_envs=args.num_envs,
        c_aux=args.c_aux,
        device=args.device,
    )
    base = args.base if args.mode == "residual" else None
    if base is not None:
        from flysquirrel.learn.vae import load_base_policy

        load_base_policy(base)  # a wrong file fails here, before the run folder is touched
    rank = int(os.environ.get("RANK", "0"))  # under torchrun only rank 0 prepares and writes the folder
    out = run_folder(args) if rank == 0 else Path(args.out or default_out(args.mode, args.duration))
    if not args.resume and rank == 0:
        from flysquirrel.learn.train import run_config

        write_json(out / "config.json", run_config(cfg, base))
    result = train(cfg, out=out, base_path=base, resume=args.resume, progress=args.progress)
    last = result.last
    print(
        f"train: {args.mode} T = {args.duration} s, {result.iterations} iterations in {result.wall_s:.0f} s; "
        f"last v_B {last.get('v_B', float('nan')):.3f}, v_E {last.get('v_E', float('nan')):.3f}, "
        f"v_B - v_E {last.get('decreased_velocity', float('nan')):.3f} m/s -> {out / 'policy.pt'}"
    )
    return 0


def bench_train(
    *, num_envs: int = 4096, iterations: int = 3, base: Path | None = None, threads: int | None = None
) -> dict:
    """Wall time of one PPO iteration (paper preset sizes, `num_envs` drones) for residual and naive, and
    where it goes: environment steps, the frozen base, the rest of the rollout (actor/critic, storage),
    the PPO update. Medians over `iterations` after one warm-up iteration; no stagger (it would only add a
    warm-up episode). Without `base`, a randomly initialised base of the paper's size (same cost)."""
    import statistics
    import tempfile

    import torch

    from flysquirrel.learn.train import preset_config, train
    from flysquirrel.learn.vae import TransformerVae, save_base_policy

    if threads is not None:
        torch.set_num_threads(threads)
    out: dict = {"num_envs": num_envs, "threads": torch.get_num_threads(), "modes": {}}
    with tempfile.TemporaryDirectory(prefix="flysquirrel-bench-train-") as tmp:
        if base is None:
            base = Path(tmp) / "base.pt"
            save_base_policy(TransformerVae(), base)
        for mode in ("naive", "residual"):
            cfg = preset_config(
                "paper", mode=mode, num_envs=num_envs, iterations=iterations + 1, stagger=False,
                minibatch_size=min(8192, num_envs * 12), save_interval=10**9, critic_warmup_iterations=0,
            )
            result = train(cfg, out=Path(tmp) / mode, base_path=base if mode == "residual" else None,
                           progress=False)
            rows = result.history[1:]
            med = {k: statistics.median(r[k] for r in rows) for k in ("collect_s", "update_s", "env_s", "base_s")}
            collect, update = med["collect_s"], med["update_s"]
            out["modes"][mode] = {
                "iteration_s": collect + update,
                "env_s": med["env_s"],
                "base_s": med["base_s"],
                "rollout_other_s": collect - med["env_s"] - med["base_s"],
                "update_s": update,
                "env_steps_per_s": num_envs * cfg.steps_per_env / (collect + update),
            }
    m = out["modes"]
    out["residual_over_naive"] = m["residual"]["iteration_s"] / m["naive"]["iteration_s"]
    return out
