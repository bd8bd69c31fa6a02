"""The wing-control task: which references the drones fly, randomization, wind, reward (env.py)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

from flysquirrel import paper
from flysquirrel.config.flight import WING_LAYOUTS, FlightConfig, TrajectoryConfig
from flysquirrel.config.ranges import RANGES, check_ranges
from flysquirrel.errors import ConfigError

REWARD_FORMS = ("dense", "sparse")


@dataclass(frozen=True)
class RewardConfig:
    """Reward weights (paper §III-B: 5, 10, -0.275 'fixed across all tasks') and their form."""

    speed_at_b: float = paper.REWARD_SPEED_AT_B
    """Weight on v_B, the forward speed at the end of acceleration, per m/s."""
    speed_decrease: float = paper.REWARD_SPEED_DECREASE
    """Weight on |v_B - v_E|, the speed lost during deceleration, per m/s."""
    action_rate: float = paper.REWARD_ACTION_RATE
    """Penalty on |a_t - a_{t-1}| per step (subtracted)."""
    form: str = "dense"
    """'dense' (telescoped increments, default) or 'sparse' (paid at B and at the end, as the paper writes it)."""

    def __post_init__(self) -> None:
        if self.form not in REWARD_FORMS:
            raise ConfigError(f"reward.form must be 'dense' or 'sparse', got {self.form!r}")
        check_ranges(self)


def _grid(lo: float, hi: float, count: int) -> tuple[float, ...]:
    """count values evenly spaced over [lo, hi] (one value lo when count is 1), rounded to 1e-9."""
    if count == 1:
        return (float(lo),)
    return tuple(round(lo + (hi - lo) * i / (count - 1), 9) for i in range(count))


@dataclass(frozen=True)
class ManeuverConfig:
    """A family of maneuvers drawn per env and episode: the generalist's task (issue 12, item 6; docs/generalist.md).

    The reference duration and the peak deceleration pitch are drawn uniformly from a grid of precomputed
    references (the flight model needs one table per reference): `duration_steps` x `decel_pitch_steps`
    references, both indices uniform and independent. The disturbances are continuous and uniform. The
    acceleration pitch, the rise fractions and the rest come from `EnvConfig.trajectory`.
    """

    duration_range_s: tuple[float, float] = (1.8, 3.0)
    """Reference duration T, s: uniform over `duration_steps` values spanning this range (paper: 2.0-2.6)."""
    duration_steps: int = 13
    """Grid points of T (13: every 0.1 s from 1.8 to 3.0 s)."""
    decel_pitch_range_deg: tuple[float, float] = (50.0, 80.0)
    """Peak deceleration pitch at state C, deg: uniform over `decel_pitch_steps` values (paper: +70)."""
    decel_pitch_steps: int = 7
    """Grid points of the peak pitch (7: every 5 deg from 50 to 80 deg)."""
    gust_peak_max_m_s: float = 2.0
    """|A| bound of the braking gust: A ~ U(-max, max) m/s, the 1-cosine gust of `EnvConfig.gust_peak_m_s`
    over t_B..t_D (A < 0: head wind, A > 0: tail wind). 0: no gust."""
    mass_scale_range: tuple[float, float] = (0.9, 1.1)
    """Simulated mass x U(lo, hi): a payload at the CoG; the controller keeps the nominal mass (as the
    reality-gap experiment)."""
    servo_rate_scale_range: tuple[float, float] = (0.7, 1.3)
    """Servo rate limit x U(lo, hi) (the delay is unchanged)."""
    observe_reference: bool = True
    """Append the maneuver's reference to each state s_t: t - t_B (s), T (s), peak pitch (rad)
    (tasks.family.MANEUVER_NAMES). The drone knows its own reference; the disturbances stay unobserved."""

    def __post_init__(self) -> None:
        for name in ("duration_steps", "decel_pitch_steps"):
            if getattr(self, name) < 1:
                raise ConfigError(f"maneuvers.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("duration_range_s", "decel_pitch_range_deg", "mass_scale_range", "servo_rate_scale_range"):
            lo, hi = getattr(self, name)
            lo_ok, hi_ok, _ = RANGES[f"ManeuverConfig.{name}"]
            if not (lo_ok <= lo <= hi <= hi_ok):
                raise ConfigError(f"maneuvers.{name} must satisfy {lo_ok} <= lo <= hi <= {hi_ok}, got {(lo, hi)}")
        if not (self.gust_peak_max_m_s >= 0 and math.isfinite(self.gust_peak_max_m_s)):
            raise ConfigError(f"maneuvers.gust_peak_max_m_s must be a finite number >= 0, got {self.gust_peak_max_m_s}")
        check_ranges(self)

    @property
    def durations_s(self) -> tuple[float, ...]:
        """The grid of T, s."""
        return _grid(*self.duration_range_s, self.duration_steps)

    @property
    def decel_pitches_deg(self) -> tuple[float, ...]:
        """The grid of peak deceleration pitches, deg."""
        return _grid(*self.decel_pitch_range_deg, self.decel_pitch_steps)

    @property
    def references(self) -> tuple[tuple[float, float], ...]:
        """Every (T s, peak pitch deg) of the grid, duration-major: reference r = i_T * decel_pitch_steps + i_pitch."""
        return tuple((d, p) for d in self.durations_s for p in self.decel_pitches_deg)


@dataclass(frozen=True)
class EnvConfig:
    """The task: which references, how many envs, randomization, wind, observation history."""

    num_envs: int = 256
    """N, parallel drones."""
    durations_s: tuple[float, ...] = (2.0,)
    """Reference durations T, s; env i flies durations_s[i % len]. Not used with `maneuvers` (it draws its own)."""
    randomize_coefs: bool = True
    """Resample k_L, k_D ~ U(aero.coef_scale_range) per episode (paper: 'randomization')."""
    coef_repeat: int = 1
    """Blocks of envs that draw the same coefficients: env i gets draw i % (num_envs / coef_repeat), so C
    controllers flown side by side in one batch (eval.evaluate.fly_blocks) meet the same drones."""
    wind_w: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Constant wind in the world frame, m/s."""
    gust_peak_m_s: tuple[float, ...] = ()
    """1-cosine gusts along x world during the deceleration, peak in m/s (< 0: head wind, > 0: tail wind):
    w_x(t) = A/2 (1 - cos(2 pi (t - t_B) / (t_D - t_B))) for t_B <= t <= t_D, else 0, on top of wind_w.
    Empty: none. With G values, env i gets gust_peak_m_s[i // (num_envs / G)] (blocks of envs)."""
    history: int = paper.HISTORY
    """States the policy sees: (s_{t-2}, s_{t-1}, s_t) for 3 (paper)."""
    max_episode_steps: int | None = None
    """Optional time-out shorter than the reference (sets `truncated`); None = the reference's end."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    wings: Literal["symmetric", "differential"] = "symmetric"
    """The action layout: 'symmetric', one command a in [0, 1] for both wings (the paper), action shape (1,);
    'differential', one per wing (left, right), action shape (2,), and the state's a_{t-1} widened to both. The
    env flies the simulator in the same layout (it sets FlightConfig.servo.wings from this field)."""
    autoreset: Literal["same-step", "next-step"] = "same-step"
    """gymnasium's vector autoreset mode (https://farama.org/Vector-Autoreset-Mode): 'same-step' (the paper's runs),
    a finished env starts its next episode in the step that ends it (its last observation in info["final_obs"]);
    'next-step', at the next step (its action ignored, reward 0): what gymnasium's vector observation wrappers need."""
    maneuvers: ManeuverConfig | None = None
    """None: the paper's task (the references of durations_s). A ManeuverConfig: every episode draws its own
    reference and disturbances from that family (per env; blocks of `coef_repeat` envs share draws as the
    coefficients do), and the observation carries the reference when `maneuvers.observe_reference`."""

    def __post_init__(self) -> None:
        if self.num_envs < 1:
            raise ConfigError(f"num_envs must be >= 1, got {self.num_envs}")
        if not self.durations_s:
            raise ConfigError("durations_s must name at least one duration, e.g. (2.0,)")
        for d in self.durations_s:
            if not d > 0:
                raise ConfigError(f"duration must be > 0 s, got {d}; use e.g. 2.0, 2.3 or 2.6")
        if self.autoreset not in ("same-step", "next-step"):
            raise ConfigError(f"autoreset must be 'same-step' or 'next-step', got {self.autoreset!r}")
        if self.history < 1:
            raise ConfigError(f"history must be >= 1, got {self.history}")
        if self.coef_repeat < 1 or self.num_envs % self.coef_repeat:
            raise ConfigError(f"coef_repeat {self.coef_repeat} must be >= 1 and divide num_envs {self.num_envs}")
        if self.gust_peak_m_s and self.num_envs % len(self.gust_peak_m_s):
            raise ConfigError(
                f"{len(self.gust_peak_m_s)} gust peaks do not divide num_envs {self.num_envs}; give one per block"
            )
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise ConfigError(f"max_episode_steps must be >= 1 or None, got {self.max_episode_steps}")
        if self.wings not in WING_LAYOUTS:
            raise ConfigError(f"wings must be one of {WING_LAYOUTS}, got {self.wings!r}")
        if self.maneuvers is not None and self.gust_peak_m_s:
            raise ConfigError("gust_peak_m_s and maneuvers exclude each other: the maneuver family draws its own "
                              "gusts (maneuvers.gust_peak_max_m_s)")
        check_ranges(self)


def flight_with_wings(cfg: EnvConfig, flight: FlightConfig) -> FlightConfig:
    """The flight config the env flies: its servo layout set from EnvConfig.wings (the one place an env user sets
    it); a ConfigError where the flight config asks for two wings and the env for one."""
    if flight.servo.wings == cfg.wings:
        return flight
    if flight.servo.wings != "symmetric":
        raise ConfigError(f"flight.servo.wings={flight.servo.wings!r} but EnvConfig.wings={cfg.wings!r}; set "
                          f"EnvConfig(wings={flight.servo.wings!r}) (the env's action layout sets the simulator's)")
    return dataclasses.replace(flight, servo=dataclasses.replace(flight.servo, wings=cfg.wings))
