"""`flysquirrel demos generate | augment | show`: the demonstration dataset (paper §III-B; SPEC §7).

generate: synthetic pilot flights in the simulator -> what motion capture records (Motive CSV + the
          drone's action log, out/mocap/) -> `demos import` (out/flights/) -> augmentation (out/demos.h5),
          plus out/manifest.json (flight -> duration, pilot, lift/drag draw) and out/summary.json.
augment:  the same augmentation for a user's import folder (real recordings), with their durations.
show:     the demonstrators' actions against the reference phases (Fig. 7's human curves), optionally
          with base policies flown closed loop on the same durations, and the opening times vs t_B.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Literal

from flysquirrel.commands import set_threads
from flysquirrel.errors import ConfigError, DataError

BODY = "flysquirrel"
"""Rigid-body name of the synthetic Motive exports."""


@dataclass(frozen=True)
class GenerateArgs:
    """Fly the synthetic pilot, record it as motion capture, import and augment: out/demos.h5."""

    out: Path
    """Output folder: mocap/, flights/, demos.h5, manifest.json, summary.json."""
    seed: int = 0
    """Seeds the pilots' draws, the lift/drag randomization and the augmentation noise."""
    copies: int = 100
    """Noisy copies per flight (paper: 100; 9 flights give 909 trajectories)."""
    diff: Literal["central", "forward"] = "central"
    """Numerical differentiation of the velocities (central: half the noise of forward)."""
    lowpass_hz: float | None = None
    """Butterworth low-pass cut-off before differentiating, Hz; None: no filter (the paper's recipe)."""
    force: bool = False
    """Replace existing outputs in out."""
    durations: tuple[float, ...] = (2.0, 2.3, 2.6)
    """Reference durations T, s (paper: 2.0, 2.3, 2.6)."""
    flights_per_duration: int = 3
    """Flights per duration (paper: 3)."""
    crop_after_b: tuple[float, ...] = (2.6,)
    """Durations recorded only after the acceleration phase, t >= t_B (paper: 2.6 s, a small room)."""


@dataclass(frozen=True)
class AugmentArgs:
    """Augment imported recordings (a `demos import` folder) into the HDF5 demo file."""

    flights: Path
    """The `flysquirrel demos import` output folder (flights.json + flight_XX.npz)."""
    durations: tuple[float, ...]
    """Reference duration T of each imported flight, s, in flights.json order (times: since its start)."""
    out: Path
    """The HDF5 file to write, e.g. demos.h5."""
    copies: int = 100
    """Noisy copies per flight (paper: 100)."""
    seed: int = 0
    """Seed of the noise."""
    diff: Literal["central", "forward"] = "central"
    """Numerical differentiation of the velocities."""
    lowpass_hz: float | None = None
    """Butterworth low-pass cut-off before differentiating, Hz; None: no filter."""
    force: bool = False
    """Replace an existing out file."""


@dataclass(frozen=True)
class ShowArgs:
    """Plot the demonstrators' wing actions (copy 0 of each flight) against the reference phases A-D, and
    print when each flight opens the wings (first a >= 0.5) relative to t_B."""

    data: Path
    """The demo file (demos.h5)."""
    out: Path = Path("demos.png")
    """The figure (PNG)."""
    policy: tuple[Path, ...] = ()
    """Base policies (`model.pt` of `flysquirrel pretrain`), each flown closed loop with nominal lift/drag
    on every duration of the demo file and drawn over the pilots; e.g. --policy runs/pretrain/model.pt."""
    json: bool = False
    """Print the opening-time table as JSON (else text)."""
    threads: int | None = 1
    """torch CPU threads for the policy flights (None: torch's default). 1 is fastest: one drone per
    duration is far too small to split, and on a busy 2-core machine 2 threads flew 7-15x slower."""


def _refuse(paths: list[Path], force: bool) -> None:
    for p in paths:
        if p.exists() and not force and not (p.is_dir() and not any(p.iterdir())):
            raise DataError(f"{p}: already exists; choose another --out or pass --force to replace it")


def _print_summary(summary: dict) -> None:
    noise = summary["noise_std"]
    print(f"wrote {summary['num_trajectories']} trajectories ({summary['num_flights']} flights) to "
          f"{summary['path']}, differentiation {summary['diff']}")
    print("measured noise std (copies - copy 0): "
          f"pos {noise['pos_m'] * 1e3:.3f} mm, attitude {noise['att_rad']:.5f} rad, "
          f"vel_w {noise['vel_w']:.3f} m/s, vel_b {noise['vel_b']:.3f} m/s, "
          f"ang_vel_b {noise['ang_vel_b']:.3f} rad/s, gravity_b {noise['gravity_b']:.4f}")


def run_generate(args: GenerateArgs) -> int:
    """pilot -> mocap CSVs -> import -> augment, in one go; prints the summary."""
    from flysquirrel.commands.demos_import import import_flights
    from flysquirrel.io import write_json
    from flysquirrel.learn.augment import AugmentConfig, augment_folder
    from flysquirrel.learn.pilot import PilotConfig, fly_pilots, write_mocap

    cfg = AugmentConfig(copies=args.copies, diff=args.diff, lowpass_hz=args.lowpass_hz, seed=args.seed)
    if not args.durations:
        raise ConfigError("durations is empty; pass e.g. --durations 2.0 2.3 2.6")
    out = Path(args.out)
    mocap_dir, flights_dir, h5 = out / "mocap", out / "flights", out / "demos.h5"
    _refuse([mocap_dir, flights_dir, h5], args.force)  # before an expensive run, not after it
    pilot_cfg = PilotConfig(seed=args.seed)
    wall = {}
    t0 = time.perf_counter()
    flights = fly_pilots(args.durations, args.flights_per_duration, pilot_cfg, seed=args.seed)
    wall["fly_s"] = time.perf_counter() - t0
    if mocap_dir.is_dir():  # --force: no stale takes of an earlier, larger run
        for old in mocap_dir.glob("T*_f*.csv"):
            old.unlink()
    pairs = write_mocap(flights, mocap_dir, body=BODY, crop_after_b=args.crop_after_b)
    npz = import_flights(pairs, body=BODY, out=flights_dir, force=args.force)
    wall["record_import_s"] = time.perf_counter() - t0 - wall["fly_s"]
    manifest = {
        "seed": args.seed,
        "pilot": asdict(pilot_cfg),
        "flights": [
            {"name": f.name, "duration_s": f.duration_s, "file": p.name, "mocap": str(m), "actions": str(a),
             "cropped_after_b": any(abs(f.duration_s - d) < 1e-9 for d in args.crop_after_b),
             "t_b_s": f.times.t_b, "open_time_s": f.open_time_s,
             "open_minus_t_b_s": f.open_time_s - f.times.t_b,
             "coef_scale": list(f.coef_scale), "pilot": asdict(f.pilot)}
            for f, p, (m, a) in zip(flights, npz, pairs, strict=True)
        ],
    }
    write_json(out / "manifest.json", manifest)
    summary = augment_folder(flights_dir, [f.duration_s for f in flights], h5, cfg, force=args.force)
    wall["augment_s"] = time.perf_counter() - t0 - wall["fly_s"] - wall["record_import_s"]
    wall["total_s"] = time.perf_counter() - t0
    summary["wall_s"] = wall
    summary["open_minus_t_b_s"] = {f["name"]: f["open_minus_t_b_s"] for f in manifest["flights"]}
    write_json(out / "summary.json", summary)
    print("pilot opening time relative to t_B (negative = before B; the paper's humans all opened before B):")
    for f in manifest["flights"]:
        print(f"  {f['name']}: {f['open_minus_t_b_s']:+.3f} s (k_L {f['coef_scale'][0]:.2f}, "
              f"k_D {f['coef_scale'][1]:.2f}{', recorded after B' if f['cropped_after_b'] else ''})")
    _print_summary(summary)
    print(f"wall time {wall['total_s']:.1f} s (fly {wall['fly_s']:.1f}, record+import "
          f"{wall['record_import_s']:.1f}, augment {wall['augment_s']:.1f})")
    return 0


def run_augment(args: AugmentArgs) -> int:
    """Augment a user's import folder; prints the summary."""
    from flysquirrel.learn.augment import AugmentConfig, augment_folder

    cfg = AugmentConfig(copies=args.copies, diff=args.diff, lowpass_hz=args.lowpass_hz, seed=args.seed)
    _print_summary(augment_folder(args.flights, args.durations, args.out, cfg, force=args.force))
    return 0


def fly_policy_curves(path: Path, durations_s: tuple[float, ...], *, label: str) -> tuple[list, dict]:
    """Fly a base policy closed loop, nominal coefficients, one drone per duration (batched): its action
    curves (plots.demos.PolicyCurve) and its metrics per env (rollout.fly_episode)."""
    import numpy as np

    from flysquirrel.config import FlightConfig
    from flysquirrel.env import EnvConfig, FlySquirrelVecEnv
    from flysquirrel.learn.vae import load_base_policy
    from flysquirrel.plots.demos import PolicyCurve
    from flysquirrel.rollout import fly_episode, policy_wings

    model = load_base_policy(path)
    env = FlySquirrelVecEnv(
        EnvConfig(num_envs=len(durations_s), durations_s=durations_s, randomize_coefs=False), FlightConfig()
    )
    metrics, log = fly_episode(env, policy_wings(model, env), seed=0)
    curves = []
    for i, duration in enumerate(durations_s):  # env i flies durations_s[i]; later steps are a new episode
        k = int(env.model.num_steps[i])
        curves.append(PolicyCurve(label, duration, log.time_s[:k], log.wing_cmd[i, :k].astype(np.float64)))
    return curves, metrics


def _num(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


def _manifest_times(data: Path) -> dict[str, float]:
    """flight -> first time the pilot's stick left 0, relative to t_B, from a `demos generate` manifest.json
    beside the demo file (synthetic pilots only; recordings have none)."""
    path = Path(data).parent / "manifest.json"
    if not path.is_file():
        return {}
    try:
        return {f["name"]: float(f["open_minus_t_b_s"]) for f in json.loads(path.read_text())["flights"]}
    except (KeyError, TypeError, ValueError, json.JSONDecodeError):
        return {}  # not ours: the table simply has no stick column


def opening_table(data: Path, groups: dict, curves: list, metrics: dict[str, dict], paths: dict[str, Path]) -> dict:
    """The opening times (first a >= 0.5) relative to t_B of every pilot flight and policy, per duration."""
    import numpy as np

    from flysquirrel.plots.demos import OPEN_THRESHOLD, opening_time, times_for

    stick = _manifest_times(data)
    rows = []
    for i, (duration, records) in enumerate(groups.items()):
        t_b = times_for(duration).t_b
        pilots = []
        for flight, t, a in records:
            o = opening_time(t, a, t_b_s=t_b)
            pilots.append({"flight": flight, "open_rel_b_s": _num(o.rel_b_s), "opened_before_recording":
                           o.before_recording, "recording_start_rel_b_s": o.recording_start_rel_b_s,
                           "stick_moves_rel_b_s": stick.get(flight)})
        known = [p["open_rel_b_s"] for p in pilots]
        policies = []
        for label, m in metrics.items():
            curve = next(c for c in curves if c.label == label and c.duration_s == duration)
            o = opening_time(curve.time_s, curve.action, t_b_s=t_b)
            policies.append({"label": label, "path": str(paths[label]), "open_rel_b_s": _num(o.rel_b_s),
                             **{k: float(m[k][i]) for k in ("v_B", "v_E", "decreased_velocity",
                                                            "mean_action_accel")}})
        rows.append({"duration_s": duration, "t_b_s": t_b, "pilots": pilots,
                     "pilots_mean_open_rel_b_s": None if None in known else float(np.mean(known)),
                     "policies": policies})
    return {"data": str(data), "threshold": OPEN_THRESHOLD, "durations": rows}


def _fmt(x: float | None) -> str:
    return "   n/a" if x is None else f"{x:+.3f}"


def print_opening_table(table: dict) -> None:
    print(f"wing opening (first a >= {table['threshold']}) relative to t_B, s (negative = before the end of "
          "acceleration):")
    for row in table["durations"]:
        print(f"  T = {row['duration_s']:g} s (t_B = {row['t_b_s']:.3f} s)")
        for p in row["pilots"]:
            note = ""
            if p["opened_before_recording"]:
                note = f"  opened before the take starts (at {p['recording_start_rel_b_s']:+.3f})"
            if p["stick_moves_rel_b_s"] is not None:
                note += f"  stick leaves 0 at {p['stick_moves_rel_b_s']:+.3f}"
            print(f"    pilot {p['flight']:<10} {_fmt(p['open_rel_b_s'])}{note}")
        print(f"    pilots' mean     {_fmt(row['pilots_mean_open_rel_b_s'])}")
        for p in row["policies"]:
            print(f"    policy {p['label']:<9} {_fmt(p['open_rel_b_s'])}  (closed loop, nominal coefs: "
                  f"v_B {p['v_B']:.3f}, v_B - v_E {p['decreased_velocity']:.3f} m/s)")


def _labels(paths: tuple[Path, ...]) -> dict[str, Path]:
    """Legend label -> path: the run folder's name, made unique with #2, #3 ..."""
    out: dict[str, Path] = {}
    for p in paths:
        base = Path(p).parent.name or Path(p).stem
        label, k = base, 2
        while label in out:
            label, k = f"{base}#{k}", k + 1
        out[label] = Path(p)
    return out


def run_show(args: ShowArgs) -> int:
    """Draw the demonstrators' actions (and flown policies); prints the opening-time table."""
    from flysquirrel.learn.vae import load_base_policy
    from flysquirrel.plots.demos import plot_demos, read_originals

    set_threads(args.threads)
    groups = read_originals(args.data)  # fail fast on a bad demo file or policy, before any flight
    paths = _labels(args.policy)
    for p in paths.values():
        load_base_policy(p)
    curves, metrics = [], {}
    for label, p in paths.items():
        c, metrics[label] = fly_policy_curves(p, tuple(groups), label=label)
        curves += c
    table = opening_table(args.data, groups, curves, metrics, paths)
    table["figure"] = str(plot_demos(args.data, args.out, policies=curves))
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        print_opening_table(table)
        print(f"wrote {table['figure']}")
    return 0
