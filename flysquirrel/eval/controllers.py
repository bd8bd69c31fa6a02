"""Wing controllers from one spec string, parsed here and only here (fly, evaluate, experiment, reproduce).

    folded | open | after-b    fixed wings (`rollout.fixed_wings`): 0, 1, or 0 until t_B then 1
    schedule:FILE              open-loop replay of one action per 240 Hz control step: a CSV with an
                               `action` column (a `time` column may come with it) or a .npy array
    policy:FILE                closed loop: a base policy (`model.pt` of `flysquirrel pretrain`), a trained
                               wing policy (`policy.pt` of `flysquirrel train`) or an ONNX export (`.onnx`
                               of `flysquirrel export`), told apart by the file's own kind

A Factory builds the controller for a given env (the env fixes N, the device and the reference).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from flysquirrel.env import STATE_DIM, FlySquirrelVecEnv
from flysquirrel.errors import DataError
from flysquirrel.learn.export import OnnxPolicy
from flysquirrel.learn.policy import load_any_policy
from flysquirrel.rollout import FIXED_MODES, WingController, fixed_wings, policy_wings, schedule_wings

Factory = Callable[[FlySquirrelVecEnv], WingController]
"""Builds a wing controller for an env."""
SPECS = "folded, open, after-b, schedule:FILE or policy:FILE (a model.pt, policy.pt or .onnx)"


def fixed_factory(mode: str) -> Factory:
    """'folded', 'open' or 'after-b'."""
    if mode not in FIXED_MODES:
        raise DataError(f"unknown fixed wing mode {mode!r}; use one of {', '.join(FIXED_MODES)}")
    return lambda env: fixed_wings(mode, env)


FOLDED: Factory = fixed_factory("folded")
"""The nominal drone, wings always folded: every comparison's baseline."""


def policy_factory(policy) -> Factory:
    """Closed loop through `policy.act((N, 3, state_dim)) -> (N,)` (a WingPolicy, a TransformerVae, an OnnxPolicy,
    a TriggerPolicy). A policy of the maneuver family (15 values per state) cannot fly the paper's env (12)."""

    def make(env: FlySquirrelVecEnv) -> WingController:
        need = getattr(policy, "state_dim", STATE_DIM)  # None: takes any (experiments.generalist.StatePrefix)
        if need is not None and int(need) != env.state_dim:
            raise DataError(
                f"this policy reads {need} values per state but the env gives {env.state_dim}: a policy of the "
                "maneuver family (`train --task generalist`) flies with `flysquirrel experiment generalist --policy "
                "FILE`, a paper policy on one reference duration")
        history = getattr(policy, "history", None)
        if history is not None and int(history) != env.history:
            raise DataError(f"this policy reads {history} states per observation but the env stacks {env.history} "
                            f"(EnvConfig.history): fly it in an env with history={history}")
        return policy_wings(policy, env)

    return make


def schedule_factory(schedule: np.ndarray) -> Factory:
    """Open-loop replay of one action per control step, (K,); the length is checked against the env's
    reference when the controller is built."""
    values = np.asarray(schedule, dtype=np.float64)

    def make(env: FlySquirrelVecEnv) -> WingController:
        check_schedule(values, int(env.model.num_steps.max()), "schedule")
        return schedule_wings(values, env)

    return make


def load_policy_file(path: Path):
    """A flyable policy from a file: ONNX export by suffix, else a policy.pt or model.pt by its kind."""
    path = Path(path)
    return OnnxPolicy(path) if path.suffix == ".onnx" else load_any_policy(path)


def load_schedule(path: Path) -> np.ndarray:
    """A schedule file: `action` column of a CSV (header row required) or a 1-d .npy, values in [0, 1]."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"schedule file {path} not found; pass schedule:PATH to an existing .csv or .npy")
    try:
        if path.suffix == ".npy":
            values = np.load(path).astype(np.float64).reshape(-1)
        else:
            rows = [r.strip() for r in path.read_text().splitlines() if r.strip()]
            header = [h.strip() for h in rows[0].split(",")] if rows else []
            if "action" not in header:
                raise DataError(f"schedule {path}: header has no 'action' column (got {header}); "
                                "write a CSV with a header row 'action' or 'time,action'")
            col = header.index("action")
            values = np.array([float(r.split(",")[col]) for r in rows[1:]])
    except (ValueError, IndexError, OSError, EOFError) as exc:
        raise DataError(f"schedule {path}: cannot parse ({str(exc)[:80]}); one number per row in the 'action' "
                        "column") from None
    return check_schedule(values, None, f"schedule {path}")


def check_schedule(values: np.ndarray, num_steps: int | None, what: str) -> np.ndarray:
    """`values` as float64 (K,), finite and in [0, 1], of exactly num_steps values (when given)."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0:
        raise DataError(f"{what} has shape {values.shape}; give one action per 240 Hz control step")
    if num_steps is not None and values.shape[0] != num_steps:
        raise DataError(f"{what} has {values.shape[0]} values but this reference has {num_steps} control steps "
                        "(240 Hz); give exactly one action per step")
    bad = ~np.isfinite(values) | (values < 0) | (values > 1)
    if bad.any():
        k = int(np.argmax(bad))
        raise DataError(f"{what}: value {values[k]!r} at step {k} is outside [0, 1]; 0 = folded, 1 = open")
    return values


def parse_controller(spec: str) -> tuple[Factory, object | None]:
    """(factory, the loaded policy or None) for one spec (module docstring). Files are read here, so a bad
    spec or file fails before anything flies."""
    if spec in FIXED_MODES:
        return fixed_factory(spec), None
    kind, _, path = spec.partition(":")
    if kind == "schedule" and path:
        return schedule_factory(load_schedule(Path(path))), None
    if kind == "policy" and path:
        policy = load_policy_file(Path(path))
        return policy_factory(policy), policy
    raise DataError(f"unknown wing controller {spec!r}; use {SPECS}")


def parse_controllers(specs: list[str] | tuple[str, ...]) -> dict[str, Factory]:
    """{spec: factory} for several specs, each listed once."""
    if not specs:
        raise DataError(f"pass at least one wing controller ({SPECS})")
    if len(set(specs)) != len(specs):
        raise DataError(f"a wing controller is listed twice: {list(specs)}")
    return {spec: parse_controller(spec)[0] for spec in specs}
