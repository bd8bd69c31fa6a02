"""The reproduce plan without running it: stage order, which stages share a worker pool, cache keys; the
independent oracle stages scheduled by the process pool and by a local Ray instance give the same files."""

from __future__ import annotations

import dataclasses
import itertools
import json

import pytest

from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.pipeline import plan, steps


def _plan(tmp_path, **kw):
    return plan.build_plan(steps.RunSpec(out=tmp_path / "run", preset_name="smoke", **kw))


def test_stages_in_order_and_pools_of_independent_stages(tmp_path):
    stages = _plan(tmp_path)
    names = [s.name for s in stages]
    order = ["demos", "pretrain", "simulator", "ensemble", "variants", "experiments", "artifacts", "figures"]
    assert [n for n in names if n in order] == order
    # smoke: 2 modes x 3 durations x 2 seeds trainings, then one oracle and one evaluation per duration
    groups = [(pool, [s.name for s in group]) for pool, group in itertools.groupby(stages, key=lambda s: s.pool)]
    pools = [(pool, len(members)) for pool, members in groups if pool is not None]
    assert pools == [("train", 12), ("oracle", 3), ("evaluate", 3)]
    assert names.index("oracle-2.6") < names.index("evaluate-2.0")  # an evaluation reads the oracle's file
    assert len(set(names)) == len(names)


def test_keys_follow_the_settings_and_the_flight(tmp_path):
    key = {s.name: s.key for s in _plan(tmp_path)}
    other_seed = {s.name: s.key for s in _plan(tmp_path, seed=1)}
    flight = dataclasses.replace(FlightConfig(), servo=dataclasses.replace(FlightConfig().servo, model="ideal"))
    other_flight = {s.name: s.key for s in _plan(tmp_path, flight=flight)}
    for name in ("demos", "simulator", "oracle-2.3"):  # no input files: the key is computable up front
        assert key[name]() == key[name]()  # deterministic
        assert key[name]() != other_seed[name]() and key[name]() != other_flight[name]()


def test_the_demos_key_follows_the_pilot_and_augmentation_defaults(tmp_path, monkeypatch):
    # issue 18: the key is derived from what the stage reads (steps.demos_settings), defaults included
    from flysquirrel.config import AugmentConfig, PilotConfig

    key = {s.name: s.key for s in _plan(tmp_path)}["demos"]()
    monkeypatch.setattr(steps, "PilotConfig", lambda **kw: dataclasses.replace(PilotConfig(**kw), reaction_delay_s=0.3))
    pilot_key = {s.name: s.key for s in _plan(tmp_path)}["demos"]()
    monkeypatch.undo()
    monkeypatch.setattr(steps, "AugmentConfig",
                        lambda **kw: dataclasses.replace(AugmentConfig(**kw), sigma_pos_m=0.002))
    augment_key = {s.name: s.key for s in _plan(tmp_path)}["demos"]()
    assert len({key, pilot_key, augment_key}) == 3
    assert steps.demos_settings(steps.RunSpec(out=tmp_path, preset_name="smoke"))["pilot"] == PilotConfig(seed=0)


def test_a_file_as_run_folder_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ConfigError, match="is a file"):
        plan.check_folder(f, {}, force=False)
@pytest.mark.slow
def test_ray_local_and_the_process_pool_write_the_same_files(tmp_path):
    """`reproduce --ray local` and `--workers 2` schedule the same stage functions: the three oracle stages (no
    inputs) through each, then their files compared byte for byte (same machine, same code path)."""
    pytest.importorskip("ray")
    import ray

    out = {}
    for how in ("pool", "ray"):
        spec = steps.RunSpec(out=tmp_path / how, preset_name="smoke")
        spec.out.mkdir()
        todo = [(s, s.key()) for s in plan.build_plan(spec) if s.pool == "oracle"]
        book = plan.StageBook.open(spec.out)
        plan._run_parallel(spec, todo, book, lambda *a: None, workers=2, ray_address="local" if how == "ray" else None)
        out[how] = {p.name: p.read_bytes() for p in sorted((spec.out / "results").glob("oracle-*.json"))}
        assert set(book.record) == {s.name for s, _ in todo}
    ray.shutdown()
    assert len(out["pool"]) == 3 and out["pool"] == out["ray"]


def test_compare_finds_every_difference_but_the_timings():
    from flysquirrel.pipeline.compare import differences

    a = {"table3": {"2.3": [1.0, 2.0]}, "created_utc": "x", "stage_timings_s": {"demos": 1.0}, "n": 1}
    assert differences(a, json.loads(json.dumps(a))) == []
    b = {"table3": {"2.3": [1.0, 2.5]}, "created_utc": "y", "stage_timings_s": {"demos": 2.0}, "extra": 0, "n": 1}
    assert differences(a, b) == [("/extra", "missing in a"), ("/table3/2.3[1]", "2.0 vs 2.5")]
