"""The README's Python API blocks and examples/*.py run as written (examples at toy sizes, by their own flags)."""

from __future__ import annotations

import re
import runpy
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _example(name: str):
    """The example's `main` (the module run under another name, so its `if __name__ == "__main__"` stays off)."""
    return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name=f"example_{name}")["main"]


def readme_python_blocks() -> list[str]:
    """The ```python blocks of the README's "Python API" section, in order."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", section, flags=re.S)


def test_readme_python_api_runs_as_written(tmp_path, monkeypatch, capsys):
    blocks = readme_python_blocks()
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)  # the example writes runs/api here
    first: dict = {}
    exec(compile(blocks[0], "README.md: Python API, block 1", "exec"), first)
    dv = first["metrics"].decreased_velocity
    assert dv.shape == (64,) and np.isfinite(dv).all()
    closed = first["result"]["closed_loop"]
    assert set(closed) == {"nominal", "naive", "mine"}
    # the wings opened during the deceleration add drag: more speed lost than with the wings folded
    assert closed["mine"]["decreased_velocity"]["mean"] > closed["nominal"]["decreased_velocity"]["mean"]
    assert (tmp_path / "runs" / "api" / "policy.pt").is_file()
    second: dict = {}
    exec(compile(blocks[1], "README.md: Python API, block 2", "exec"), second)
    assert second["frame"].shape == (288, 480, 3) and second["frame"].dtype == np.uint8
    assert second["envs"].num_envs == 1024
    assert "v_B - v_E" in capsys.readouterr().out


def test_custom_controller(capsys):
    result = _example("custom_controller")(["--duration", "2.0", "--episodes", "4"])
    closed = result["closed_loop"]
    assert set(closed) == {"nominal", "pitch_ref > 10 deg", "after-b", "open"}
    # the folded drone replayed open loop is the same flight (its schedule is all zeros)
    assert result["open_loop"]["nominal"]["decreased_velocity"] == closed["nominal"]["decreased_velocity"]
    assert closed["after-b"]["decreased_velocity"]["mean"] > closed["nominal"]["decreased_velocity"]["mean"]
    assert "closed loop" in capsys.readouterr().out


def test_custom_wing(capsys):
    out = _example("custom_wing")(["--episodes", "2", "--duration", "2.0"])
    default, longer = out["default"], out["longer front finger"]
    # the default membrane (tests/sim/test_wing.py pins it): 173 cm^2 folded, 661 cm^2 open, 27.5 mm rearward
    assert default["area_folded_cm2"] == pytest.approx(173, abs=1)
    assert default["area_open_cm2"] == pytest.approx(661, abs=1)
    assert default["centroid_shift_mm"] == pytest.approx(27.5, abs=0.2)
    assert longer["area_open_cm2"] > default["area_open_cm2"] + 20  # corner {5} moved 21 mm outboard
    assert "rejected: wing point {6} leaves" in capsys.readouterr().out


def test_load_demos(capsys):
    out = _example("load_demos")([])
    # 9 flights (3 pilots x 3 durations) with one noisy copy each; one flight per duration held out
    assert len(out["flights"]) == 9 and len(out["val_flights"]) == 3
    assert out["windows"] == sum(f["windows"] for f in out["flights"].values())
    for flight in out["flights"].values():
        assert flight["open_share_while_braking"] > 0.9  # the pilots hold the wings open while braking
    assert "a training batch: windows (128, 3, 12)" in capsys.readouterr().out


def test_train_new_duration(tmp_path, capsys):
    out = _example("train_new_duration")(["--out", str(tmp_path), "--duration", "1.5", "--iterations", "2",
                                          "--episodes", "4"])
    assert out["train"]["duration_s"] == 1.5 and out["train"]["c_aux"] == 0.75
    assert set(out["evaluation"]["closed_loop"]) == {"nominal", "residual", "base"}
    assert (tmp_path / "residual" / "policy.pt").is_file() and (tmp_path / "base" / "model.pt").is_file()
    assert "T = 1.5 s" in capsys.readouterr().out


def test_sb3_ppo(capsys):
    pytest.importorskip("stable_baselines3")
    # 4 drones x 512 steps: every drone finishes its 480-step episode (T = 1.5 s and the 0.5 s rest at 240 Hz)
    out = _example("sb3_ppo")(["--num-envs", "4", "--timesteps", "2048", "--n-steps", "64", "--duration", "1.5",
                               "--episodes", "2", "--oracle-episodes", "1"])
    assert out["timesteps"] == 2048
    evaluation = out["evaluation"]
    assert set(evaluation["closed_loop"]) == {"nominal", "sb3-ppo"} and set(evaluation["open_loop"]) == {"oracle"}
    # the oracle's schedule is the best of its family on its draws: better than never opening (the folded drone)
    assert evaluation["open_loop"]["oracle"]["episode_return"]["mean"] > \
        evaluation["closed_loop"]["nominal"]["episode_return"]["mean"]
    text = capsys.readouterr().out
    assert "v_B - v_E" in text and "over the last 4 episodes" in text and "oracle" in text


def test_custom_reward(capsys):
    out = _example("custom_reward")(["--duration", "2.0", "--episodes", "2", "--action-rate", "2.0"])
    paper, calm, sparse = "paper", "calm (action_rate 2)", "paper, sparse"
    # one switch 0 -> 1 at B costs the action-rate weight once: 0.275 (paper), 2.0 (calm)
    assert out[(paper, "open after B")]["action_rate"] == pytest.approx(-0.275, abs=1e-6)
    assert out[(calm, "open after B")]["action_rate"] == pytest.approx(-2.0, abs=1e-6)
    # flapping: the same switches under both weights, so the penalties scale by 2.0 / 0.275
    flaps = out[(paper, "flapping after B")]["action_rate"]
    assert flaps < -1.0 and out[(calm, "flapping after B")]["action_rate"] == pytest.approx(flaps * 2.0 / 0.275)
    for behaviour in ("folded", "open after B", "flapping after B"):
        # the weights change only their own term; sparse pays the same sums as dense (to float32 rounding)
        assert out[(calm, behaviour)]["speed_decrease"] == out[(paper, behaviour)]["speed_decrease"]
        assert out[(sparse, behaviour)]["return"] == pytest.approx(out[(paper, behaviour)]["return"], abs=1e-3)
    assert "episode return R" in capsys.readouterr().out


def test_config_yaml_is_a_flight_config():
    from flysquirrel.config import FlightConfig
    from flysquirrel.config.files import flight_config_from_file

    flight = flight_config_from_file(EXAMPLES / "config.yaml")
    assert flight.servo.rate_limit_deg_s == 420.0 and flight.vehicle.mass_kg == 0.66
    assert flight.sim.integrator == "rk4" and flight.sim.substeps == 4
    assert flight.wing == FlightConfig().wing and flight.aero == FlightConfig().aero  # the rest: defaults


def test_readme_clients_block_runs_as_written(capsys):
    pytest.importorskip("stable_baselines3")
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## With gymnasium, stable-baselines3 and Minari\n", 1)[1].split("\n## ", 1)[0]
    (block,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    scope: dict = {}
    exec(compile(block, "README.md: With gymnasium, stable-baselines3 and Minari", "exec"), scope)
    assert scope["model"].num_timesteps == 8192 and scope["venv"].num_envs == 256
    assert scope["info"]["flysquirrel"]["decreased_velocity"] > 0.0  # the folded drone slows down
    assert scope["info"]["episode"]["l"] == scope["env"].unwrapped.vec.model.num_steps[0].item()
