"""No file runs code: a pickle whose __reduce__ would create a marker file, planted in every loading path.

Each planted file is first shown to be live (loading it with pickle / weights_only=False does create the
marker), so a test passes only because the loader refuses it, with one line and exit code 2."""

from __future__ import annotations

import dataclasses
import io
import json
import pickle

import numpy as np
import pytest
import torch

from flysquirrel.cli import main
from flysquirrel.config import PRESETS
from flysquirrel.errors import DataError
from flysquirrel.learn.train import CHECKPOINT_KIND, checkpoint_resumable


class Payload:
    """Unpickling calls open(marker, "w"): the marker file appears if the payload runs."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


@pytest.fixture
def marker(tmp_path):
    return tmp_path / "PAYLOAD_RAN"


def plant_torch(path, marker, **content) -> None:
    """A torch file of the right kind whose dict holds the payload; checked live, then the marker removed."""
    buffer = io.BytesIO()
    torch.save({**content, "extra": Payload(marker)}, buffer)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(buffer.getvalue())
    torch.load(path, weights_only=False)  # the payload is live
    assert marker.exists()
    marker.unlink()


def plant_npz(path, marker) -> None:
    """An .npz with an object array holding the payload (np.load(allow_pickle=True) would run it)."""
    arr = np.empty(1, dtype=object)
    arr[0] = Payload(marker)
    with open(path, "wb") as f:
        np.savez(f, time_s=np.zeros(3), pos_w=arr)
    with np.load(path, allow_pickle=True) as z:
        z["pos_w"]
    assert marker.exists()
    marker.unlink()


def one_line_exit_2(argv, capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: "), err
    return err


def smoke_train_config():
    return dataclasses.replace(PRESETS["smoke"].train, mode="naive")


def test_train_resume(tmp_path, marker, capsys):
    out = tmp_path / "run"
    plant_torch(out / "checkpoint.pt", marker, kind=CHECKPOINT_KIND,
                config=dataclasses.asdict(smoke_train_config()))
    err = one_line_exit_2(["train", "--preset", "smoke", "--mode", "naive", "--out", str(out), "--resume",
                           "--no-progress"], capsys)
    assert "checkpoint.pt" in err and not marker.exists()


def test_reproduce_resume_of_a_training_stage(tmp_path, marker):
    """`reproduce` asks every unfinished training stage whether its checkpoint resumes (pipeline/steps.py)."""
    path = tmp_path / "train" / "naive-T2.30-s0" / "checkpoint.pt"
    plant_torch(path, marker, kind=CHECKPOINT_KIND, config=dataclasses.asdict(smoke_train_config()))
    with pytest.raises(DataError, match="checkpoint"):
        checkpoint_resumable(path, smoke_train_config())
    assert not marker.exists()


def test_checkpoint_of_the_right_kind_without_config(tmp_path, capsys):
    out = tmp_path / "run"
    out.mkdir()
    torch.save({"kind": CHECKPOINT_KIND}, out / "checkpoint.pt")
    err = one_line_exit_2(["train", "--preset", "smoke", "--mode", "naive", "--out", str(out), "--resume",
                           "--no-progress"], capsys)
    assert "without its config" in err
    with pytest.raises(DataError, match="without its config"):
        from flysquirrel.learn.train import read_checkpoint

        read_checkpoint(out / "checkpoint.pt")
    assert not checkpoint_resumable(out / "checkpoint.pt", smoke_train_config())


@pytest.mark.parametrize("kind", ["flysquirrel.wingpolicy/1", "flysquirrel.vae/1"])
def test_policy_flown_by_fly_and_evaluate(tmp_path, marker, capsys, kind):
    policy = tmp_path / "policy.pt"
    plant_torch(policy, marker, kind=kind)
    one_line_exit_2(["fly", "--wings", f"policy:{policy}", "--no-plot", "--out", str(tmp_path / "fly")], capsys)
    one_line_exit_2(["evaluate", "--wings", f"policy:{policy}", "--episodes", "1"], capsys)
    assert not marker.exists() and not (tmp_path / "fly").exists()


def test_base_policy_of_train(tmp_path, marker, capsys):
    base = tmp_path / "model.pt"
    plant_torch(base, marker, kind="flysquirrel.vae/1")
    one_line_exit_2(["train", "--preset", "smoke", "--mode", "residual", "--base", str(base), "--out",
                     str(tmp_path / "run"), "--no-progress"], capsys)
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_export(tmp_path, marker, capsys):
    policy = tmp_path / "policy.pt"
    plant_torch(policy, marker, kind="flysquirrel.wingpolicy/1")
    one_line_exit_2(["export", "--policy", str(policy), "--onnx", str(tmp_path / "p.onnx")], capsys)
    assert not marker.exists() and not (tmp_path / "p.onnx").exists()


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """A tiny demo file (2 flights of 1.0 s x 1 copy), generated under its run folder's lock."""
    out = tmp_path_factory.mktemp("demos") / "demos"
    assert main(["demos", "generate", "--out", str(out), "--copies", "1", "--durations", "1.0",
                 "--flights-per-duration", "2", "--crop-after-b", "1.2"]) == 0
    return out / "demos.h5"


def test_demos_show_policy(tmp_path, marker, capsys, demos):
    model = tmp_path / "model.pt"
    plant_torch(model, marker, kind="flysquirrel.vae/1")
    one_line_exit_2(["demos", "show", "--data", str(demos), "--policy", str(model), "--out",
                     str(tmp_path / "show.png")], capsys)
    assert not marker.exists() and not (tmp_path / "show.png").exists()


def test_pretrain_resume(tmp_path, marker, capsys, demos):
    from flysquirrel.io import file_sha256
    from flysquirrel.learn.pretrain import can_resume

    cfg = PRESETS["smoke"].pretrain
    out = tmp_path / "base"
    plant_torch(out / "checkpoint.pt", marker, kind="flysquirrel.pretrain-state/1")
    record = {"pretrain": dataclasses.asdict(cfg), "data": str(demos), "data_sha256": file_sha256(demos)}
    (out / "config.json").write_text(json.dumps(record))
    with pytest.raises(DataError, match="checkpoint"):  # reproduce's pretrain stage asks this
        can_resume(out, cfg, demos)
    err = one_line_exit_2(["pretrain", "--preset", "smoke", "--data", str(demos), "--out", str(out), "--resume",
                           "--no-progress"], capsys)
    assert "checkpoint.pt" in err and not marker.exists()


def test_replay_and_animate_flight_logs(tmp_path, marker, capsys):
    log = tmp_path / "T2.30-residual.npz"
    plant_npz(log, marker)
    err = one_line_exit_2(["replay", "--rerun", str(log), "--out", str(tmp_path / "r.rrd")], capsys)
    assert "not a flight log" in err and not marker.exists() and not (tmp_path / "r.rrd").exists()


def test_schedule_and_posterior(tmp_path, marker, capsys):
    arr = np.empty(3, dtype=object)
    arr[:] = [Payload(marker)] * 3
    schedule = tmp_path / "schedule.npy"
    np.save(schedule, arr, allow_pickle=True)
    one_line_exit_2(["fly", "--wings", f"schedule:{schedule}", "--no-plot", "--out", str(tmp_path / "f")], capsys)
    posterior = tmp_path / "posterior.npz"
    plant_npz(posterior, marker)
    one_line_exit_2(["calibrate", "--show", str(posterior)], capsys)
    assert not marker.exists()


def test_a_raw_pickle_as_checkpoint(tmp_path, marker, capsys):
    """Not a torch zip at all: torch.load's legacy path is refused the same way."""
    out = tmp_path / "run"
    out.mkdir()
    (out / "checkpoint.pt").write_bytes(pickle.dumps({"kind": CHECKPOINT_KIND, "x": Payload(marker)}))
    one_line_exit_2(["train", "--preset", "smoke", "--mode", "naive", "--out", str(out), "--resume",
                     "--no-progress"], capsys)
    assert not marker.exists()


@pytest.mark.parametrize("task", ["paper", "generalist"])
def test_training_checkpoints_load_with_weights_only(tmp_path, task):
    """What `train` writes reads back with weights_only=True and the allow-list (which names every class in
    it: a new state dataclass of the env goes into learn/train.py CHECKPOINT_TYPES), and resumes."""
    out = tmp_path / "run"
    argv = ["train", "--preset", "smoke", "--task", task, "--mode", "naive", "--out", str(out), "--no-progress",
            "--iterations", "2", "--save-interval", "1", "--eval-every", "0"]
    assert main(argv) == 0
    from flysquirrel.learn.train import CHECKPOINT_TYPES, read_checkpoint

    allowed = {f"{t.__module__}.{t.__qualname__}" for t in CHECKPOINT_TYPES}
    assert set(torch.serialization.get_unsafe_globals_in_checkpoint(out / "checkpoint.pt")) <= allowed
    assert read_checkpoint(out / "checkpoint.pt")["iteration"] == 2
    assert main([*argv[:-6], "--iterations", "3", "--save-interval", "1", "--eval-every", "0", "--resume"]) == 2
    assert main([*argv, "--resume"]) == 0
