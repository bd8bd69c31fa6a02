"""A training's checkpoint.pt, apart from its loop (learn/train.py): what it holds and how the loop comes back.

The checkpoint holds everything that decides the next iterations (PPO's models, optimizer and normalizers, the
env's and the wrapper's state, torch's RNG, the metrics so far and the best validated snapshot), so a run killed
with SIGKILL and resumed ends where an uninterrupted run would. It is written atomically. Reading and checking
a checkpoint file stays in learn/train.py (`read_checkpoint`, with the run-folder guard).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from flysquirrel.config import TrainConfig
from flysquirrel.learn.vae import atomic_save

CHECKPOINT_KIND = "flysquirrel.train-checkpoint/4"
"""/4: with the best validated snapshot; /3: the env's state with `speed_at_b`, without the wind."""


def save_checkpoint(path: Path, *, cfg: TrainConfig, iteration: int, history: list[dict], alg, env,
                    best: dict | None) -> None:
    """Write the state after `iteration` iterations atomically."""
    atomic_save({
        "kind": CHECKPOINT_KIND,
        "config": dataclasses.asdict(cfg),
        "iteration": iteration,
        "history": history,
        "alg": alg.save(),
        "env": env.state_dict(),
        "torch_rng": torch.get_rng_state(),
        "best": best,
    }, Path(path))


def restore(checkpoint: dict, alg, env) -> tuple[int, list[dict], dict | None]:
    """Put PPO, the env and torch's RNG back to a checkpoint's state; returns (iteration, history, best)."""
    alg.load(checkpoint["alg"], None, True)
    env.load_state_dict(checkpoint["env"])
    torch.set_rng_state(checkpoint["torch_rng"])
    return checkpoint["iteration"], checkpoint["history"], checkpoint["best"]
