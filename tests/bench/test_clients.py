"""`flysquirrel bench gym` at toy size: every row measured, the JSON as documented."""

import json

import pytest

from flysquirrel.cli import main

pytest.importorskip("stable_baselines3")


def test_bench_gym_rows(one_torch_thread, capsys):
    assert main(["bench", "gym", "--num-envs", "4", "--seconds", "0.05", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["results"]
    assert [(r["client"], r["num_envs"]) for r in rows] == [("one-drone", 1), ("torch", 4), ("sb3", 4)]
    for r in rows:
        assert r["env_steps_per_s"] > 0 and r["cpu_us_per_env_step"] > 0 and r["calls"] >= 1


def test_bench_gym_bad_flags(capsys):
    assert main(["bench", "gym", "--seconds", "0"]) == 2
    assert "--seconds > 0" in capsys.readouterr().err
