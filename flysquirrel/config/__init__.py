"""Every frozen config of the package and the one preset table (smoke / default / paper).

    flight.py   the simulator: vehicle, servo, wing geometry, aerodynamics, control, trajectory, numerics
    task.py     the wing-control task (env): durations, randomization, wind, reward
    demos.py    the synthetic pilot and the demonstration augmentation
    learn.py    the Transformer-VAE, pretraining and PPO
    presets.py  the sizes of a run (PRESETS): one table for pretrain, train, evaluate and reproduce
"""

from flysquirrel.config import seeds  # noqa: F401  (config.seeds: the named seed streams)
from flysquirrel.config.demos import (
    DIFF_METHODS,
    AugmentConfig,
    PilotConfig,
)
from flysquirrel.config.flight import (
    INTEGRATORS,
    WING_LAYOUTS,
    AeroConfig,
    ControlConfig,
    FlightConfig,
    ServoConfig,
    SimConfig,
    TrajectoryConfig,
    VehicleConfig,
    WingGeometry,
    to_dict,
)
from flysquirrel.config.learn import (
    PretrainConfig,
    TrainConfig,
    TriggerConfig,
    VaeConfig,
)
from flysquirrel.config.presets import (
    PRESETS,
    Preset,
    PresetName,
    get_preset,
    train_config,
)
from flysquirrel.config.task import (
    REWARD_FORMS,
    EnvConfig,
    ManeuverConfig,
    RewardConfig,
)

__all__ = [
    "AeroConfig",
    "AugmentConfig",
    "ControlConfig",
    "DIFF_METHODS",
    "EnvConfig",
    "FlightConfig",
    "INTEGRATORS",
    "ManeuverConfig",
    "PRESETS",
    "PilotConfig",
    "Preset",
    "PresetName",
    "PretrainConfig",
    "REWARD_FORMS",
    "RewardConfig",
    "ServoConfig",
    "SimConfig",
    "TrainConfig",
    "TrajectoryConfig",
    "TriggerConfig",
    "VaeConfig",
    "VehicleConfig",
    "WING_LAYOUTS",
    "WingGeometry",
    "get_preset",
    "to_dict",
    "train_config",
]
