"""Small file helpers: atomic writes, a full disk named as such, refusing to overwrite.

Every file the package writes goes through `atomic_path` (a temp file in the same folder, renamed onto
the target only when complete), so a reader never sees half a file and a failed write leaves nothing.
Writers whose library might fail badly on a full disk (torch's zip writer, the HDF5 library) serialize to
memory first and then write the bytes in one plain write (`write_bytes`): a full disk is then an ordinary
ENOSPC, which `atomic_path` turns into a one-line `DiskFullError` after removing the temp file.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from flysquirrel.errors import UserError


def code_version() -> dict:
    """The commit of the package's git checkout, and whether tracked files differ from it (None outside git):
    the provenance every run folder records."""
    import subprocess

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                                timeout=10).stdout.strip() or None
        dirty = bool(subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                                    capture_output=True, text=True, timeout=10).stdout.strip()) if commit else None
    except (OSError, subprocess.TimeoutExpired):
        commit, dirty = None, None
    return {"commit": commit, "dirty": dirty}

_DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class DiskFullError(UserError):
    """A write failed for lack of space (or quota, or the file-size limit); nothing partial is left."""


def is_disk_full(err: BaseException) -> bool:
    """An OSError (or a library error wrapping one) that means the disk is full."""
    return (isinstance(err, OSError) and err.errno in _DISK_FULL) or "No space left on device" in str(err)


def disk_full_error(path: Path) -> DiskFullError:
    try:
        free = f"{shutil.disk_usage(Path(path).parent).free / 2**20:.1f} MiB free"
    except OSError:
        free = "free space unknown"
    return DiskFullError(f"{path}: no space left on device ({free}); free some space and rerun, nothing "
                         "partial was kept")


def umask_mode(mode: int = 0o666) -> int:
    """`mode` with the process's umask applied (what open() would give a new file)."""
    umask = os.umask(0)
    os.umask(umask)
    return mode & ~umask


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temp path in the same folder; on success rename it onto `path` (atomic on POSIX).

    On any error the temp file is removed; a full disk becomes a DiskFullError naming `path`."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        if is_disk_full(err):
            raise disk_full_error(path) from None
        raise
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, umask_mode())  # mkstemp makes 0600; give the file the usual mode
        os.replace(tmp, path)
    except Exception as err:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)  # first, so that the message reports the free space without it
        if is_disk_full(err):
            raise disk_full_error(path) from None
        raise
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def replace_dir(tmp: Path, out: Path) -> None:
    """Move the finished folder `tmp` to `out`, replacing what is there (the caller decided it may): the old
    folder is moved aside, the new one put in, then the old one deleted, so `out` never holds a mix."""
    if out.is_dir() and not out.is_symlink() and not any(out.iterdir()):
        out.rmdir()
    if not (out.exists() or out.is_symlink()):
        os.replace(tmp, out)
        return
    old = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.old-"))
    os.replace(out, old / out.name)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old / out.name, out)  # put the previous folder back
        old.rmdir()
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(out: Path) -> Iterator[Path]:
    """Yield a hidden temp folder next to `out`; on success it becomes `out` (the caller checked consent to
    replace an existing one: `refuse_existing`). An old `out` is moved aside first and deleted last, so `out`
    never holds a mix of old and new files; on any error the temp folder is removed and `out` is untouched."""
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.tmp-"))
    except OSError as err:
        if is_disk_full(err):
            raise disk_full_error(out) from None
        raise
    try:
        yield tmp
        for p in (tmp, *tmp.rglob("*")):  # mkdtemp makes 0700: the usual modes
            os.chmod(p, umask_mode(0o777 if p.is_dir() else 0o666))
        replace_dir(tmp, out)
    except Exception as err:
        shutil.rmtree(tmp, ignore_errors=True)
        if is_disk_full(err):
            raise disk_full_error(out) from None
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_bytes(path: Path, data: bytes) -> Path:
    """`data` into `path`, atomically, in one plain write."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: Path, text: str) -> Path:
    """UTF-8 text into `path`, atomically."""
    return write_bytes(path, text.encode("utf-8"))


def save_npz(path: Path, **arrays) -> Path:
    """Compressed .npz of numpy arrays, atomically."""
    with atomic_path(Path(path)) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
    return Path(path)


def file_sha256(path: Path) -> str:
    """Hex sha256 of a file's bytes, read in 4 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def strict(data: object) -> object:
    """`data` with every non-finite float (NaN, inf: e.g. a metric of no finished episode) as None, numpy
    scalars and arrays as Python numbers and lists: strict JSON."""
    if isinstance(data, dict):
        return {k: strict(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [strict(v) for v in data]
    if isinstance(data, np.ndarray):
        return strict(data.tolist())
    if isinstance(data, float | np.floating):
        return float(data) if np.isfinite(data) else None
    if isinstance(data, np.integer):
        return int(data)
    if isinstance(data, np.bool_):
        return bool(data)
    return data


def write_json(path: Path, data: object) -> None:
    """Strict JSON (non-finite floats as null, `strict`), atomically."""
    write_text(path, json.dumps(strict(data), indent=2, sort_keys=False, allow_nan=False) + "\n")


def refuse_existing(path: Path, *, force: bool, what: str = "output") -> None:
    """Raise a UserError if `path` exists (a non-empty folder or a file) and force is not set: the guard of a
    single output file (`experiment --out x.json`); a stage's run folder goes through `runfolder.run_folder`."""
    path = Path(path)
    if force or not path.exists():
        return
    if path.is_dir() and not any(path.iterdir()):
        return
    raise UserError(f"{what} {path} already exists; pick another --out or pass --force to overwrite it")
