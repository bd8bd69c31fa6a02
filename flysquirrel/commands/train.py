"""`flysquirrel train`: residual (or naive) PPO for one reference duration (paper §III-B; SPEC §7; `--task brake`,
the default), or with `--task family` (earlier: `--task generalist`) one policy for the maneuver family (issue 12
item 6; docs/generalist.md): residual PPO, or with `--method trigger` the event-triggered controller fitted by
direct search (learn/trigger.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import tyro

from flysquirrel.commands import FlightFlags
from flysquirrel.config import PRESETS, FlightConfig, PresetName, TrainConfig, TriggerConfig
from flysquirrel.config.files import flight_config_from_file
from flysquirrel.errors import ConfigError
from flysquirrel.io import write_json
from flysquirrel.runfolder import run_folder


@dataclass(frozen=True)
class TrainArgs:
    """Train the wing controller with PPO on rsl_rl (residual on top of the pretrained base, or naive)."""

    base: Path | None = None
    """Base policy (model.pt from `flysquirrel pretrain`); required for --mode residual."""
    preset: PresetName = "default"
    """Where every PPO setting below starts (flags override it): 'paper' (4096 envs, 12-step rollouts,
    minibatch 8192: a GPU), 'default' (this 2-core CPU, ~1 min), 'smoke' (seconds, for tests)."""
    out: Path | None = None
    """Run folder (default runs/train/<mode>-T<duration>, or runs/train/<mode>-<task> for the family)."""
    resume: bool = False
    """Continue from the run folder's last checkpoint (same flags); ends where an uninterrupted run would."""
    force: bool = False
    """Replace an earlier run in --out."""
    threads: int | None = None
    """torch CPU threads (None: torch's default)."""
    progress: bool = True
    """Show the progress bar."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields; flags override it."""
    method: Literal["ppo", "trigger"] = "ppo"
    """--task family only: 'ppo' (residual PPO on the base, the flags above) or 'trigger' (an opening threshold
    on t - t_B learned from the reference and the measured state by CMA-ES on exact returns, --trigger.*; no base;
    docs/generalist.md)."""
    trigger: TriggerConfig = field(default_factory=TriggerConfig)
    flight: FlightFlags = field(default_factory=FlightConfig)
    train: Annotated[TrainConfig, tyro.conf.arg(name="")] = field(default_factory=lambda: PRESETS["default"].train)

    @staticmethod
    def defaults(preset: str, config: Path | None) -> TrainArgs:

        flight = FlightConfig() if config is None else flight_config_from_file(config)
        return TrainArgs(flight=flight, train=PRESETS[preset].train)


def run(args: TrainArgs) -> int:
    import contextlib
    import os

    import torch

    from flysquirrel.commands import set_threads
    from flysquirrel.learn.train import RUN_FILES, run_config, train
    from flysquirrel.learn.vae import load_base_policy

    cfg = args.train
    set_threads(args.threads)
    if args.method == "trigger":
        return _run_trigger(args)
    if cfg.mode == "residual" and args.base is None:
        extra = "; or --method trigger, which needs no base" if cfg.task_name == "family" else ""
        raise ConfigError(f"--mode residual needs --base PATH (a model.pt from `flysquirrel pretrain`){extra}")
    if cfg.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {cfg.device}: CUDA is not available here; use --device cpu")
    base = args.base if cfg.mode == "residual" else None
    if base is not None:
        load_base_policy(base)  # a wrong file fails here, before the run folder is touched
    name = f"{cfg.mode}-T{cfg.duration_s:.2f}" if cfg.task_name == "brake" else f"{cfg.mode}-{cfg.task}"
    out = Path(args.out) if args.out is not None else Path("runs/train") / name
    rank0 = int(os.environ.get("RANK", "0")) == 0  # under torchrun only rank 0 locks, prepares and writes the folder
    with run_folder(out, resume=args.resume, force=args.force, holds=RUN_FILES) if rank0 else contextlib.nullcontext():
        if rank0 and not args.resume:
            write_json(out / "config.json", run_config(cfg, base, args.flight))
        result = train(cfg, out=out, base_path=base, resume=args.resume, progress=args.progress, flight=args.flight)
    last = result.last
    print(
        f"train: {cfg.mode} {f'T = {cfg.duration_s} s' if cfg.task_name == 'brake' else 'maneuver family'}, "
        f"{result.iterations} iterations in {result.wall_s:.0f} s; "
        f"last v_B {last.get('v_B', float('nan')):.3f}, v_E {last.get('v_E', float('nan')):.3f}, "
        f"v_B - v_E {last.get('decreased_velocity', float('nan')):.3f} m/s -> {out / 'policy.pt'}"
    )
    return 0


def _run_trigger(args: TrainArgs) -> int:
    import dataclasses

    from flysquirrel.commands import say
    from flysquirrel.io import code_version
    from flysquirrel.learn.train import RUN_FILES
    from flysquirrel.learn.trigger import train_trigger

    if args.train.task_name != "family":
        raise ConfigError("--method trigger is the maneuver family's; add --task family (earlier: --task generalist)")
    if args.resume:
        raise ConfigError("--method trigger has no checkpoints to resume (a fit takes minutes); drop --resume")
    out = Path(args.out) if args.out is not None else Path("runs/train/trigger-generalist")
    with run_folder(out, force=args.force, holds=RUN_FILES, resumable=False):
        write_json(out / "config.json", {"method": "trigger", "trigger": dataclasses.asdict(args.trigger),
                                         "flight": dataclasses.asdict(args.flight), "code": code_version()})
        summary = train_trigger(args.trigger, out=out, flight=args.flight, log=say)
    val = summary["validation_return"]
    print(f"train: trigger generalist in {summary['wall_s']:.0f} s; validation return {val['fitted']:.4f} vs "
          f"{val['start']:.4f} for the best fixed schedule ({val['fitted_minus_start']:+.4f}), kept the "
          f"{summary['kept'].split(' ')[0]} -> {out / 'policy.pt'}")
    return 0
