"""`flysquirrel reproduce`: the paper's pipeline, its tables and figures, and more, into one run folder.

Stages (flysquirrel.pipeline.steps) talk through files in the run folder; a rerun skips the stages whose
settings and input files are unchanged, and an interrupted run continues where it stopped (a training
stage resumes from its own checkpoint). `flysquirrel report DIR` rebuilds the report from results.json.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from flysquirrel.errors import ConfigError, DataError

SIM_EPISODES = {"smoke": 16, "default": 256, "paper": 1024}


@dataclass(frozen=True)
class ReproduceArgs:
    """Reproduce the paper: demos -> base -> residual and naive PPO -> evaluations -> experiments -> report."""

    preset: Literal["smoke", "default", "paper"] = "default"
    """Size of the run: smoke (CI, ~3 min), default (this 2-core CPU, <= 20 min), paper (full scale, a GPU)."""
    out: Path = Path("runs/reproduce")
    """Run folder."""
    seed: int = 0
    """Seed of every stage (pilots, augmentation, pretraining, PPO, randomized episodes)."""
    device: str = "cpu"
    """Device of the PPO training ('cuda' on a GPU machine)."""
    force: bool = False
    """Reuse a run folder that holds another run (other preset or seed, or an older results schema)."""


@dataclass(frozen=True)
class ReportArgs:
    """Rebuild report.html and report.md of a run folder from its results.json alone."""

    run: tyro.conf.Positional[Path]
    """The run folder (holding results.json)."""


def run_report(args: ReportArgs) -> int:
    from flysquirrel.report import build_report

    html, md = build_report(Path(args.run))
    print(f"report: {html}\nmarkdown: {md}")
    return 0


def check_folder(out: Path, config: dict, *, force: bool) -> None:
    """Refuse a folder holding another run (config) or results of another schema, unless --force."""
    import json

    from flysquirrel.pipeline.results import SCHEMA

    cfg_path, res_path = out / "config.json", out / "results.json"
    if force:
        return
    if cfg_path.exists():
        try:
            saved = json.loads(cfg_path.read_text())
        except json.JSONDecodeError:
            raise DataError(f"{cfg_path}: not JSON; pass --force to replace the run or pick another --out") from None
        if saved != config:
            diff = sorted(k for k in set(saved) | set(config) if saved.get(k) != config.get(k))
            raise ConfigError(
                f"run folder {out} already exists with another run ({', '.join(diff)} differ); pick another "
                "--out or pass --force to replace it"
            )
    if res_path.exists():
        try:
            schema = json.loads(res_path.read_text()).get("schema")
        except (json.JSONDecodeError, AttributeError):
            schema = None
        if schema != SCHEMA:
            raise DataError(
                f"{res_path}: results schema {schema!r}, this version writes {SCHEMA!r}; pass --force to "
                "rerun into this folder or pick another --out"
            )


def run(args: ReproduceArgs) -> int:
    import torch
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from flysquirrel.config import FlightConfig, to_dict
    from flysquirrel.io import write_json
    from flysquirrel.pipeline import steps
    from flysquirrel.pipeline.presets import DURATIONS_S, MODES, get_preset
    from flysquirrel.pipeline.results import assemble
    from flysquirrel.pipeline.stages import StageBook, stage_key
    from flysquirrel.report import build_report

    preset = get_preset(args.preset)
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"--device {args.device}: CUDA is not available here; use --device cpu")
    out = Path(args.out)
    import json

    config = {"preset": args.preset, "seed": args.seed, "reproduce": preset.to_dict(),
              "flight": to_dict(FlightConfig())}
    config = json.loads(json.dumps(config))  # as it reads back from config.json (tuples -> lists)
    check_folder(out, config, force=args.force)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "config.json", config)
    torch.set_num_threads(1)  # small batches: one thread is fastest on the 2-core CPU (README, Speed)
    book = StageBook.open(out)
    seed = args.seed
    base = out / "base" / "model.pt"
    console = Console()

    plan: list[tuple[str, callable, callable]] = [
        ("demos", lambda: stage_key({"copies": preset.copies, "seed": seed}),
         lambda: steps.demos_stage(out, preset, seed)),
        ("pretrain", lambda: stage_key({"preset": preset.pretrain, "seed": seed}, [out / "demos" / "demos.h5"]),
         lambda: steps.pretrain_stage(out, preset, seed)),
    ]
    for mode in MODES:
        for d in DURATIONS_S:
            cfg = steps.train_config(preset, mode, d, seed, args.device)
            plan.append((
                f"train-{mode}-{steps.tkey(d)}",
                lambda cfg=cfg, mode=mode: stage_key(cfg.__dict__, [base] if mode == "residual" else []),
                lambda mode=mode, d=d: steps.train_stage(out, preset, mode, d, seed, args.device),
            ))
    plan.append(("simulator", lambda: stage_key({"episodes": SIM_EPISODES[args.preset], "seed": seed}),
                 lambda: steps.simulator_stage(out, episodes=SIM_EPISODES[args.preset], seed=seed)))
    policies = [steps.policy_path(out, m, d) for m in MODES for d in DURATIONS_S]
    for d in DURATIONS_S:
        plan.append((
            f"evaluate-{steps.tkey(d)}",
            lambda d=d: stage_key({"episodes": preset.episodes, "seed": seed, "d": d},
                                  [base, *(steps.policy_path(out, m, d) for m in MODES)]),
            lambda d=d: steps.evaluate_stage(out, preset, d, seed),
        ))
    plan.append(("experiments",
                 lambda: stage_key({"episodes": preset.experiment_episodes, "seed": seed,
                                    "unseen": preset.unseen_durations_s}, policies),
                 lambda: steps.experiments_stage(out, preset, seed)))
    plan.append(("figures",
                 lambda: stage_key({"gif": preset.gif}, sorted((out / "results").glob("eval-T*.json"))),
                 lambda: steps.figures_stage(out, preset)))

    ran, skipped = [], []
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                  TimeElapsedColumn(), console=console, transient=False) as bar:
        task = bar.add_task("reproduce", total=len(plan) + 1)
        for name, key_fn, fn in plan:
            bar.update(task, description=f"reproduce: {name}")
            (ran if book.run(name, key_fn(), fn) else skipped).append(name)
            bar.advance(task)
        bar.update(task, description="reproduce: report")
        results = assemble(out, preset=args.preset, seed=seed, config=config, stage_timings=book.wall_s())
        write_json(out / "results.json", results)
        html, md = build_report(out)
        bar.advance(task)
    if skipped:
        console.print(f"skipped (inputs and settings unchanged): {', '.join(skipped)}")
    print_summary(results, console)
    console.print(f"markdown: {md}")
    console.print(f"report: {html}")
    return 0


def print_summary(results: dict, console) -> None:
    from rich.table import Table

    names = ("residual", "nominal", "naive", "base", "pilot", "open")
    table = Table(title="Table III: v_B - v_E \\[m/s], closed loop, randomized (means; ± std in the report)")
    for col in ("T", *names, "paper res.", "paper nom."):
        table.add_column(col, justify="right")
    for t, c in results["table3"].items():
        cl = c["closed_loop"]
        cells = [f"{cl[n]['mean']:.3f}" if n in cl else "—" for n in names]
        table.add_row(t, *cells, f"{c['paper_residual']:.4f}", f"{c['paper_nominal']:.4f}")
    console.print(table)
    timings = results["stage_timings_s"]
    console.print(f"stage wall time (this and earlier runs of the stages): {sum(timings.values()):.0f} s")
