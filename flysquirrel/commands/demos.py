"""`flysquirrel demos generate | import | augment | show | export`: the demonstration dataset (paper §III-B; SPEC §7).

generate: synthetic pilot flights -> Motive CSVs -> import -> augmentation (`demos.generate`).
import:   real (or synthetic) motion-capture exports + wing-action logs -> flights/ (`demos.importer`).
augment:  the same augmentation for a user's import folder, with their durations (`demos.augment`).
show:     the demonstrators' actions against the reference phases (Fig. 7's human curves), optionally
          with base policies flown closed loop, and the opening times vs t_B (`eval.demos`).
export:   the demo file as a Minari dataset (`demos.minari_export`); demos.h5 itself is robomimic's layout.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import tyro

from flysquirrel.commands import set_threads
from flysquirrel.config import AugmentConfig
from flysquirrel.errors import ConfigError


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
    """Plot the demonstrators' wing actions against the phases A-D; print when each flight opens the wings.

    Copy 0 of each flight; the opening is the first a >= 0.5, relative to t_B."""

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


@dataclass(frozen=True)
class ExportArgs:
    """Export the demo file as a Minari dataset (offline RL); the demo file is already robomimic's HDF5 layout."""

    data: Path
    """The demo file (demos.h5, schema flysquirrel.demos/2)."""
    minari: str
    """Minari dataset id, [namespace/]name-v<version>, e.g. flysquirrel/pilots-v0 (needs the minari extra)."""
    root: Path | None = None
    """Minari data root to write into; None: $MINARI_DATASETS_PATH, else ~/.minari/datasets (Minari's own)."""
    force: bool = False
    """Replace an existing dataset of that id."""


@dataclass(frozen=True)
class ImportArgs:
    """Import demonstration flights: mocap exports paired by position with wing-action logs."""

    mocap: tyro.conf.Positional[tuple[Path, ...]]
    """Motion-capture files, one per flight (Motive CSV export, or any CSV with --column-map)."""
    actions: tuple[Path, ...]
    """Wing-action sidecars (`time,action` CSV), one per mocap file, in the same order."""
    body: str
    """Rigid-body name in the Motive export (with --column-map: only a label for the index)."""
    out: Path
    """Output folder for flight_XX.npz and flights.json; must not exist or be empty (see --force)."""
    column_map: Path | None = None
    """YAML column map for non-Motive CSVs (see flysquirrel.demos.mocap_generic); None: Motive CSV."""
    force: bool = False
    """Replace an existing non-empty output folder."""
    rate_hz: float = 240.0
    """Expected mocap frame rate, Hz (paper: 240 Hz OptiTrack); a file at another rate is refused."""
    max_gap_frames: int = 12
    """Longest occlusion gap (frames) filled by interpolation; longer gaps are refused."""

    def __post_init__(self) -> None:
        if len(self.mocap) != len(self.actions):
            raise ConfigError(
                f"{len(self.mocap)} mocap file(s) but {len(self.actions)} action file(s); "
                "pass one --actions file per mocap file, in the same order"
            )
        if not self.mocap:
            raise ConfigError("no flights given; pass at least one mocap file and its --actions file")
        if not self.rate_hz > 0:
            raise ConfigError(f"rate_hz must be positive, got {self.rate_hz}; set --rate-hz 240")


def _augment_config(args):

    return AugmentConfig(copies=args.copies, diff=args.diff, lowpass_hz=args.lowpass_hz, seed=args.seed)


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
    from flysquirrel.demos.generate import generate_demos
    from flysquirrel.runfolder import hold

    augment = _augment_config(args)  # a bad value fails before the folder is touched
    with hold(args.out):  # one process per run folder; generate_demos decides refuse / force under it
        summary = generate_demos(args.out, seed=args.seed, augment=augment, durations_s=args.durations,
                                 flights_per_duration=args.flights_per_duration, crop_after_b=args.crop_after_b,
                                 force=args.force)
    print("pilot opening time relative to t_B (negative = before B; the paper's humans all opened before B):")
    for f in summary["flights"]:
        print(f"  {f['name']}: {f['open_minus_t_b_s']:+.3f} s (k_L {f['coef_scale'][0]:.2f}, "
              f"k_D {f['coef_scale'][1]:.2f}{', recorded after B' if f['cropped_after_b'] else ''})")
    _print_summary(summary)
    wall = summary["wall_s"]
    print(f"wall time {wall['total_s']:.1f} s (fly {wall['fly_s']:.1f}, record+import "
          f"{wall['record_import_s']:.1f}, augment {wall['augment_s']:.1f})")
    return 0


def run_import(args: ImportArgs) -> int:
    """Import the flights (everything checked before anything is written)."""
    from flysquirrel.demos.importer import INDEX_NAME, import_flights

    paths = import_flights(list(zip(args.mocap, args.actions, strict=True)), body=args.body, out=args.out,
                           column_map=args.column_map, force=args.force, rate_hz=args.rate_hz,
                           max_gap_frames=args.max_gap_frames)
    print(f"imported {len(paths)} flight(s) into {args.out} ({INDEX_NAME})")
    return 0


def run_augment(args: AugmentArgs) -> int:
    """Augment a user's import folder; prints the summary."""
    from flysquirrel.demos.augment import augment_folder

    _print_summary(augment_folder(args.flights, args.durations, args.out, _augment_config(args), force=args.force))
    return 0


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


def run_show(args: ShowArgs) -> int:
    """Draw the demonstrators' actions (and flown policies); prints the opening-time table."""
    from flysquirrel.demos.dataset import read_originals
    from flysquirrel.eval.demos import fly_policy_curves, opening_table, policy_labels
    from flysquirrel.learn.vae import load_base_policy
    from flysquirrel.plots.demos import plot_demos

    set_threads(args.threads)
    groups = read_originals(args.data)  # fail fast on a bad demo file or policy, before any flight
    paths = policy_labels(args.policy)
    for p in paths.values():
        load_base_policy(p)
    curves, metrics = [], {}
    for label, p in paths.items():
        c, metrics[label] = fly_policy_curves(p, tuple(groups), label=label)
        curves += c
    table = opening_table(args.data, groups, curves, metrics, paths)
    table["figure"] = str(plot_demos(groups, args.out, policies=curves))
    if args.json:
        print(json.dumps(table, indent=2))
    else:
        print_opening_table(table)
        print(f"wrote {table['figure']}")
    return 0


def run_export(args: ExportArgs) -> int:
    """Write the Minari dataset; prints its id, path and size."""
    from flysquirrel.demos.minari_export import export_minari

    out = export_minari(args.data, args.minari, root=args.root, force=args.force)
    print(f"wrote Minari dataset {out['dataset_id']} ({out['episodes']} episodes, {out['steps']} steps) to "
          f"{out['path']}; load it with minari.load_dataset({out['dataset_id']!r})")
    return 0
