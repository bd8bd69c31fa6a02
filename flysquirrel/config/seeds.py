"""Named seed streams: every stage's random draws are seeded by the run's seed plus one of these offsets.

One table instead of offsets written where they are used, so two streams cannot collide by accident and a
reader sees at once which draws are disjoint (training seed, validation seed + 10000, test seed + 20000).
"""

from __future__ import annotations

MANEUVERS = 0x6D616E
"""The maneuver family's per-episode draws (tasks/family.py) have their own generator, seeded seed + this: the
k_L, k_D draws of a seed (the env's generator, seed itself) are the same with and without the family."""
VALIDATION = 10_000
"""Validation drones and maneuvers of a training (learn/train.py, learn/trigger.py, pipeline/steps.py)."""
TEST = 20_000
"""Test maneuvers of the generalist experiment (experiments/generalist.py): disjoint from training and validation."""
ORACLE = 1_000
"""The step-schedule oracle's drones (pipeline/steps.py, pipeline/beyond.py)."""
TRAIN_RANK = 1_000
"""A training's drones on process rank r are seeded seed + r x this (learn/train.py)."""
STAGGER = 7
"""The warm-up that desynchronizes a training's episodes, seed + this + rank (learn/train.py)."""
NOISE = 31
"""rsl_rl's exploration-noise seed, seed + this (learn/train.py)."""
CMA = 1
"""CMA-ES's own seed, seed + this (eval/oracle.py, learn/trigger.py)."""


def stream(seed: int, offset: int) -> int:
    """The seed of one named stream of a run seeded `seed`."""
    return seed + offset


OFFSETS = {"maneuver": MANEUVERS}
"""The offsets of the tasks' own seed streams by name (Task.streams)."""
