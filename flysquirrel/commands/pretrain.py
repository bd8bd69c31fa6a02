"""`flysquirrel pretrain`: fit the Transformer-VAE base policy to demonstrations (paper appendix; SPEC §7)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from flysquirrel.config import PRESETS, PresetName, PretrainConfig
from flysquirrel.errors import ConfigError


@dataclass(frozen=True)
class PretrainArgs:
    """Pretrain the base policy on an augmented demonstration file (HDF5, schema flysquirrel.demos/2)."""

    data: Path
    """Demonstration file written by `flysquirrel demos generate` or `demos augment`."""
    out: Path
    """Run folder: config.json, metrics.csv, tb/, checkpoint.pt, model.pt."""
    preset: PresetName = "default"
    """Where every setting below starts (flags override it): 'paper' (AdamW lr 1e-5, one flight and its copies
    per step, 1500 epochs: hours on a CPU), 'default' (this 2-core CPU, ~1-2 min on 909 trajectories, onset
    windows weighted), 'smoke' (seconds, for tests)."""
    resume: bool = False
    """Continue the run in --out from its last checkpoint (same preset, flags and data)."""
    force: bool = False
    """Overwrite the results of an earlier run in a non-empty --out."""
    threads: int | None = 1
    """torch CPU threads (None: torch's default, all cores). 1 is fastest: batches of 128 windows are too
    small to split, and on a busy 2-core machine 2 threads ran the default preset 4.7x slower."""
    progress: bool = True
    """Show the tqdm progress bar."""
    pretrain: Annotated[PretrainConfig, tyro.conf.arg(name="")] = field(
        default_factory=lambda: PRESETS["default"].pretrain)

    @staticmethod
    def defaults(preset: str, config: Path | None) -> PretrainArgs:
        """The default instance for `--preset` (the CLI parses the flags on top of it)."""
        return PretrainArgs(data=tyro.MISSING, out=tyro.MISSING, pretrain=PRESETS[preset].pretrain)


def run(args: PretrainArgs) -> int:
    from flysquirrel.commands import set_threads
    from flysquirrel.learn.pretrain import pretrain
    from flysquirrel.runfolder import hold

    set_threads(args.threads)
    if args.resume and args.force:
        raise ConfigError("--resume and --force exclude each other; keep one")
    with hold(args.out):  # one process per run folder; pretrain() decides refuse / resume / force under it
        metrics = pretrain(args.data, args.out, args.pretrain, resume=args.resume, force=args.force,
                           progress=args.progress)
    best, epoch = metrics.get("best_val_mse", float("nan")), metrics.get("best_epoch")
    print(f"pretrain: {metrics.get('epoch', 0)} epochs, best val MSE {best:.3e} (epoch {epoch}), "
          f"{metrics.get('wall_s', 0.0):.0f} s -> {Path(args.out) / 'model.pt'}")
    return 0
