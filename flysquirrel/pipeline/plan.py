"""The plan of `flysquirrel reproduce`: its stages in order, their cache keys, and the run that skips what
is done and continues what was interrupted.

Each stage has a key: the hash of its own settings and of the files it reads. `stages.json` in the
run folder records, per stage, the key it last completed with, its outputs and its wall time. A stage
is skipped when its key is unchanged and its outputs exist; otherwise it runs (training stages resume
from their own checkpoints, see `pipeline.steps`). The record is written atomically after each stage,
so an interrupted run loses at most the stage that was running.

Every stage writes its progress lines into logs/<stage>.log and hands them to the caller's `on_event`
(the command prints them: a progress bar on a terminal, plain lines otherwise).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import hashlib
import json
import multiprocessing as mp
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from flysquirrel import paper
from flysquirrel.config import FlightConfig, get_preset, to_dict
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import file_sha256, write_json
from flysquirrel.pipeline import beyond, steps
from flysquirrel.pipeline.results import SCHEMA, assemble
from flysquirrel.runfolder import run_folder

RECORD = "stages.json"
FILES_VERSION = 3
"""Version of what the stages write (bump when a stage's files change): part of every key, so a run
folder from an older version reruns its stages instead of handing old files to new ones."""


def stage_key(settings: object, inputs: Sequence[Path] = ()) -> str:
    """sha256 of the settings (JSON), FILES_VERSION and the input files' contents."""
    blob = json.dumps({"files_version": FILES_VERSION, "settings": settings}, sort_keys=True, default=str)
    hashes = [file_sha256(p) for p in inputs]
    return hashlib.sha256((blob + "|" + "|".join(hashes)).encode()).hexdigest()


@dataclass
class StageBook:
    """The run folder's stages.json, read once and rewritten after every stage."""

    run_dir: Path
    record: dict = field(default_factory=dict)

    @classmethod
    def open(cls, run_dir: Path) -> StageBook:
        path = Path(run_dir) / RECORD
        try:
            record = json.loads(path.read_text()) if path.exists() else {}
        except ValueError:  # not JSON, not UTF-8
            record = None
        if not isinstance(record, dict) or not all(isinstance(v, dict) for v in record.values()):
            raise DataError(f"{path}: not a stage record; delete it (the stages rerun) or pass --force")
        return cls(Path(run_dir), record)

    def is_done(self, name: str, key: str) -> bool:
        entry = self.record.get(name)
        if not entry or entry.get("key") != key:
            return False
        return all((self.run_dir / p).exists() for p in entry.get("outputs", []))

    def start(self, name: str) -> None:
        """A stage begins: its old record goes first, so an interruption leaves it to run again."""
        self.record.pop(name, None)
        self._save()

    def finish(self, name: str, key: str, outputs: Sequence[Path], wall_s: float) -> None:
        self.record[name] = {
            "key": key,
            "wall_s": wall_s,
            "outputs": [str(Path(p).relative_to(self.run_dir)) for p in outputs],
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        self._save()

    def wall_s(self) -> dict[str, float]:
        return {k: float(v["wall_s"]) for k, v in self.record.items()}

    def _save(self) -> None:
        write_json(self.run_dir / RECORD, self.record)


# ------------------------------------------------------------------------------------------ the plan

Event = Callable[[str, str, dict], None]
"""on_event(kind, stage, data): kind 'start' (data: index, total), 'line' (data: text), 'end' (data: wall_s,
ran) or 'skip'."""


@dataclass(frozen=True)
class Stage:
    name: str
    key: Callable[[], str]
    """The stage's cache key, computed when the stage comes up (its input files exist only then)."""
    run: Callable[[steps.Log], Sequence[Path]]
    """Runs the stage with a line logger; returns its output paths."""
    pool: str | None = None
    """Stages next to each other with the same pool name are independent: they run side by side in worker
    processes (the trainings; the oracles; the evaluations). None: alone, in this process."""


def run_config(spec: steps.RunSpec) -> dict:
    """The run folder's config.json: what decides every number of the run (as it reads back from JSON); its
    "flight" section loads back with `--config`."""
    config = {"preset": spec.preset_name, "seed": spec.seed, "reproduce": spec.preset.to_dict(),
              "flight": to_dict(spec.flight)}
    return json.loads(json.dumps(config))


def check_folder(out: Path, config: dict, *, force: bool) -> None:
    """Refuse a path that is a file, or a folder holding another run (config) or results of another schema,
    unless --force (which replaces the run's record, never a file)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a run folder; pick another --out")
    cfg_path, res_path = out / "config.json", out / "results.json"
    if force:
        return
    if cfg_path.exists():
        try:
            saved = json.loads(cfg_path.read_text())
        except ValueError:  # not JSON, not UTF-8
            saved = None
        if not isinstance(saved, dict):
            raise DataError(f"{cfg_path}: not a run's JSON config; pass --force to replace the run or pick another "
                            "--out")
        if saved != config:
            diff = sorted(k for k in set(saved) | set(config) if saved.get(k) != config.get(k))
            raise ConfigError(
                f"run folder {out} already exists with another run ({', '.join(diff)} differ); pick another "
                "--out or pass --force to replace it"
            )
    if res_path.exists():
        try:
            schema = json.loads(res_path.read_text()).get("schema")
        except (ValueError, AttributeError):  # not JSON, not UTF-8, not a mapping
            schema = None
        if schema != SCHEMA:
            raise DataError(
                f"{res_path}: results schema {schema!r}, this version writes {SCHEMA!r}; pass --force to "
                "rerun into this folder or pick another --out"
            )


def _plain(settings: dict) -> dict:
    """A stage's settings with every config as its dict (what the key hashes)."""
    return {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in settings.items()}


def build_plan(spec: steps.RunSpec) -> list[Stage]:
    """The stages in order (`pipeline.steps`), each with its key (which holds the flight config)."""
    out, preset, seed = spec.out, spec.preset, spec.seed
    flight = to_dict(spec.flight)

    def key(settings: dict, inputs: Sequence[Path] = ()) -> str:
        return stage_key({**settings, "flight": flight}, inputs)

    base = out / "base" / "model.pt"
    plan = [
        Stage("demos", lambda: key(_plain(steps.demos_settings(spec))), lambda log: steps.demos_stage(spec, log)),
        Stage("pretrain", lambda: key({"pretrain": dataclasses.asdict(preset.pretrain), "seed": seed},
                                      [out / "demos" / "demos.h5"]),
              lambda log: steps.pretrain_stage(spec, log)),
    ]
    for mode in steps.MODES:
        for d in paper.DURATIONS_S:
            for k in range(preset.seeds):
                cfg = steps.train_config(preset, mode, d, seed + k, spec.device)
                plan.append(Stage(
                    f"train-{mode}-{steps.tkey(d)}-s{k}",
                    lambda cfg=cfg, mode=mode: key(dataclasses.asdict(cfg), [base] if mode == steps.RESIDUAL else []),
                    lambda log, mode=mode, d=d, k=k: steps.train_stage(spec, mode, d, k, log),
                    pool="train",
                ))
    plan.append(Stage("simulator", lambda: key({"episodes": preset.episodes, "seed": seed}),
                      lambda log: steps.simulator_stage(spec, log)))
    for d in paper.DURATIONS_S:
        plan.append(Stage(
            f"oracle-{steps.tkey(d)}",
            lambda d=d: key({"episodes": preset.oracle_episodes, "seeds": preset.seeds, "seed": seed, "d": d,
                             "eval_episodes": preset.train.eval_episodes, "coarse": preset.oracle_coarse}),
            lambda log, d=d: steps.oracle_stage(spec, d, log),
            pool="oracle",
        ))
    policies = [steps.policy_path(out, m, d, k) for m in steps.MODES for d in paper.DURATIONS_S
                for k in range(preset.seeds)]
    for d in paper.DURATIONS_S:
        inputs = [base, steps.oracle_path(out, d), *(steps.policy_path(out, m, d, k) for m in steps.MODES
                                                     for k in range(preset.seeds))]
        plan.append(Stage(
            f"evaluate-{steps.tkey(d)}",
            lambda d=d, inputs=inputs: key({"episodes": preset.episodes, "seed": seed, "d": d}, inputs),
            lambda log, d=d: steps.evaluate_stage(spec, d, log),
            pool="evaluate",
        ))
    plan.append(Stage("ensemble",
                      lambda: key({"members": preset.ensemble_members, "episodes": preset.ensemble_episodes,
                                   "seed": seed},
                                  [base, *policies, *(steps.oracle_path(out, d) for d in paper.DURATIONS_S),
                                   beyond.posterior_file()]),
                      lambda log: beyond.ensemble_stage(spec, log)))
    plan.append(Stage("variants",
                      lambda: key({"episodes": preset.experiment_episodes, "seed": seed, "coarse": preset.oracle_coarse,
                                   "variants": list(beyond.VARIANTS), "durations": preset.variant_durations_s},
                                  [base, *policies, *(steps.oracle_path(out, d) for d in paper.DURATIONS_S)]),
                      lambda log: beyond.variants_stage(spec, log)))
    plan.append(Stage("experiments",
                      lambda: key({"episodes": preset.experiment_episodes, "seed": seed,
                                   "unseen": preset.unseen_durations_s}, policies),
                      lambda log: beyond.experiments_stage(spec, log)))
    plan.append(Stage("artifacts", lambda: key({"video_fps": preset.video_fps, "seeds": preset.seeds},
                                               [base, *policies, out / "demos" / "demos.h5",
                                                steps.flight_path(out, 2.3, steps.RESIDUAL),
                                                steps.flight_path(out, 2.3, steps.NOMINAL)]),
                      lambda log: steps.artifacts_stage(spec, log)))
    plan.append(Stage("figures", lambda: key({"gif": preset.gif}, sorted((out / "results").glob("eval-T*.json"))),
                      lambda log: steps.figures_stage(spec, log)))
    return plan


def run_pipeline(out: Path, *, preset_name: str, seed: int = 0, device: str = "cpu",
                 flight: FlightConfig = FlightConfig(), force: bool = False, workers: int = 1,
                 ray_address: str | None = None, on_event: Event | None = None) -> dict:
    """Run (or continue) the reproduction in run folder `out`; returns results.json's content (also written).

    Parallel stages (the trainings) run `workers` at a time in a local process pool, or as Ray tasks on the
    cluster at `ray_address` ("local" starts a Ray instance on this machine; the run folder must be on a
    filesystem every node sees). Every stage is a deterministic function of its files, so the run folder
    and results.json are the same however the stages were scheduled (one torch thread per stage)."""
    get_preset(preset_name)  # a ConfigError for an unknown name, before anything is written
    out = Path(out)
    spec = steps.RunSpec(out=out, preset_name=preset_name, seed=seed, device=device, flight=flight)
    config = run_config(spec)
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    # one process per run folder: the lock is held until results.json is written (stages.json is rewritten
    # atomically under it); a folder of the same run continues, another run is refused unless --force
    with run_folder(out, resume=not force, force=force, clear=False):
        check_folder(out, config, force=force)
        return _run_locked(spec, config, workers=workers, ray_address=ray_address, on_event=on_event)


def _run_locked(spec: steps.RunSpec, config: dict, *, workers: int, ray_address: str | None,
                on_event: Event | None) -> dict:
    out, preset_name, seed = spec.out, spec.preset_name, spec.seed
    write_json(out / "config.json", config)
    emit = on_event or (lambda kind, stage, data: None)
    book = StageBook.open(out)
    plan = build_plan(spec)
    index = {stage.name: i for i, stage in enumerate(plan)}
    i = 0
    while i < len(plan):
        group = [plan[i]]
        while (group[-1].pool is not None and i + len(group) < len(plan)
               and plan[i + len(group)].pool == group[-1].pool):
            group.append(plan[i + len(group)])
        todo = []
        for stage in group:
            key = stage.key()
            emit("start", stage.name, {"index": index[stage.name], "total": len(plan)})
            if book.is_done(stage.name, key):
                emit("skip", stage.name, {"wall_s": book.wall_s().get(stage.name, 0.0), "ran": False})
            else:
                todo.append((stage, key))
        if len(todo) > 1 and (workers > 1 or ray_address):
            _run_parallel(spec, todo, book, emit, workers=workers, ray_address=ray_address)
        for stage, key in todo if not (len(todo) > 1 and (workers > 1 or ray_address)) else ():
            book.start(stage.name)
            with stage_log(out, stage.name, lambda line, s=stage.name: emit("line", s, {"text": line})) as log:
                t0 = time.perf_counter()
                outputs = stage.run(log)
            book.finish(stage.name, key, outputs, time.perf_counter() - t0)
            emit("end", stage.name, {"wall_s": book.wall_s()[stage.name], "ran": True})
        i += len(group)
    results = assemble(out, preset=preset_name, seed=seed, config=config, stage_timings=book.wall_s())
    write_json(out / "results.json", results)
    return results


def run_stage_by_name(spec: steps.RunSpec, name: str) -> tuple[list[str], float]:
    """One stage of the plan, in a worker process or a Ray task: (its outputs, its wall time). Its log lines
    go to logs/<stage>.log, which the scheduler follows."""
    import torch

    torch.set_num_threads(1)
    stage = next(s for s in build_plan(spec) if s.name == name)
    with stage_log(spec.out, name, lambda line: None) as log:
        t0 = time.perf_counter()
        outputs = stage.run(log)
    return [str(p) for p in outputs], time.perf_counter() - t0


def _run_parallel(spec: steps.RunSpec, todo: list, book: StageBook, emit: Event, *, workers: int,
                  ray_address: str | None) -> None:
    """Dispatch `todo` [(stage, key)] and record each as it finishes; their log lines are echoed meanwhile."""
    for stage, _ in todo:
        book.start(stage.name)
    keys = {stage.name: key for stage, key in todo}
    followers = {name: _LogFollower(spec.out / "logs" / f"{name}.log") for name in keys}

    def echo() -> None:
        for name, follower in followers.items():
            for line in follower.new_lines():
                emit("line", name, {"text": line})

    def done(name: str, outputs: list[str], wall_s: float) -> None:
        echo()
        book.finish(name, keys[name], [Path(p) for p in outputs], wall_s)
        emit("end", name, {"wall_s": wall_s, "ran": True})
        followers.pop(name, None)

    if ray_address:
        try:
            import ray
        except ImportError:
            raise ConfigError("--ray needs Ray: pip install -e '.[ray]' (or leave --ray out for the local "
                              "process pool)") from None

        if not ray.is_initialized():
            ray.init(address=None if ray_address == "local" else ray_address, num_cpus=workers if
                     ray_address == "local" else None, include_dashboard=False, log_to_driver=False)
        task = ray.remote(num_cpus=1)(run_stage_by_name)
        pending = {task.remote(spec, name): name for name in keys}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
            echo()
            for ref in ready:
                done(pending.pop(ref), *ray.get(ref))
        return
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        pending = {pool.submit(run_stage_by_name, spec, name): name for name in keys}
        while pending:
            finished, _ = concurrent.futures.wait(pending, timeout=2.0,
                                                  return_when=concurrent.futures.FIRST_COMPLETED)
            echo()
            for future in finished:
                done(pending.pop(future), *future.result())


class _LogFollower:
    """New whole lines of a growing log file (tail -f)."""

    def __init__(self, path: Path) -> None:
        self.path, self.pos, self.rest = path, 0, ""

    def new_lines(self) -> list[str]:
        if not self.path.exists():
            return []
        with open(self.path) as f:
            f.seek(self.pos)
            text = f.read()
            self.pos = f.tell()
        lines = (self.rest + text).split("\n")
        self.rest = lines.pop()
        return [line for line in lines if line and not line.startswith("--- ")]


@contextlib.contextmanager
def stage_log(run: Path, stage: str, echo: Callable[[str], None]) -> Iterator[Callable[[str], None]]:
    """A line logger for one stage: each line goes to logs/<stage>.log (flushed) and to `echo`; whatever the
    stage itself prints to stdout goes to the file too (the console shows only the progress)."""
    path = run / "logs" / f"{stage}.log"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", buffering=1) as f, contextlib.redirect_stdout(f):
        f.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} {stage}\n")

        def log(line: str) -> None:
            f.write(line + "\n")
            echo(line)

        yield log
