"""`flysquirrel bench compare`: the missing-crazyflow error, the JSON from fake workers, one real run (slow).

The fake interpreter is a small script that answers like the real ones: the `import crazyflow` probe
prints a version, the flysquirrel worker (`-m flysquirrel.bench.sim_worker`) and the crazyflow worker
(`compare.py crazyflow`) print one JSON line. It logs each call (argv, CPU affinity, XLA_FLAGS)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flysquirrel.bench.compare as bc
from flysquirrel.config import SimConfig
from flysquirrel.errors import UserError

FAKE_PYTHON = """#!{python}
import json, os, sys
argv = sys.argv[1:]
log = os.environ["FAKE_LOG"]
with open(log) as f:
    calls = [json.loads(line) for line in f]
with open(log, "a") as f:
    f.write(json.dumps({{"argv": argv, "cpus": sorted(os.sched_getaffinity(0)),
                        "xla_flags": os.environ.get("XLA_FLAGS")}}) + "\\n")
if "-c" in argv:  # the `import crazyflow` probe
    print("0.4.0")
    sys.exit(0)
if "flysquirrel.bench.sim_worker" in argv:  # rounds 1, 2, 3: 3e6, 1e6, 2e6 env-steps/s
    k = sum("flysquirrel.bench.sim_worker" in c["argv"] for c in calls)
    rate, cpu_rate = (3e6, 1e6, 2e6)[k], (6e6, 2e6, 4e6)[k]
else:  # the crazyflow worker: always 1e6 (CPU time: 1.5e6)
    rate, cpu_rate = 1e6, 1.5e6
print("a line of compiler noise")
print(json.dumps({{"env_steps_per_s": rate, "cpu_env_steps_per_s": cpu_rate, "warmup_s": 1.0, "finite": True}}))
"""

NO_CRAZYFLOW_PYTHON = """#!/bin/sh
echo "Traceback (most recent call last):" >&2
echo "ModuleNotFoundError: No module named 'crazyflow'" >&2
exit 1
"""


def _script(path: Path, text: str) -> Path:
    path.write_text(text)
    path.chmod(0o755)
    return path


@pytest.fixture
def no_crazyflow(tmp_path) -> Path:
    return _script(tmp_path / "python-without-crazyflow", NO_CRAZYFLOW_PYTHON)


def _assert_one_line_fix(exc: pytest.ExceptionInfo) -> None:
    message = str(exc.value)
    assert "\n" not in message
    assert "pip install -e '.[compare]'" in message and "--crazyflow-python" in message


def test_missing_crazyflow_names_the_fix(no_crazyflow):
    with pytest.raises(UserError) as exc:
        bc.bench_compare(crazyflow_python=no_crazyflow)
    _assert_one_line_fix(exc)
    assert str(no_crazyflow) in str(exc.value) and "No module named 'crazyflow'" in str(exc.value)


def test_missing_crazyflow_in_the_current_interpreter(no_crazyflow, monkeypatch):
    # default: the interpreter that runs flysquirrel, here one without crazyflow
    monkeypatch.setattr(sys, "executable", str(no_crazyflow))
    with pytest.raises(UserError) as exc:
        bc.bench_compare()
    _assert_one_line_fix(exc)


def test_crazyflow_python_not_a_file(tmp_path):
    with pytest.raises(UserError) as exc:
        bc.bench_compare(crazyflow_python=tmp_path / "nope" / "python")
    _assert_one_line_fix(exc)


def test_bad_arguments():
    with pytest.raises(UserError, match="--rounds"):
        bc.bench_compare(rounds=0)


def test_json_from_fake_workers(tmp_path, monkeypatch):
    fake = _script(tmp_path / "fake-python", FAKE_PYTHON.format(python=sys.executable))
    log = tmp_path / "calls.jsonl"
    log.write_text("")
    monkeypatch.setenv("FAKE_LOG", str(log))
    monkeypatch.setattr(sys, "executable", str(fake))  # the flysquirrel worker's interpreter
    r = bc.bench_compare(num_envs=64, seconds=0.5, rounds=3, crazyflow_python=fake)

    assert set(r) == {
        "num_envs", "flysquirrel_env_steps_per_s", "crazyflow_env_steps_per_s", "ratio", "rounds", "substeps",
        "pinned_cpu", "crazyflow_version", "notes", "flysquirrel_cpu_env_steps_per_s",
        "crazyflow_cpu_env_steps_per_s", "cpu_ratio",
    }
    # medians: flysquirrel (3e6, 1e6, 2e6) -> 2e6, crazyflow 1e6 -> ratio 2; CPU time (6, 2, 4)e6 / 1.5e6 = 8/3
    assert r["flysquirrel_env_steps_per_s"] == 2e6 and r["crazyflow_env_steps_per_s"] == 1e6
    assert r["ratio"] == pytest.approx(2.0)
    assert r["cpu_ratio"] == pytest.approx(4e6 / 1.5e6)
    assert [row["flysquirrel_env_steps_per_s"] for row in r["rounds"]] == [3e6, 1e6, 2e6]
    assert r["num_envs"] == 64 and r["pinned_cpu"] == 0 and r["crazyflow_version"] == "0.4.0"
    assert r["substeps"] == SimConfig().substeps
    json.dumps(r)  # serializable as it is

    calls = [json.loads(line) for line in log.read_text().splitlines()]
    probe, workers = calls[0], calls[1:]
    assert "-c" in probe["argv"]
    # interleaved A B A B A B, every worker pinned to CPU 0
    kinds = ["flysquirrel" if "flysquirrel.bench.sim_worker" in c["argv"] else "crazyflow" for c in workers]
    assert kinds == ["flysquirrel", "crazyflow"] * 3
    assert all(c["cpus"] == [0] for c in workers)
    fs, cf = workers[0], workers[1]
    # bench_sim N SUBSTEPS compiled SECONDS THREADS DEVICE
    substeps = str(SimConfig().substeps)
    assert fs["argv"] == ["-m", "flysquirrel.bench.sim_worker", "64", substeps, "compiled", "0.5", "1", "cpu"]
    assert cf["argv"] == ["-P", str(Path(bc.__file__).resolve()), "crazyflow", "64", "0.5"]
    assert bc.XLA_SINGLE_THREAD in cf["xla_flags"]


def test_worker_module_imports_nothing_heavy():
    # the crazyflow worker runs in crazyflow's venv (no torch, no flysquirrel) as a script file (`python -P
    # compare.py`): loaded the same way, outside the package, it must import nothing heavy
    code = (f"import sys; sys.path.insert(0, {str(Path(bc.__file__).parent)!r}); import compare; "
            "print(sorted({'torch', 'jax', 'numpy', 'flysquirrel'} & set(sys.modules)))")
    proc = subprocess.run([sys.executable, "-P", "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"
    usage = subprocess.run([sys.executable, "-P", bc.__file__], capture_output=True, text=True)
    assert usage.returncode == 2 and "crazyflow N SECONDS" in usage.stderr


@pytest.mark.slow
def test_real_run_small():
    """One real comparison at toy size; FLYSQUIRREL_CRAZYFLOW_PYTHON names crazyflow's interpreter
    (default: this one). ~1 min: both workers compile on one core."""
    python = os.environ.get("FLYSQUIRREL_CRAZYFLOW_PYTHON")
    try:
        bc.crazyflow_interpreter(python)
    except UserError as exc:
        pytest.skip(str(exc))
    r = bc.bench_compare(num_envs=64, seconds=0.3, rounds=1, crazyflow_python=python)
    assert r["flysquirrel_env_steps_per_s"] > 0 and r["crazyflow_env_steps_per_s"] > 0
    assert r["ratio"] == pytest.approx(r["flysquirrel_env_steps_per_s"] / r["crazyflow_env_steps_per_s"])
    assert r["rounds"][0]["finite"]


FAKE_MULTI_PYTHON = """#!{python}
import json, os, sys
argv = sys.argv[1:]
with open(os.environ["FAKE_LOG"], "a") as f:
    f.write(json.dumps({{"argv": argv, "cpus": sorted(os.sched_getaffinity(0))}}) + "\\n")
if "-c" in argv:
    print("0.4.0")
    sys.exit(0)
multi = argv[-1] == "4"  # K = 4 steps per call: the last argument of both workers
if "flysquirrel.bench.sim_worker" in argv:
    rate = 6e6 if multi else 2e6
else:
    rate = 1.5e6 if multi else 1e6
print(json.dumps({{"env_steps_per_s": rate, "cpu_env_steps_per_s": rate, "warmup_s": 1.0, "finite": True}}))
"""


def test_multistep_rounds_interleave_both_simulators_at_k_steps_per_call(tmp_path, monkeypatch):
    fake = _script(tmp_path / "fake-python", FAKE_MULTI_PYTHON.format(python=sys.executable))
    log = tmp_path / "calls.jsonl"
    log.write_text("")
    monkeypatch.setenv("FAKE_LOG", str(log))
    monkeypatch.setattr(sys, "executable", str(fake))
    r = bc.bench_compare(num_envs=64, seconds=0.5, rounds=2, crazyflow_python=fake, steps_per_call=4)
    # one step per call: 2e6 / 1e6 = 2; four: 6e6 / 1.5e6 = 4; each side's gain from K: 3 and 1.5
    assert r["ratio"] == pytest.approx(2.0)
    m = r["multistep"]
    assert m["steps_per_call"] == 4 and m["ratio"] == pytest.approx(4.0)
    assert m["cpu_ratio"] == pytest.approx(4.0)  # the fake's CPU-time rates are its wall-clock ones
    assert m["flysquirrel_speedup_over_one_step"] == pytest.approx(3.0)
    assert m["crazyflow_speedup_over_one_step"] == pytest.approx(1.5)
    assert len(m["rounds"]) == len(r["rounds"]) == 2
    workers = [json.loads(line) for line in log.read_text().splitlines()][1:]
    kinds = [("fs" if "flysquirrel.bench.sim_worker" in c["argv"] else "cf") + c["argv"][-1] for c in workers]
    substeps = str(SimConfig().substeps)
    # per round: flysquirrel 1, crazyflow 1, flysquirrel K, crazyflow K (the one-step argv has no K)
    assert kinds == ["fscpu", "cf0.5", "fs4", "cf4"] * 2
    assert workers[2]["argv"] == ["-m", "flysquirrel.bench.sim_worker", "64", substeps, "compiled", "0.5", "1",
                                  "cpu", "4"]
    assert workers[3]["argv"][-3:] == ["64", "0.5", "4"]
    assert all(c["cpus"] == [0] for c in workers)
