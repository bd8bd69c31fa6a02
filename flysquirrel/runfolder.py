"""One run-folder helper for every stage: one process per folder (a lock), and refuse / resume / force.

    with run_folder(out, resume=args.resume, force=args.force, holds=RUN_FILES) as mode:
        ...  # mode: "new", "resume" or "replace"; the folder is this process's until the block ends

The lock is a `filelock.FileLock` on `.<name>.lock` beside the folder (not inside it, so that a stage that
replaces the whole folder atomically, `io.atomic_dir`, keeps it), taken without waiting: a second process
on the same `--out` gets a `RunFolderBusy` (exit 2) naming the holder's pid, host and start time, which the
holder wrote into `.<name>.lock.holder`. The lock is the kernel's (flock), so a killed holder releases it.

The decision (`prepare`) is the same for every stage: a folder that holds some of the stage's files (`holds`;
None: anything) is refused unless `--resume` (keep it) or `--force` (delete those files first, or with
clear=False let the stage replace them as it writes); `--resume` with `--force` is refused.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import filelock

from flysquirrel.errors import ConfigError, DataError, UserError
from flysquirrel.io import write_text


class RunFolderBusy(UserError):
    """Another process holds the run folder's lock."""


def lock_path(out: Path) -> Path:
    """The lock file of run folder `out`: `.<name>.lock` beside it."""
    out = Path(out).resolve()  # one lock whichever symlink or relative path names the folder
    return out.parent / f".{out.name or 'root'}.lock"


def _holder(lock: Path, wait_s: float = 2.0) -> str:
    """Who holds `lock`, from the file the holder writes right after taking it (waited for up to wait_s)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            h = json.loads(lock.with_name(lock.name + ".holder").read_text())
            return f"pid {int(h['pid'])} on host {str(h['host'])[:64]} since {str(h['since_utc'])[:20]}"
        except (OSError, ValueError, KeyError, TypeError):
            if time.monotonic() > deadline:
                return "another process"
            time.sleep(0.02)


@contextlib.contextmanager
def hold(out: Path) -> Iterator[Path]:
    """This process's lock on run folder `out` for the block; RunFolderBusy at once when another has it."""
    out = Path(out)
    lock = lock_path(out)
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        flock = filelock.FileLock(lock, timeout=0)
        flock.acquire()
    except filelock.Timeout:
        raise RunFolderBusy(f"run folder {out} is in use by {_holder(lock)}; wait for that run to end or pick "
                            "another --out") from None
    except OSError as err:
        raise UserError(f"--out {out}: cannot write its lock file {lock} ({err.strerror or type(err).__name__}); "
                        "pick a writable --out") from None
    holder = lock.with_name(lock.name + ".holder")
    try:
        write_text(holder, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                       "since_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}) + "\n")
        yield out
    finally:
        with contextlib.suppress(OSError):
            holder.unlink()
        flock.release()  # the lock file stays: removing it would let a waiter lock a file no one else sees


def prepare(out: Path, *, resume: bool = False, force: bool = False, holds: Sequence[str] | None = None,
            clear: bool = True, resumable: bool = True) -> str:
    """Decide what happens to run folder `out` (call it holding the lock): "new" (nothing of a run there),
    "resume" (`resume` and a run there), "replace" (`force` and a run there: its `holds` entries deleted
    unless clear=False). Refuses a file, a run without --resume/--force, and --resume with --force."""
    out = Path(out)
    if resume and force:
        raise ConfigError("--resume and --force exclude each other; keep one")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; pass a folder for the run")
    if holds is None:
        existing = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    else:
        existing = [name for name in holds if (out / name).exists() or (out / name).is_symlink()]
    mode = "new"
    if existing and resume:
        mode = "resume"
    elif existing and not force:
        hint = ", --resume to continue it," if resumable else ""
        raise DataError(f"run folder {out} already exists and is not empty; pass --force to replace it{hint} or "
                        f"pick another --out ({existing[0][:80]} is there)")
    elif existing:
        mode = "replace"
        for name in existing if clear else ():
            p = out / name
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    return mode


@contextlib.contextmanager
def run_folder(out: Path, *, resume: bool = False, force: bool = False, holds: Sequence[str] | None = None,
               clear: bool = True, resumable: bool = True) -> Iterator[str]:
    """`hold` the folder, then `prepare` it; yields the mode ("new", "resume", "replace")."""
    if Path(out).exists() and not Path(out).is_dir():  # before the lock file is written beside it
        raise ConfigError(f"--out {out} is a file; pass a folder for the run")
    with hold(out):
        yield prepare(out, resume=resume, force=force, holds=holds, clear=clear, resumable=resumable)
