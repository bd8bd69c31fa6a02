"""Every bad config value, config file, size, duration, output path and archive: exit 2, one line, nothing
written (driven in-process through `flysquirrel.cli.main`); a few real subprocesses for the exit codes (2 bad
input, 3 a diverged simulation) and the traceback only with FLYSQUIRREL_DEBUG=1.

The table of ranges is complete: every numeric field of every config has a line in config/ranges.py."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
import subprocess
import sys
import time
import typing
from pathlib import Path

import numpy as np
import pytest
import torch

from flysquirrel.cli import main
from flysquirrel.config.ranges import RANGES

ROOT = Path(__file__).resolve().parents[1]
FLY = ["fly", "--no-plot", "--json", "--out", "out"]
NO_CUDA = not torch.cuda.is_available()


def _files(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def refused(argv, tmp_path, capsys, needle: str) -> str:
    """main(argv) in tmp_path: exit 2, one line naming `needle` on stderr, no file added."""
    before = _files(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert needle in err, err
    assert len(err) < 600, err  # messages never format an unbounded value
    assert _files(tmp_path) == before, _files(tmp_path) - before
    return err


FLAG_CASES = [
    # the list: NaN and inf through `x < 0` / `x > 0` checks
    (["--servo.delay-s", "nan"], "servo.delay_s = nan is not a finite number"),
    (["--servo.delay-s", "inf"], "servo.delay_s = inf is not a finite number"),
    (["--aero.area-factor", "nan"], "aero.area_factor = nan"),
    (["--aero.area-factor", "inf"], "aero.area_factor = inf"),
    (["--vehicle.body-drag-cda-m2", "nan"], "vehicle.body_drag_cda_m2 = nan"),
    (["--vehicle.body-drag-cda-m2", "inf"], "vehicle.body_drag_cda_m2 = inf"),
    (["--control.pitch-gains", "nan", "20", "5"], "control.pitch_gains must be three positive numbers"),
    (["--control.roll-gains", "20", "inf", "5"], "control.roll_gains[1] = inf"),
    (["--control.yaw-gains", "8", "8", "1e30"], "control.yaw_gains[2] = 1e+30 is outside"),
    (["--control.integral-limit-rad-s", "nan"], "control.integral_limit_rad_s = nan"),
    (["--control.integral-limit-rad-s", "inf"], "control.integral_limit_rad_s = inf"),
    (["--control.tuned-phase-margin-deg", "nan"], "tuned_phase_margin_deg"),
    (["--wing.r1-m", "nan"], "wing.r1_m"),
    (["--wing.front-rod-m", "inf"], "wing.front_rod_m"),
    (["--wing.front-motor-m", "nan", "0.18"], "wing.front_motor_m[0] = nan"),
    (["--wing.tail-clamp-m", "-0.081", "inf"], "wing.tail_clamp_m[1] = inf"),
    (["--wing.side-clamp-m", "1e9", "0.035"], "wing.side_clamp_m[0] = 1000000000.0 is outside"),
    (["--wing.membrane-z-m", "nan"], "wing.membrane_z_m"),
    (["--wing.ground-link-deg", "inf"], "wing.ground_link_deg"),
    (["--wing.envelope-m", "0.39", "1e30"], "wing.envelope_m[1]"),
    (["--aero.coef-scale-range", "0.5", "inf"], "aero.coef_scale_range[1] = inf"),
    (["--aero.coef-scale-range", "0.5", "nan"], "aero.coef_scale_range"),
    # physically absurd finite values
    (["--aero.air-density-kg-m3", "1e30"], "aero.air_density_kg_m3 = 1e+30 is outside its physical range"),
    (["--vehicle.mass-kg", "1e-30"], "raise mass_kg"),
    (["--vehicle.mass-kg", "1e-30", "--vehicle.wing-mass-kg", "0"],
     "vehicle.mass_kg = 1e-30 is outside its physical range [0.05, 20] kg"),
    (["--servo.rate-limit-deg-s", "1e-300"], "servo.rate_limit_deg_s = 1e-300 is outside"),
    (["--vehicle.gravity-m-s2", "1e30"], "vehicle.gravity_m_s2"),
    (["--vehicle.thrust-max-n", "1e300"], "vehicle.thrust_max_n"),
    (["--vehicle.motor-tau-s", "1e-300"], "vehicle.motor_tau_s"),
    (["--vehicle.rotor-speed-max-rad-s", "inf"], "vehicle.rotor_speed_max_rad_s"),
    (["--vehicle.inertia-kg-m2", "nan", "0.008", "0.013"], "vehicle.inertia_kg_m2[x]"),
    (["--vehicle.inertia-kg-m2", "0.005", "0.008", "1e20"], "vehicle.inertia_kg_m2[2] = 1e+20"),
    (["--vehicle.wing-cog-shift-m", "nan"], "vehicle.wing_cog_shift_m"),
    (["--vehicle.torque-per-thrust-m", "nan"], "vehicle.torque_per_thrust_m"),
    (["--vehicle.rotor-inertia-kg-m2", "inf"], "vehicle.rotor_inertia_kg_m2"),
    (["--vehicle.rotor-radius-m", "1e-30"], "vehicle.rotor_radius_m"),
    (["--vehicle.propulsive-efficiency", "nan"], "vehicle.propulsive_efficiency"),
    (["--vehicle.arm-roll-front-m", "1e6"], "vehicle.arm_roll_front_m"),
    (["--aero.wing-cd0", "inf"], "aero.wing_cd0"),
    (["--sim.control-hz", "1e30"], "sim.control_hz = 1e+30 is outside"),
    (["--sim.control-hz", "nan"], "sim.control_hz"),
    (["--sim.substeps", "1000000000"], "sim.substeps = 1000000000 is outside its physical range [1, 1000]"),
    # devices
    (["--sim.device", "bogus"], "sim.device 'bogus' is not a torch device"),
    pytest.param(["--sim.device", "cuda"], "CUDA is not available here",
                 marks=pytest.mark.skipif(not NO_CUDA, reason="this machine has CUDA")),
    pytest.param(["--sim.device", "cuda:7"], "sim.device 'cuda:7'",
                 marks=pytest.mark.skipif(torch.cuda.device_count() > 7, reason="8 GPUs here")),
    # sizes and durations
    (["--num-envs", "1000000000"], "--num-envs 1000000000 needs at least"),
    (["--num-envs", "20000000", "--plot"], "more than this machine's"),
    (["--duration", "5.0"], "--duration 5.0 s is outside the reference family's valid range 0.7-3.2 s"),
    (["--duration", "100000"], "valid range 0.7-3.2 s"),
    (["--duration", "0.3"], "valid range 0.7-3.2 s"),
    (["--duration", "nan"], "--duration nan"),
    (["--duration", "inf"], "--duration inf"),
]


@pytest.mark.parametrize("extra, needle", FLAG_CASES)
def test_fly_refuses_bad_flight_values(tmp_path, capsys, monkeypatch, extra, needle):
    monkeypatch.chdir(tmp_path)
    refused([*FLY, *extra], tmp_path, capsys, needle)


TRAIN = ["train", "--preset", "smoke", "--mode", "naive", "--no-progress", "--out", "run"]
OTHER_CASES = [
    ([*TRAIN, "--learning-rate", "nan"], "train.learning_rate = nan"),
    ([*TRAIN, "--gamma", "2"], "need 0 < gamma <= 1"),
    ([*TRAIN, "--value-loss-coef", "1e300"], "train.value_loss_coef = 1e+300 is outside"),
    ([*TRAIN, "--clip-param", "inf"], "train.clip_param"),
    ([*TRAIN, "--desired-kl", "nan"], "train.desired_kl"),
    ([*TRAIN, "--device", "bogus"], "'bogus' is not a torch device"),
    pytest.param([*TRAIN, "--device", "cuda"], "CUDA is not available",
                 marks=pytest.mark.skipif(not NO_CUDA, reason="this machine has CUDA")),
    ([*TRAIN, "--duration", "5.0"], "valid range 0.7-3.2 s"),
    ([*TRAIN, "--num-envs", "33554432"], "needs at least"),
    ([*TRAIN, "--vehicle.mass-kg", "nan"], "vehicle.mass_kg must be a positive finite number, got nan"),
    (["pretrain", "--preset", "smoke", "--data", "d.h5", "--out", "base", "--lr", "nan"],
     "pretrain.lr must be > 0, got nan"),
    (["pretrain", "--preset", "smoke", "--data", "d.h5", "--out", "base", "--weight-decay", "inf"],
     "pretrain.weight_decay"),
    (["evaluate", "--wings", "folded", "--episodes", "1000000000"], "--episodes 1000000000 needs at least"),
    (["evaluate", "--wings", "folded", "--duration", "4.0"], "valid range 0.7-3.2 s"),
    (["evaluate", "--wings", "folded", "--aero.air-density-kg-m3", "1e30"], "aero.air_density_kg_m3"),
    (["oracle", "--duration", "0.2"], "valid range 0.7-3.2 s"),
    (["reproduce", "--preset", "smoke", "--device", "bogus", "--out", "run"], "'bogus' is not a torch device"),
    (["demos", "generate", "--out", "demos", "--lowpass-hz", "inf"], "lowpass_hz must be in (0, 120) Hz"),
    (["demos", "generate", "--out", "demos", "--copies", "1", "--durations", "nan"], "--durations nan: each must be"),
]


@pytest.mark.parametrize("argv, needle", OTHER_CASES)
def test_other_stages_refuse_bad_values(tmp_path, capsys, monkeypatch, argv, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.h5").write_bytes(b"")
    refused(argv, tmp_path, capsys, needle)


BOMB = "\n".join(["a: &a [x, x, x, x, x, x, x, x, x]"] + [
    f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, "
    f"*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]" for i in range(8)]
) + "\nvehicle: {mass_kg: *i}\n"
"""The billion laughs: 9^9 = 387 million x's in a few hundred bytes."""


def _deep_json(depth: int) -> str:
    return '{"vehicle": ' + "[" * depth + "]" * depth + "}"


FILE_CASES = [
    ("c.yaml", b"vehicle:\n  mass_kg: 0.6\n  name: \xff\xfe\n", "not UTF-8 text"),
    ("c.yaml", b"# " + b"x" * (2 << 20) + b"\n", "more than a config file's"),
    ("c.json", _deep_json(100_000).encode(), "nested deeper than 16 levels"),
    ("c.yaml", ("vehicle: " + "[" * 40 + "]" * 40 + "\n").encode(), "nested deeper than 16 levels"),
    ("c.yaml", BOMB.encode(), "aliases (*name) are not allowed"),
    ("c.json", b'{"vehicle": {"mass_kg": NaN}}', "vehicle.mass_kg must be a positive finite number, got nan"),
    ("c.json", b'{"vehicle": {"wing_cog_shift_m": NaN}}', "vehicle.wing_cog_shift_m = nan"),
    ("c.json", b'{"aero": {"air_density_kg_m3": 1e400}}', "aero.air_density_kg_m3 must be a positive finite"),
    ("c.json", b'{"aero": {"area_factor": 1e400}}', "aero.area_factor = inf is not a finite number"),
    ("c.json", b'{"sim": {"substeps": 1000000000}}', "sim.substeps = 1000000000 is outside"),
    ("c.json", b'{"sim": {"substeps": 1e9}}', "sim.substeps = 1000000000.0 has the wrong type"),
    ("c.json", b'{"sim": {"substeps": ' + b"9" * 5000 + b"}}", "not valid JSON"),
    ("c.yaml", b"sim:\n  substeps: " + b"9" * 5000 + b"\n", "not valid YAML"),
    ("c.yaml", b"sim:\n  substeps: " + b"9" * 200 + b"\n", "sim.substeps = an integer of 665 bits is outside"),
    ("c.yaml", b"servo:\n  rate_limit_deg_s: .inf\n", "servo.rate_limit_deg_s must be a positive finite number"),
    ("c.yaml", b"control:\n  integral_limit_rad_s: .inf\n", "control.integral_limit_rad_s = inf"),
    ("c.yaml", b"servo:\n  delay_s: .nan\n", "servo.delay_s = nan"),
    ("c.yaml", b"sim:\n  device: bogus\n", "sim.device 'bogus' is not a torch device"),
    ("c.yaml", b"- 1\n- 2\n", "not a mapping of fields"),
    ("c.yaml", ("vehicle:\n  mass_kg: [" + ", ".join(["1"] * 100_000) + "]\n").encode(), "has the wrong type"),
    ("c.yaml", ("vehicle:\n  " + "k" * 100_000 + ": 1\n").encode(), "not valid YAML"),  # a key > 1024 chars
    ("c.yaml", ("vehicle:\n  " + "k" * 1000 + ": 1\n").encode(), "unknown config key vehicle.kkk"),
    ("c.yaml", b"vehicle:\n  1: 2\n", "unknown config key"),
    ("c.yaml", b"vehicle: [1, 2]\n", "vehicle must be a mapping of its fields"),
]


@pytest.mark.parametrize("name, content, needle", FILE_CASES)
def test_bad_config_files(tmp_path, capsys, monkeypatch, name, content, needle):
    monkeypatch.chdir(tmp_path)
    (tmp_path / name).write_bytes(content)
    t0 = time.perf_counter()
    refused([*FLY, "--config", name], tmp_path, capsys, needle)
    assert time.perf_counter() - t0 < 60.0  # a hang guard, not a speed test: the alias bomb never finished before


def test_a_folder_as_config_file(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "conf").mkdir()
    refused([*FLY, "--config", "conf"], tmp_path, capsys, "no such file")


READ_ONLY = "/sys/flysquirrel-out" if os.geteuid() == 0 else None
"""Root writes into a chmod 555 folder: /sys refuses everyone."""


def test_output_paths(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("mine")
    refused(["fly", "--no-plot", "--out", "file"], tmp_path, capsys, "--out file is a file")
    refused(["fly", "--no-plot", "--out", "file/sub"], tmp_path, capsys, "is a file, not a folder")
    if READ_ONLY is None:
        (tmp_path / "ro").mkdir()
        (tmp_path / "ro").chmod(0o555)
        target = "ro/out"
    else:
        target = READ_ONLY
    assert main(["fly", "--no-plot", "--out", target]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and ("not writable" in err or "not permitted" in err), err
    assert (tmp_path / "file").read_text() == "mine"


def _bad_onnx(path: Path, *, out_cols: int = 2, in_cols: int = 36) -> Path:
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    from flysquirrel.learn.export import ONNX_KIND

    weight = numpy_helper.from_array(np.zeros((in_cols, out_cols), np.float32), "w")
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "w"], ["action"])], "bad",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", in_cols])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", out_cols])], [weight])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)])
    model.ir_version = 8
    helper.set_model_props(model, {"kind": ONNX_KIND, "mode": "residual", "duration_s": "2.3"})
    onnx.save(model, str(path))
    return path


def test_archives_and_exports(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    log = tmp_path / "T2.30-residual.npz"
    with open(log, "wb") as f:
        np.savez_compressed(f, time_s=np.zeros(100), pos_w=np.zeros((1, 100, 3)))
    log.write_bytes(log.read_bytes()[: log.stat().st_size // 2])  # truncated: BadZipFile before
    refused(["replay", "--rerun", str(log), "--out", "r.rrd"], tmp_path, capsys, "not a flight log (BadZipFile)")
    np.save(tmp_path / "s.npy", np.zeros(600))
    (tmp_path / "t.npy").write_bytes((tmp_path / "s.npy").read_bytes()[:100])
    refused([*FLY, "--wings", "schedule:t.npy"], tmp_path, capsys, "schedule t.npy: cannot parse")
    (tmp_path / "p.npz").write_bytes(log.read_bytes())
    refused(["calibrate", "--show", "p.npz"], tmp_path, capsys, "p.npz")
    refused([*FLY, "--wings", f"policy:{_bad_onnx(tmp_path / 'wide.onnx')}"], tmp_path, capsys,
            "output 'action' has shape ['batch', 2], the contract is (batch,)")
    refused([*FLY, "--wings", f"policy:{_bad_onnx(tmp_path / 'narrow.onnx', out_cols=1, in_cols=35)}"], tmp_path,
            capsys, "input 'obs' has shape ['batch', 35], the contract is (batch, 36)")
    (tmp_path / "half.onnx").write_bytes((tmp_path / "wide.onnx").read_bytes()[:50])
    refused([*FLY, "--wings", "policy:half.onnx"], tmp_path, capsys, "unreadable as ONNX")
    (tmp_path / "stages").mkdir()
    (tmp_path / "stages" / "stages.json").write_bytes(b"\xff not json")
    from flysquirrel.errors import DataError
    from flysquirrel.pipeline.plan import StageBook

    with pytest.raises(DataError, match="not a stage record"):
        StageBook.open(tmp_path / "stages")


def _numeric(hint) -> bool:
    if hint in (int, float):
        return True
    return any(_numeric(a) for a in typing.get_args(hint) if a is not Ellipsis)


def test_every_numeric_config_field_has_a_range():
    missing = []
    for module in ("flight", "task", "learn", "demos", "presets"):
        mod = importlib.import_module(f"flysquirrel.config.{module}")
        for name, cls in inspect.getmembers(mod, dataclasses.is_dataclass):
            if cls.__module__ != mod.__name__:
                continue
            hints = typing.get_type_hints(cls)
            missing += [f"{name}.{f.name}" for f in dataclasses.fields(cls)
                        if _numeric(hints[f.name]) and not dataclasses.is_dataclass(hints[f.name])
                        and f"{name}.{f.name}" not in RANGES]
    assert not missing, f"add a line to config/ranges.py RANGES for: {missing}"
    assert all(lo <= hi for lo, hi, _ in RANGES.values())


def test_defaults_and_presets_are_inside_their_ranges():
    from flysquirrel.config import PRESETS, EnvConfig, FlightConfig, ManeuverConfig

    FlightConfig(), EnvConfig(maneuvers=ManeuverConfig())
    assert set(PRESETS) == {"smoke", "default", "paper"}


def _cli(*argv, env=None):
    return subprocess.run([sys.executable, "-m", "flysquirrel.cli", *argv], capture_output=True, text=True,
                          cwd=ROOT, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1",
                                                      **(env or {})})


DIVERGES = ["fly", "--no-plot", "--json", "--out", "{out}", "--vehicle.inertia-kg-m2", "1e-6", "1e-6", "1e-6",
            "--control.pitch-gains", "1e3", "1e3", "1e3"]


def test_exit_codes_in_real_processes(tmp_path):
    bad = _cli("fly", "--no-plot", "--out", str(tmp_path / "a"), "--vehicle.mass-kg", "nan")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "vehicle.mass_kg" in bad.stderr
    argv = [a.format(out=tmp_path / "b") for a in DIVERGES]
    sim = _cli(*argv)
    assert sim.returncode == 3, sim.stderr
    err = sim.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert "vehicle.quat_wb is not finite in env 0" in err and "at control step" in err
    assert "vehicle.inertia_kg_m2" in err and "control.*_gains" in err
    debug = _cli(*argv, env={"FLYSQUIRREL_DEBUG": "1"})
    assert debug.returncode == 1 and "Traceback" in debug.stderr and "SimulationError" in debug.stderr
    flag = _cli("--debug", "fly", "--no-plot", "--out", str(tmp_path / "a"), "--vehicle.mass-kg", "nan")
    assert flag.returncode == 1 and "Traceback" in flag.stderr and "ConfigError: vehicle.mass_kg" in flag.stderr
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_nonfinite_state_names_the_quantity_env_and_step():
    from flysquirrel.config import EnvConfig
    from flysquirrel.env import FlySquirrelVecEnv
    from flysquirrel.errors import SimulationError

    env = FlySquirrelVecEnv(EnvConfig(num_envs=3, randomize_coefs=False))
    env.reset()
    env.step(torch.zeros(3))
    env.fs.vehicle.thrust_n[2, 1] = float("nan")
    expected = r"vehicle\.\w+ is not finite in env 2 at control step 2 \(non-finite env ids \[2\]\)"
    with pytest.raises(SimulationError, match=expected):
        env.step(torch.zeros(3))


@pytest.mark.parametrize("content", [b"\xff\xfe not utf-8", b"[1, 2]", b"{not json"])
def test_reproduce_refuses_a_run_folder_with_a_broken_record(tmp_path, capsys, monkeypatch, content):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.json").write_bytes(content)
    (tmp_path / "run" / ".keep").write_text("")
    before = _files(tmp_path)
    assert main(["reproduce", "--preset", "smoke", "--out", "run"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "run/config.json: not a run's JSON config" in err, err
    assert _files(tmp_path) - before <= {".run.lock"}  # the lock file beside the folder, nothing in it
