"""`flysquirrel bench sim`'s K steps per call: the per-call overhead fit and the rows of a tiny eager run."""

import pytest

from flysquirrel.bench.sim import bench_sim, call_overhead_us
from flysquirrel.errors import ConfigError


def test_call_overhead_is_the_intercept_of_call_time_against_k():
    # K = 1, 8 at 300 and 650 us: 350 / 7 = 50 us per step, 300 - 50 = 250 us per call
    assert call_overhead_us([1, 8], [300.0, 650.0]) == pytest.approx(250.0)
    # three points off a line 100 + 10 K by -1, +2, -1 us (residuals sum to zero): the same line
    assert call_overhead_us([1, 2, 3], [109.0, 122.0, 129.0]) == pytest.approx(100.0)


def test_rows_per_steps_per_call_with_the_overhead():
    rows = bench_sim(num_envs=(4,), substeps=(1,), modes=("eager",), seconds=0.2, steps_per_call=(1, 3))
    assert [r["steps_per_call"] for r in rows] == [1, 3]
    for r in rows:
        # step_us = 1e6 N / rate is one control step of all N envs; a call flies K of them
        assert r["call_us"] == pytest.approx(r["steps_per_call"] * r["step_us"])
        assert r["finite"]
        assert r["overhead_us"] == call_overhead_us([1, 3], [rows[0]["call_us"], rows[1]["call_us"]])


def test_steps_per_call_must_be_positive():
    with pytest.raises(ConfigError, match="steps-per-call"):
        bench_sim(num_envs=(4,), substeps=(1,), modes=("eager",), seconds=0.2, steps_per_call=(0,))


def test_family_refuses_steps_per_call_above_one():
    # the K-step chunk flies the model's own vehicle: the family's per-env vehicle keeps one step per call
    with pytest.raises(ConfigError, match="--task family flies one step per call"):
        bench_sim(num_envs=(1,), substeps=(1,), modes=("eager",), seconds=0.1, steps_per_call=(1, 4), task="family")
