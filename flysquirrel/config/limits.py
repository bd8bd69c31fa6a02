"""What a command's parsed arguments must satisfy beyond each config's own ranges (config/ranges.py), checked
by the CLI before anything is built: the torch device exists, the run fits in this machine's memory, and the
reference duration lies where the reference family is valid.

The valid range of the reference family (sim/trajectory.py: impulse-balanced Bezier ramps, -40 deg / +70 deg,
so that an ideal point mass ends at rest), measured on the default drone with nominal coefficients
(folded and open wings, `flysquirrel fly --duration T --wings folded|open`):
    T = 0.6 s: v_B - v_E = -0.12 m/s (the drone is faster at E than at B: too short to brake);
    T = 0.7 s: +0.16 m/s;  T = 3.2 s (open): v_E = +0.035 m/s;  T = 3.25 s (open): v_E = -0.06 m/s (backwards).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from flysquirrel.config.flight import FlightConfig
from flysquirrel.config.ranges import short
from flysquirrel.errors import ConfigError

VALID_DURATION_S = (0.7, 3.2)
"""T, s, over which the reference brakes the drone to a stop at E without flying it backwards (module doc)."""
REST_S = 0.5
"""The rest after D in the size estimate, s (TrajectoryConfig.rest_s)."""
ENV_BYTES = 4096
"""Memory per env of the simulator's state, its controller and the observation history, B (3 kB measured:
`fly --num-envs 20000 --no-plot` peaks 60 MB above one env)."""
RECORD_BYTES_PER_STEP = 256
"""Memory per env and control step of a recorded flight log, B (180 B measured: `fly --num-envs 20000 --plot`,
600 steps, 2.1 GB above one env)."""
ROLLOUT_BYTES_PER_STEP = 1024
"""Memory per env and rollout step of PPO's storage (observations, actions, values, log-probabilities,
normal parameters), B."""


def check_device(device: str, *, where: str = "sim.device") -> None:
    """A ConfigError unless `device` names a torch device this build and machine have."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        raise ConfigError(f"{where} {short(device)} is not a torch device; use cpu, cuda or cuda:N") from None
    if dev.type == "cpu":
        return
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ConfigError(f"{where} {short(device)}: CUDA is not available here (torch {torch.__version__}); "
                              "use cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ConfigError(f"{where} {short(device)}: this machine has {torch.cuda.device_count()} CUDA "
                              f"device(s); use cuda:0..cuda:{torch.cuda.device_count() - 1}")
        return
    if dev.type == "mps" and torch.backends.mps.is_available():
        return
    raise ConfigError(f"{where} {short(device)}: not available on this machine; use cpu or cuda")


def check_duration(duration_s: float, *, flag: str = "--duration") -> None:
    """A ConfigError naming VALID_DURATION_S when the reference duration is outside it."""
    lo, hi = VALID_DURATION_S
    if duration_s <= 0:
        return  # the command's own check says "must be > 0"
    if not lo <= duration_s <= hi:
        raise ConfigError(
            f"{flag} {short(duration_s)} s is outside the reference family's valid range {lo}-{hi} s (shorter: "
            f"the drone is still faster at E than at B; longer: it flies backwards at E); pick T in {lo}-{hi} s "
            "(the paper's: 2.0, 2.3, 2.6)"
        )


def machine_memory_bytes() -> int | None:
    """Physical memory of this machine, B (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def estimate_bytes(*, num_envs: int, duration_s: float, control_hz: float, substeps: int = 1, record: bool = False,
                   rollout_steps: int = 0) -> float:
    """A lower estimate of a run's memory, B: the envs' state (x the substeps' temporaries), a recorded log of
    every control step of the flight, PPO's rollout storage."""
    steps = (duration_s + REST_S) * control_hz
    per_env = ENV_BYTES * (1 + min(substeps, 64) / 64) + (RECORD_BYTES_PER_STEP * steps if record else 0.0)
    return float(num_envs) * (per_env + ROLLOUT_BYTES_PER_STEP * rollout_steps)


def check_memory(need_bytes: float, *, what: str) -> None:
    have = machine_memory_bytes()
    if have is not None and need_bytes > have:
        raise ConfigError(f"{what} needs at least {need_bytes / 2**30:.3g} GiB, more than this machine's "
                          f"{have / 2**30:.3g} GiB of memory; lower it")


def _found(args: object, name: str) -> list:
    """The values of every field called `name` in the (nested) dataclass `args`."""
    out, stack = [], [args]
    while stack:
        node = stack.pop()
        for f in dataclasses.fields(node):
            value = getattr(node, f.name)
            if f.name == name:
                out.append(value)
            if dataclasses.is_dataclass(value) and not isinstance(value, type):
                stack.append(value)
    return out


def check_out(out: Path, *, flag: str = "--out") -> None:
    """A ConfigError when `out` cannot be written: a folder above it is a file, or the nearest existing folder
    above it is not writable (checked before the run, so that a long run does not end in a failed write)."""
    out = Path(out)
    for parent in out.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{flag} {out}: {parent} is a file, not a folder; pick another {flag}")
            if not os.access(parent, os.W_OK | os.X_OK):
                raise ConfigError(f"{flag} {out}: the folder {parent} is not writable; pick another {flag}")
            return


def check_command(args: object) -> None:
    """The checks of this module on a command's parsed arguments (a dataclass of flags and configs)."""
    if not dataclasses.is_dataclass(args):
        return
    out = getattr(args, "out", None)
    if isinstance(out, Path):
        check_out(out)
    for flag in ("durations", "crop_after_b"):
        for d in getattr(args, flag, None) or ():
            if isinstance(d, int | float) and not (0 < d <= 60):
                raise ConfigError(f"--{flag.replace('_', '-')} {short(d)}: each must be a duration in (0, 60] s, "
                                  "e.g. 2.0 2.3 2.6")
    for device in _found(args, "device"):
        if isinstance(device, str):
            check_device(device, where="--device" if device in _direct(args, "device") else "sim.device")
    flights = [f for f in _found(args, "flight") if isinstance(f, FlightConfig)]
    flight = flights[0] if flights else FlightConfig()
    train = next((t for t in _found(args, "train") if dataclasses.is_dataclass(t)), None)
    duration = getattr(args, "duration", None)
    if isinstance(duration, int | float) and not isinstance(duration, bool):
        check_duration(float(duration))
    if train is not None and getattr(train, "task", None) == "paper":
        check_duration(train.duration_s)
    num_envs = getattr(args, "num_envs", None)
    if train is not None and getattr(args, "method", "ppo") == "ppo":
        need = estimate_bytes(num_envs=train.num_envs, duration_s=train.duration_s, control_hz=flight.sim.control_hz,
                              substeps=flight.sim.substeps, rollout_steps=train.steps_per_env)
        check_memory(need, what=f"--num-envs {train.num_envs} x --steps-per-env {train.steps_per_env}")
    elif isinstance(num_envs, int) and not isinstance(num_envs, bool):
        need = estimate_bytes(num_envs=num_envs, duration_s=float(duration or 2.0), control_hz=flight.sim.control_hz,
                              substeps=flight.sim.substeps, record=bool(getattr(args, "plot", False)))
        check_memory(need, what=f"--num-envs {num_envs}")
    episodes = getattr(args, "episodes", None)
    if isinstance(episodes, int) and not isinstance(episodes, bool):
        need = estimate_bytes(num_envs=episodes, duration_s=float(duration or 2.0), control_hz=flight.sim.control_hz,
                              substeps=flight.sim.substeps)
        check_memory(need, what=f"--episodes {episodes}")


def _direct(args: object, name: str) -> list:
    return [getattr(args, f.name) for f in dataclasses.fields(args) if f.name == name]
