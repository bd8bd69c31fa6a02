"""The imported-flights format: mocap exports + wing-action logs -> one npz per flight and an index.

Each pair (mocap file, action sidecar) becomes ``flight_XX.npz`` (XX = 00, 01, ... in the order
given) with ``time_s`` (K,) s, ``pos_w`` (K, 3) m, ``quat_wb`` (K, 4) w,x,y,z (float64) and
``action`` (K,) float32, the wing command held at each mocap frame (``mocap.align_actions``).
``flights.json`` indexes them: source files with their sha256, body, frame rate, frame count,
start and end time. Everything is read and checked before anything is written, then written into
a temporary folder next to ``out`` and renamed into place, so an error leaves nothing behind.
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flysquirrel.demos.mocap import align_actions, read_action_csv, read_generic_csv, read_motive_csv
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import atomic_dir, file_sha256

INDEX_NAME = "flights.json"
INDEX_FORMAT = "flysquirrel-flights-1"


def _read_flight(
    mocap: Path, actions: Path, *, body: str, column_map: Path | None, rate_hz: float, max_gap_frames: int
) -> tuple[dict[str, np.ndarray], dict]:
    if column_map is None:
        traj = read_motive_csv(mocap, body=body, expected_rate_hz=rate_hz, max_gap_frames=max_gap_frames)
    else:
        traj = read_generic_csv(mocap, column_map)
        if abs(traj.frame_rate_hz - rate_hz) > 1e-3 * rate_hz:
            raise DataError(
                f"{mocap}: frame rate {traj.frame_rate_hz:g} Hz but {rate_hz:g} Hz is expected; "
                "resample the file or pass --rate-hz"
            )
    action_time_s, action = read_action_csv(actions)
    t0, t1 = float(traj.time_s[0]), float(traj.time_s[-1])
    # Both logs must share one clock: a log that does not overlap the take was not synchronised.
    if action_time_s[0] > t1 or action_time_s[-1] < t0:
        raise DataError(
            f"{actions}: commands span [{action_time_s[0]:.3f}, {action_time_s[-1]:.3f}] s but the take "
            f"{mocap} spans [{t0:.3f}, {t1:.3f}] s; put both on the same clock (shift the action times)"
        )
    arrays = {
        "time_s": traj.time_s,
        "pos_w": traj.pos_w,
        "quat_wb": traj.quat_wb,
        "action": align_actions(traj.time_s, action_time_s, action).astype(np.float32),
    }
    entry = {
        "mocap": str(mocap),
        "mocap_sha256": file_sha256(mocap),
        "actions": str(actions),
        "actions_sha256": file_sha256(actions),
        "body": traj.body,
        "frame_rate_hz": traj.frame_rate_hz,
        "num_frames": len(traj.time_s),
        "start_time_s": t0,
        "end_time_s": t1,
    }
    return arrays, entry


def import_flights(
    pairs: Sequence[tuple[Path, Path]],
    *,
    body: str,
    out: Path,
    column_map: Path | None = None,
    force: bool = False,
    rate_hz: float = 240.0,
    max_gap_frames: int = 12,
) -> list[Path]:
    """Read every (mocap, actions) pair, write ``out``/flight_XX.npz + flights.json; returns the npz paths.

    Refuses (DataError) to replace a non-empty ``out`` unless ``force``; on any error nothing is written.
    """
    out = Path(out)
    if not pairs:
        raise ConfigError("no flights given; pass at least one (mocap, actions) pair")
    if out.exists() and not force and not (out.is_dir() and not any(out.iterdir())):
        raise DataError(f"{out}: already exists and is not empty; choose another --out or pass --force")
    flights = [
        _read_flight(
            Path(m), Path(a), body=body, column_map=column_map, rate_hz=rate_hz, max_gap_frames=max_gap_frames
        )
        for m, a in pairs
    ]
    names = [f"flight_{i:02d}.npz" for i in range(len(flights))]
    with atomic_dir(out) as tmp:  # on any error nothing is written and an old `out` stays as it was
        entries = []
        for name, (arrays, entry) in zip(names, flights, strict=True):
            np.savez(tmp / name, **arrays)
            entries.append({"file": name, **entry})
        index = {"format": INDEX_FORMAT, "body": body, "frame_rate_hz": rate_hz, "flights": entries}
        (tmp / INDEX_NAME).write_text(json.dumps(index, indent=2) + "\n")
    return [out / name for name in names]


# ------------------------------------------------------------------ reading an import folder


@dataclass(frozen=True)
class Flight:
    """One imported flight: the recording and the reference it flew."""

    name: str
    """Flight id, e.g. 'T2.0_f1'."""
    duration_s: float
    """Reference duration T, s."""
    time_s: np.ndarray
    """(K,) time since the reference start, s."""
    pos_w: np.ndarray
    """(K, 3) m, world."""
    quat_wb: np.ndarray
    """(K, 4) (w, x, y, z), body -> world, hemisphere continuous."""
    action: np.ndarray
    """(K,) a_t in [0, 1]."""


def flight_name(duration_s: float, number: int) -> str:
    """'T2.0_f1' style id (one decimal when it is exact, else as many as needed)."""
    d = f"{duration_s:.1f}" if abs(duration_s * 10 - round(duration_s * 10)) < 1e-9 else f"{duration_s:g}"
    return f"T{d}_f{number}"


def read_imported(folder: Path, durations_s: Sequence[float]) -> tuple[list[Flight], dict[str, str]]:
    """The flights of a `demos import` folder (flights.json order) with their durations; and the sources
    (file -> sha256: the original mocap and action files and the npz read here)."""
    folder = Path(folder)
    index_path = folder / INDEX_NAME
    if not index_path.is_file():
        raise DataError(f"{folder}: no {INDEX_NAME}; pass a folder written by `flysquirrel demos import`")
    try:
        entries = json.loads(index_path.read_text())["flights"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise DataError(f"{index_path}: not a flights index; re-run `flysquirrel demos import`") from None
    if len(entries) != len(durations_s):
        raise ConfigError(f"{folder} holds {len(entries)} flight(s) but {len(durations_s)} duration(s) were "
                          f"given; pass one --durations value per flight, in the order of {INDEX_NAME}")
    flights, sources, count = [], {}, {}
    for entry, duration in zip(entries, durations_s, strict=True):
        if not duration > 0:
            raise ConfigError(f"duration {duration} must be > 0 s; use the reference T (2.0, 2.3, 2.6)")
        npz = folder / entry["file"]
        if not npz.is_file():
            raise DataError(f"{npz}: listed in {INDEX_NAME} but missing; re-run `demos import`")
        try:
            with np.load(npz, allow_pickle=False) as z:
                arrays = {key: z[key] for key in ("time_s", "pos_w", "quat_wb", "action")}
        except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as err:  # truncated, not ours
            raise DataError(f"{npz}: not a flight of `demos import` ({type(err).__name__}); re-run `demos import`"
                            ) from None
        count[duration] = count.get(duration, 0) + 1
        name = flight_name(duration, count[duration])
        flights.append(Flight(name=name, duration_s=float(duration), **arrays))
        sources[str(npz)] = file_sha256(npz)
        for key in ("mocap", "actions"):
            if key in entry and f"{key}_sha256" in entry:
                sources[entry[key]] = entry[f"{key}_sha256"]
    return flights, sources

