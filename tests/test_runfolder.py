"""One process per run folder (a filelock beside it) and the one refuse / resume / force decision."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from flysquirrel.cli import main
from flysquirrel.errors import ConfigError, DataError, UserError
from flysquirrel.runfolder import RunFolderBusy, hold, lock_path, prepare, run_folder

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}


def test_prepare_new_resume_replace_and_refuse(tmp_path):
    out = tmp_path / "run"
    assert prepare(out, holds=("a.txt", "tb")) == "new" and out.is_dir()
    (out / "a.txt").write_text("old")
    (out / "tb").mkdir()
    (out / "mine.txt").write_text("not the stage's")
    with pytest.raises(DataError, match=r"already exists and is not empty; pass --force to replace it, --resume"):
        prepare(out, holds=("a.txt", "tb"))
    with pytest.raises(UserError, match=r"is not empty; pass --force to replace it or pick another --out"):
        prepare(out, holds=("a.txt",), resumable=False)
    assert prepare(out, resume=True, holds=("a.txt", "tb")) == "resume" and (out / "a.txt").read_text() == "old"
    assert prepare(out, force=True, holds=("a.txt", "tb"), clear=False) == "replace" and (out / "a.txt").exists()
    assert prepare(out, force=True, holds=("a.txt", "tb")) == "replace"
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]  # only the stage's own files went
    with pytest.raises(ConfigError, match="exclude each other"):
        prepare(out, resume=True, force=True)
    with pytest.raises(UserError, match=r"\(mine.txt is there\)"):
        prepare(out)  # holds=None: anything in the folder counts


def test_a_file_is_refused_before_any_lock_file_is_written(tmp_path):
    file = tmp_path / "notes.txt"
    file.write_text("mine")
    with pytest.raises(ConfigError, match="is a file"):
        with run_folder(file):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_a_second_holder_is_refused_with_the_first_ones_pid(tmp_path):
    out = tmp_path / "run"
    with hold(out):
        holder = lock_path(out).with_name(lock_path(out).name + ".holder")
        assert f'"pid": {os.getpid()}' in holder.read_text()
        with pytest.raises(RunFolderBusy, match=rf"run folder {out} is in use by pid {os.getpid()} on host "):
            with hold(out):
                pass
    assert not holder.exists()
    with hold(out):  # released: the next one gets it
        pass
    assert not out.exists()  # the lock lives beside the folder, never in it


@pytest.mark.parametrize("argv", [
    ["reproduce", "--preset", "smoke"],
    ["train", "--preset", "smoke", "--mode", "naive", "--no-progress"],
    ["calibrate", "--quick"],
])
def test_every_stage_refuses_a_folder_held_by_another_process(tmp_path, capsys, argv):
    out = tmp_path / "run"
    with hold(out):
        assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"in use by pid {os.getpid()}" in err
    assert not out.exists() or not any(out.iterdir())  # nothing written


def test_pretrain_and_demos_generate_hold_their_folder(tmp_path, capsys):
    out = tmp_path / "run"
    with hold(out):
        assert main(["demos", "generate", "--out", str(out), "--copies", "1", "--durations", "1.0"]) == 2
        assert f"in use by pid {os.getpid()}" in capsys.readouterr().err
        data = tmp_path / "demos.h5"
        data.write_bytes(b"")
        assert main(["pretrain", "--preset", "smoke", "--data", str(data), "--out", str(out)]) == 2
        assert f"in use by pid {os.getpid()}" in capsys.readouterr().err


RACER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from flysquirrel.runfolder import RunFolderBusy, run_folder
    out, go = Path(sys.argv[1]), Path(sys.argv[2])
    while not go.exists():
        time.sleep(0.005)
    try:
        with run_folder(out, holds=("owner.txt",)):
            (out / "owner.txt").write_text(str(os.getpid()))
            time.sleep(1.0)  # both would be inside now if the lock did not hold
            assert (out / "owner.txt").read_text() == str(os.getpid())
            print("RAN")
    except RunFolderBusy as err:
        print("BUSY", err)
        sys.exit(2)
""")


def test_two_processes_started_at_once_never_both_run(tmp_path):
    out, go = tmp_path / "run", tmp_path / "go"
    procs = [subprocess.Popen([sys.executable, "-c", RACER, str(out), str(go)], env=ENV, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE) for _ in range(2)]
    time.sleep(3.0)  # both imported and waiting
    go.write_text("")
    results = [(p.wait(timeout=120), p.stdout.read(), p.stderr.read()) for p in procs]
    codes = sorted(r[0] for r in results)
    assert codes == [0, 2], results
    busy = next(r[1] for r in results if r[0] == 2)
    assert "in use by pid" in busy and "on host" in busy


def test_two_trainings_started_at_once_on_one_out(tmp_path):
    """The real CLI: exactly one runs; the other exits 2 with one line (the lock, or the finished run)."""
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "flysquirrel.cli", "train", "--preset", "smoke", "--mode", "naive", "--out", str(out),
           "--no-progress", "--iterations", "2", "--eval-every", "0"]
    procs = [subprocess.Popen(cmd, env=ENV, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in procs]
    assert sorted(r[0] for r in results) == [0, 2], results
    err = next(r[1] for r in results if r[0] == 2).strip()
    assert len(err.splitlines()) == 1 and ("in use by pid" in err or "already exists" in err), err
