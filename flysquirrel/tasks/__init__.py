"""Tasks for the env (env.py is one step template; a new task is one file, docs/extending.md).

    base.py    the Task protocol, the per-env Episode, where_fields (writes by mask)
    brake.py   the paper's task: the references of EnvConfig.durations_s, k_L/k_D, the 12-dim state, reward
    family.py  the maneuver family (EnvConfig.maneuvers, the generalist's task)
"""

from __future__ import annotations

import torch

from flysquirrel.config import EnvConfig, FlightConfig
from flysquirrel.config.learn import OLD_TASK_NAMES
from flysquirrel.errors import ConfigError
from flysquirrel.sim.flight import FlightModel
from flysquirrel.tasks.base import Episode, Task, where_fields
from flysquirrel.tasks.brake import BrakeTask
from flysquirrel.tasks.family import FamilyTask

TASKS = {"brake": BrakeTask, "family": FamilyTask}
"""The tasks by name: the names of config.learn.TASKS (`train --task brake|family`, `bench sim --task`)."""
OLD_NAMES = OLD_TASK_NAMES
"""Earlier spellings of the task names, still accepted."""

__all__ = ["OLD_NAMES", "TASKS", "BrakeTask", "Episode", "FamilyTask", "Task", "from_config", "task_name",
           "where_fields"]


def task_name(name: str) -> str:
    """The task name of `name`, an earlier spelling included; a ConfigError naming the choices otherwise."""
    name = OLD_NAMES.get(name, name)
    if name not in TASKS:
        raise ConfigError(f"unknown task {name!r}; use one of {sorted(TASKS)}")
    return name


def from_config(cfg: EnvConfig, flight: FlightConfig, *, model: FlightModel | None = None, device=None,
                dtype=torch.float32) -> Task:
    """The task an EnvConfig describes: the maneuver family with `cfg.maneuvers`, the paper's otherwise."""
    cls = BrakeTask if cfg.maneuvers is None else FamilyTask
    return cls(cfg, flight, model=model, device=device, dtype=dtype)
