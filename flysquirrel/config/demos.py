"""The synthetic pilot (demos/pilot.py) and the demonstration augmentation (demos/augment.py)."""

from __future__ import annotations

from dataclasses import dataclass

from flysquirrel import paper
from flysquirrel.config.ranges import check_ranges
from flysquirrel.errors import ConfigError


@dataclass(frozen=True)
class PilotConfig:
    """The synthetic pilot's habits; every timing is drawn per flight (module docstring)."""

    reaction_delay_s: float = 0.2
    """Mean visual reaction delay tau_0, s (human simple reaction time ~0.2 s)."""
    reaction_delay_std_s: float = 0.05
    """Flight-to-flight std of the delay, s."""
    anticipation_s: float = 0.2
    """How early before B the pilot starts to open on average, s (aims at B, opens 0.1-0.3 s early)."""
    anticipation_std_s: float = 0.04
    """Flight-to-flight std of the anticipation, s."""
    slew_time_s: float = 0.08
    """Time for the stick to travel the full range 0 -> 1, s (a rate limit: fast but not instant)."""
    slew_time_std_s: float = 0.02
    """Flight-to-flight std of the slew time, s."""
    hold_open: float = 0.95
    """Stick level held while open, in (0, 1] (a thumb rarely pins the stick)."""
    hold_open_std: float = 0.03
    """Flight-to-flight std of the held level (clipped to at most 1)."""
    fold_after_d: bool = True
    """Fold during the rest after D (True) or keep the wings open to the end (False)."""
    fold_hesitation_s: float = 0.05
    """Extra wait after seeing D before folding, s (on top of the reaction delay)."""
    fold_hesitation_std_s: float = 0.03
    """Flight-to-flight std of the hesitation, s (clipped at 0)."""
    seed: int = 0
    """Seed of the per-flight draws."""

    def __post_init__(self) -> None:
        for name in ("reaction_delay_s", "slew_time_s", "hold_open"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"pilot.{name} must be > 0, got {getattr(self, name)}")
        if self.hold_open > 1.0:
            raise ConfigError(f"pilot.hold_open must be <= 1 (1 = fully open), got {self.hold_open}")
        for name in ("reaction_delay_std_s", "anticipation_std_s", "slew_time_std_s", "hold_open_std",
                     "fold_hesitation_std_s", "fold_hesitation_s"):
            if getattr(self, name) < 0:
                raise ConfigError(f"pilot.{name} must be >= 0, got {getattr(self, name)}")
        check_ranges(self)



DIFF_METHODS = ("central", "forward")


@dataclass(frozen=True)
class AugmentConfig:
    """Noisy copies and differentiation (paper §III-B; SPEC §7)."""

    copies: int = paper.DEMO_COPIES
    """Noisy copies per flight (paper: 100, so 9 flights give 9 x 101 = 909 trajectories)."""
    sigma_pos_m: float = 0.001
    """Position noise std per axis, m (paper: 0.001 N(0, I))."""
    sigma_att_rad: float = 0.01745
    """Attitude noise std per axis of a body rotation vector, rad (paper: 0.01745 = 1 deg)."""
    diff: str = "central"
    """'central' (one-sided at the ends) or 'forward' (naive, half a step late)."""
    lowpass_hz: float | None = None
    """Butterworth cut-off before differentiating, Hz; None: no filter."""
    lowpass_order: int = 4
    """Butterworth order (filtfilt runs it twice: zero phase, twice the attenuation)."""
    seed: int = 0
    """Seed of the noise; copy c of flight i uses default_rng([seed, i, c]) (fewer copies = a prefix)."""
    fps: float = paper.CONTROL_HZ
    """Frame rate of the recordings, Hz (paper: 240 Hz motion capture)."""

    def __post_init__(self) -> None:
        if self.copies < 0:
            raise ConfigError(f"copies must be >= 0, got {self.copies}; the paper uses 100")
        if self.sigma_pos_m < 0 or self.sigma_att_rad < 0:
            raise ConfigError("noise stds must be >= 0 (paper: sigma_pos_m 0.001, sigma_att_rad 0.01745)")
        if self.diff not in DIFF_METHODS:
            raise ConfigError(f"diff must be one of {DIFF_METHODS}, got {self.diff!r}")
        if self.lowpass_hz is not None and not 0.0 < self.lowpass_hz < 0.5 * self.fps:
            raise ConfigError(f"lowpass_hz must be in (0, {0.5 * self.fps:g}) Hz (below Nyquist), got "
                              f"{self.lowpass_hz}; e.g. 30")
        if self.lowpass_order < 1:
            raise ConfigError(f"lowpass_order must be >= 1, got {self.lowpass_order}")
        check_ranges(self)

    @property
    def method(self) -> str:
        """The /data.diff label: 'central', 'forward', 'central+butter' or 'forward+butter'."""
        return self.diff + ("+butter" if self.lowpass_hz is not None else "")

    def noise_attrs(self) -> dict:
        """The /data.noise record."""
        return {"sigma_pos_m": self.sigma_pos_m, "sigma_att_rad": self.sigma_att_rad, "seed": self.seed,
                "diff": self.method, "lowpass": None if self.lowpass_hz is None else
                {"type": "butterworth, filtfilt", "cutoff_hz": self.lowpass_hz, "order": self.lowpass_order},
                "actions": 0.0, "copies": self.copies}

