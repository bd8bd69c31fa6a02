"""`flysquirrel animate RUN` (MP4 of a run's flights) and `flysquirrel replay --rerun FLIGHT` (3D replay)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from flysquirrel.commands import FlightFlags, say
from flysquirrel.config import FlightConfig, TrajectoryConfig
from flysquirrel.errors import DataError


@dataclass(frozen=True)
class AnimateArgs:
    """Render a run's residual and nominal flights as a side-by-side MP4 (1280x720, real time)."""

    run: tyro.conf.Positional[Path]
    """A `flysquirrel reproduce` run folder (its results/flights/T<T>-<name>.npz), as in `flysquirrel report RUN`."""
    duration: float = 2.3
    """Reference duration T, s, of the flights to show."""
    flights: tuple[str, ...] = ("residual", "nominal")
    """Which logged flights, one row each (results/flights/T<T>-<name>.npz)."""
    fps: int = 60
    """Frames per second (the 240 Hz log is sampled at the frame times: real time)."""
    size: tuple[int, int] = (1280, 720)
    """Frame width and height in pixels (even)."""
    out: Path | None = None
    """The MP4 (default RUN/figures/flight-T<T>.mp4)."""


@dataclass(frozen=True)
class ReplayArgs:
    """Write an interactive 3D replay (.rrd) of flight logs; open it with `rerun FILE.rrd`."""

    rerun: tuple[Path, ...]
    """Flight logs: results/flights/T<T>-<name>.npz of a run folder (one entity tree each)."""
    out: Path = Path("replay.rrd")
    """The .rrd file."""
    config: Path | None = None
    """YAML/JSON flight config the flights were flown with (a run's config.json); default: the defaults."""
    flight: FlightFlags = field(default_factory=FlightConfig)


def _duration_of(path: Path) -> float:
    match = re.match(r"T(\d+(?:\.\d+)?)-", path.name)
    if not match:
        raise DataError(f"{path}: cannot tell the reference duration from the name; expect T<T>-<name>.npz")
    return float(match.group(1))


def run_animate(args: AnimateArgs) -> int:
    from flysquirrel.pipeline.steps import flight_path
    from flysquirrel.plots.video import render_flight_mp4
    from flysquirrel.rollout import FlightLog
    from flysquirrel.sim.trajectory import reference_times

    labels = {"nominal": "nominal (folded)"}
    logs = {labels.get(n, n): FlightLog.load(flight_path(args.run, args.duration, n)) for n in args.flights}
    out = args.out or Path(args.run) / "figures" / f"flight-T{args.duration:.1f}.mp4"
    times = reference_times(TrajectoryConfig(duration_s=args.duration))
    say(f"rendering {len(logs)} flight(s) at {args.fps} fps ...")
    print(f"wrote {render_flight_mp4(logs, times, out, fps=args.fps, size=args.size)}")
    return 0


def run_replay(args: ReplayArgs) -> int:
    from flysquirrel.plots.replay import write_rrd
    from flysquirrel.rollout import FlightLog
    from flysquirrel.sim.trajectory import reference_times

    durations = {_duration_of(p) for p in args.rerun}
    if len(durations) != 1:
        raise DataError(f"--rerun flights of different durations {sorted(durations)}; replay one duration at a time")
    logs = {p.stem.split("-", 1)[1]: FlightLog.load(p) for p in args.rerun}
    times = reference_times(TrajectoryConfig(duration_s=durations.pop()))
    print(f"wrote {write_rrd(logs, times, args.out, flight=args.flight)}; open it with: rerun {args.out}")
    return 0
