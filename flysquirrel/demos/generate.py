"""`demos generate`: synthetic pilot flights -> what motion capture records -> import -> augmented demos.h5.

    out/mocap/          Motive CSV takes and the drone's action logs (`pilot.write_mocap`)
    out/flights/        the import (`importer.import_flights`): flight_XX.npz + flights.json
    out/demos.h5        the augmented dataset (`augment.augment_folder`)
    out/manifest.json   flight -> duration, pilot draw, lift/drag draw, when the stick moved (`read_manifest`)
    out/summary.json    counts, measured noise, wall times

A real motion-capture session takes the same path from `flysquirrel demos import` on.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path

from flysquirrel import paper
from flysquirrel.config import AugmentConfig, FlightConfig, PilotConfig
from flysquirrel.demos.augment import augment_folder
from flysquirrel.demos.importer import import_flights
from flysquirrel.demos.pilot import fly_pilots, write_mocap
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import write_json
from flysquirrel.runfolder import prepare

BODY = "flysquirrel"
"""Rigid-body name of the synthetic Motive exports."""
MANIFEST = "manifest.json"
MANIFEST_KIND = "flysquirrel.demos-manifest/1"


def generate_demos(
    out: Path,
    *,
    seed: int = 0,
    augment: AugmentConfig = AugmentConfig(),
    durations_s: Sequence[float] = paper.DURATIONS_S,
    flights_per_duration: int = paper.DEMO_FLIGHTS_PER_DURATION,
    crop_after_b: Sequence[float] = (2.6,),
    flight: FlightConfig = FlightConfig(),
    force: bool = False,
    pilot: PilotConfig | None = None,
) -> dict:
    """The whole stage (module docstring); returns the summary (also written to out/summary.json).

    `crop_after_b`: durations recorded only from t_B on (paper: the 2.6 s flights, a small room). `pilot`: the
    synthetic pilots (None: PilotConfig(seed=seed))."""
    if not durations_s:
        raise ConfigError("durations is empty; pass e.g. --durations 2.0 2.3 2.6")
    out = Path(out)
    mocap_dir, flights_dir, h5 = out / "mocap", out / "flights", out / "demos.h5"
    # before an expensive run, not after it; --force: the stage replaces them as it writes
    prepare(out, force=force, holds=(mocap_dir.name, flights_dir.name, h5.name), clear=False, resumable=False)
    pilot_cfg = pilot if pilot is not None else PilotConfig(seed=seed)
    wall = {}
    t0 = time.perf_counter()
    flights = fly_pilots(durations_s, flights_per_duration, pilot_cfg, seed=seed, flight=flight)
    wall["fly_s"] = time.perf_counter() - t0
    if mocap_dir.is_dir():  # --force: no stale takes of an earlier, larger run
        for old in mocap_dir.glob("T*_f*.csv"):
            old.unlink()
    pairs = write_mocap(flights, mocap_dir, body=BODY, crop_after_b=crop_after_b)
    npz = import_flights(pairs, body=BODY, out=flights_dir, force=force)
    wall["record_import_s"] = time.perf_counter() - t0 - wall["fly_s"]
    manifest = {
        "kind": MANIFEST_KIND,
        "seed": seed,
        "pilot": dataclasses.asdict(pilot_cfg),
        "flights": [
            {"name": f.name, "duration_s": f.duration_s, "file": p.name, "mocap": str(m), "actions": str(a),
             "cropped_after_b": any(abs(f.duration_s - d) < 1e-9 for d in crop_after_b),
             "t_b_s": f.times.t_b, "open_time_s": f.open_time_s,
             "open_minus_t_b_s": f.open_time_s - f.times.t_b,
             "coef_scale": list(f.coef_scale), "pilot": dataclasses.asdict(f.pilot)}
            for f, p, (m, a) in zip(flights, npz, pairs, strict=True)
        ],
    }
    write_json(out / MANIFEST, manifest)
    summary = augment_folder(flights_dir, [f.duration_s for f in flights], h5, augment, force=force)
    wall["augment_s"] = time.perf_counter() - t0 - wall["fly_s"] - wall["record_import_s"]
    wall["total_s"] = time.perf_counter() - t0
    summary["wall_s"] = wall
    summary["open_minus_t_b_s"] = {f["name"]: f["open_minus_t_b_s"] for f in manifest["flights"]}
    summary["flights"] = [{k: f[k] for k in ("name", "open_minus_t_b_s", "coef_scale", "cropped_after_b")}
                          for f in manifest["flights"]]
    write_json(out / "summary.json", summary)
    return summary


def read_manifest(data: Path) -> dict[str, float] | None:
    """flight -> when the pilot's stick left 0, relative to t_B (s), from the manifest.json beside a demo
    file written by `generate_demos`; None when there is none (real recordings). A manifest that is
    there but malformed is a DataError, not an empty table."""
    path = Path(data).parent / MANIFEST
    if not path.is_file():
        return None
    fix = f"delete it or re-run `flysquirrel demos generate --out {path.parent} --force`"
    try:
        manifest = json.loads(path.read_text())
        return {f["name"]: float(f["open_minus_t_b_s"]) for f in manifest["flights"]}
    except json.JSONDecodeError as err:
        raise DataError(f"{path}: not JSON (line {err.lineno}); {fix}") from None
    except (KeyError, TypeError, ValueError) as err:
        raise DataError(f"{path}: not a demos manifest ({type(err).__name__}: {err}); {fix}") from None
