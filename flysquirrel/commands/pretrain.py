"""`flysquirrel pretrain`: fit the Transformer-VAE base policy to demonstrations (paper appendix; SPEC §7).

Also `bench_pretrain` for `flysquirrel bench pretrain`: training throughput, the cost of `act`, and the
wall time of the default preset to its validation target.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from flysquirrel.commands import set_threads
from flysquirrel.errors import ConfigError

DEFAULT_TARGET_VAL_MSE = 1.2e-3
"""Validation MSE the benchmark asks of the default preset on the synthetic 909-trajectory set: what the
paper preset reaches there (best 1.17e-3 over its 1500 epochs, emulated with 2 copies per flight and
the KL weight scaled to the same per-window strength)."""


@dataclass(frozen=True)
class PretrainArgs:
    """Pretrain the base policy on an augmented demonstration file (HDF5, schema flysquirrel.demos/1)."""

    data: Path
    """Demonstration file written by the augmentation stage."""
    out: Path
    """Run folder: config.json, metrics.csv, tb/, checkpoint.pt, model.pt."""
    preset: Literal["default", "paper", "smoke"] = "default"
    """'paper': AdamW lr 1e-5, one flight and its copies per step, 1500 epochs (hours on a CPU);
    'default': sized for a 2-core CPU (~1-2 min on 909 trajectories, onset windows weighted);
    'smoke': seconds, for tests."""
    epochs: int | None = None
    """Override the preset's number of epochs."""
    onset_weight: float | None = None
    """Override the preset's extra loss weight of windows where the action changes (default preset 10;
    0 is plain MSE); see PretrainConfig.onset_weight."""
    prev_action_noise: float | None = None
    """Override the preset's std of the training noise on the a_{t-1} inputs (0 everywhere)."""
    seed: int = 0
    """Seed of weights, flight split, data order and noise."""
    resume: bool = False
    """Continue the run in --out from its last checkpoint (same preset, flags and data)."""
    force: bool = False
    """Overwrite the results of an earlier run in a non-empty --out."""
    threads: int | None = 1
    """torch CPU threads (None: torch's default, all cores). 1 is fastest: batches of 128 windows are too
    small to split, and on a busy 2-core machine 2 threads ran the default preset 4.7x slower."""
    progress: bool = True
    """Show the tqdm progress bar."""


def config_for(args: PretrainArgs):
    """The PretrainConfig this command runs: the preset with the flags applied."""
    from flysquirrel.learn.pretrain import PRESETS

    cfg = dataclasses.replace(PRESETS[args.preset], seed=args.seed)
    for name in ("epochs", "onset_weight", "prev_action_noise"):
        if getattr(args, name) is not None:
            cfg = dataclasses.replace(cfg, **{name: getattr(args, name)})
    return cfg


def run(args: PretrainArgs) -> int:
    from flysquirrel.learn.pretrain import pretrain

    set_threads(args.threads)
    if args.resume and args.force:
        raise ConfigError("--resume and --force exclude each other; keep one")
    metrics = pretrain(
        args.data, args.out, config_for(args), resume=args.resume, force=args.force, progress=args.progress
    )
    best, epoch = metrics.get("best_val_mse", float("nan")), metrics.get("best_epoch")
    print(
        f"pretrain: {metrics.get('epoch', 0)} epochs, best val MSE {best:.3e} (epoch {epoch}), "
        f"{metrics.get('wall_s', 0.0):.0f} s -> {Path(args.out) / 'model.pt'}"
    )
    return 0


def bench_pretrain(
    data: Path | None = None,
    *,
    threads: int | None = 1,
    steps: int = 20,
    target_val_mse: float = DEFAULT_TARGET_VAL_MSE,
    full_run: bool = True,
) -> dict:
    """Training windows/s (default preset batches), `act` ms for 4096 windows, and the default preset's
    wall time to `target_val_mse`. Without `data`, a synthetic 909-trajectory file is written first."""
    import torch

    from flysquirrel.learn.dataset import load_windows, write_synthetic_demos
    from flysquirrel.learn.pretrain import PRESETS, pretrain
    from flysquirrel.learn.vae import TransformerVae, vae_loss

    if threads is not None:
        torch.set_num_threads(threads)
    result: dict = {"threads": torch.get_num_threads()}
    with tempfile.TemporaryDirectory(prefix="flysquirrel-bench-") as tmp:
        if data is None:
            data = write_synthetic_demos(Path(tmp) / "demos.h5")
        windows = load_windows(data)
        cfg = dataclasses.replace(PRESETS["default"], target_val_mse=target_val_mse)
        torch.manual_seed(0)
        model = TransformerVae(cfg.model)
        optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr)
        idx = torch.randperm(len(windows))[: cfg.batch_size * (steps + 2)].split(cfg.batch_size)
        for k, batch in enumerate(idx):
            if k == 2:  # two warm-up steps
                start = time.perf_counter()
            loss, _, _ = vae_loss(model(windows.windows[batch]), windows.actions[batch], kl_weight=1e-6)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        result["train_windows_per_s"] = cfg.batch_size * (len(idx) - 2) / (time.perf_counter() - start)
        model.eval()
        x = windows.windows[:4096]
        model.act(x)
        start = time.perf_counter()
        for _ in range(20):
            model.act(x)
        result["act_ms_4096"] = (time.perf_counter() - start) / 20 * 1e3
        if full_run:
            metrics = pretrain(data, Path(tmp) / "run", cfg, progress=False)
            result.update(
                default_wall_s=metrics["wall_s"],
                default_val_mse=metrics["best_val_mse"],
                default_epochs=metrics["epoch"],
                reached_target=metrics["reached_target"],
                target_val_mse=target_val_mse,
            )
    return result
