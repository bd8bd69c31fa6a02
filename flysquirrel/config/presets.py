"""The one preset table: how big a run is, for every stage (pretrain, train, evaluate, reproduce).

    smoke    CI and tests: every stage and every file, tiny numbers (reproduce <= 3 min on 2 cores)
    default  this project's 2-core CPU: the paper's pipeline at CPU size (reproduce <= 20 min)
    paper    the paper's scale (4096 envs, 12-step rollouts, minibatch 8192, 1500 pretraining epochs): a GPU

`flysquirrel pretrain|train|reproduce --preset NAME` start from PRESETS[NAME]; flags override its fields.
The measurements behind the sizes are in the README (Speed) and in learn/pretrain.py's docstring.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

from flysquirrel.config.learn import PretrainConfig, TrainConfig
from flysquirrel.config.ranges import check_ranges
from flysquirrel.errors import ConfigError

PresetName = Literal["smoke", "default", "paper"]


@dataclass(frozen=True)
class Preset:
    """Every stage's size for one preset name."""

    pretrain: PretrainConfig
    """Base-policy pretraining (`flysquirrel pretrain`)."""
    train: TrainConfig
    """PPO (`flysquirrel train`); mode, duration, seed and device are set per policy."""
    copies: int
    """Noisy copies per demonstration flight (paper: 100 -> 909 trajectories)."""
    episodes: int
    """Randomized episodes per Table III cell (and per cell of the fixed-wing simulator stage)."""
    experiment_episodes: int
    """Randomized episodes per cell of the beyond-the-paper experiments (the emergency stop flies a quarter)."""
    seeds: int = 3
    """Training seeds per policy (reproduce): Table III reports the mean and spread across them."""
    oracle_episodes: int = 64
    """Randomized drones the oracle's schedule is chosen on (validation draws, not the test draws)."""
    oracle_coarse: int = 4
    """The oracle's first grid step, control steps (then refined to every step around the best)."""
    unseen_durations_s: tuple[float, ...] = (1.8, 2.45, 3.0)
    """Durations never trained on (the generalization experiment), s."""
    ensemble_members: int = 8
    """Parameter sets drawn from the calibration's posterior that Table III is flown on (results.json:
    table3[T].ensemble)."""
    ensemble_episodes: int = 32
    """Randomized episodes per member and controller in the ensemble."""
    variant_durations_s: tuple[float, ...] = (2.0, 2.3, 2.6)
    """Durations the physics variants (ideal servo, tuned controller, no CoG shift) are flown at, s."""
    gif: bool = True
    """Render the side-view animation."""
    video_fps: int = 30
    """Frames per second of the side-by-side MP4 (1280x720) written into figures/; 0: none."""

    def __post_init__(self) -> None:
        check_ranges(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        pretrain=PretrainConfig(lr=3e-3, warmup_steps=2, batch_size=128, epochs=2),
        train=TrainConfig(num_envs=32, steps_per_env=12, minibatch_size=128, iterations=3, epochs=2,
                          critic_warmup_iterations=1, save_interval=1, eval_every=2, eval_episodes=4, stagger=False),
        copies=4, episodes=16, experiment_episodes=4, seeds=2, oracle_episodes=4, oracle_coarse=12,
        variant_durations_s=(2.3,), ensemble_members=2, ensemble_episodes=4, video_fps=10,
    ),
    # ~1-2 min of pretraining on 909 trajectories, onset windows weighted 11x so that the closed-loop base
    # opens the wings before B (learn/pretrain.py); ~1 min per PPO policy, which still learns the behaviour
    "default": Preset(
        pretrain=PretrainConfig(onset_weight=10.0),
        train=TrainConfig(num_envs=256, steps_per_env=24, minibatch_size=1536, iterations=60, epochs=5,
                          eval_every=10),
        copies=100, episodes=256, experiment_episodes=64,
    ),
    # paper appendix: AdamW lr 1e-5, batch 101 (one flight and its 100 copies, all windows), 1500 epochs;
    # PPO with 4096 envs, 12-step rollouts, minibatch 8192
    "paper": Preset(
        pretrain=PretrainConfig(lr=1e-5, lr_schedule="constant", warmup_steps=0, batch_unit="flight",
                                batch_size=1, epochs=1500, eval_every=25),
        train=TrainConfig(num_envs=4096, steps_per_env=12, minibatch_size=8192, iterations=1500,
                          init_std_residual=0.3),
        copies=100, episodes=1024, experiment_episodes=256, seeds=5, oracle_episodes=256, ensemble_members=16,
        ensemble_episodes=128,
    ),
}


def get_preset(name: str) -> Preset:
    """PRESETS[name]; a ConfigError naming the choices otherwise."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; use one of {', '.join(PRESETS)}")
    return PRESETS[name]


def train_config(preset: str, **overrides) -> TrainConfig:
    """The preset's TrainConfig with the given fields replaced (None values are ignored)."""
    return dataclasses.replace(get_preset(preset).train, **{k: v for k, v in overrides.items() if v is not None})
