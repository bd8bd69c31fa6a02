"""The Transformer-VAE base policy, its pretraining and PPO (learn/): sizes and optimisation settings.

The presets that size a run (smoke / default / paper) are in `flysquirrel.config.presets`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal

import tyro

from flysquirrel import paper
from flysquirrel.config.ranges import RANGES, check_ranges
from flysquirrel.errors import ConfigError


@dataclass(frozen=True)
class VaeConfig:
    """Model size (paper appendix: latent 32, feed-forward 128, 8 heads, 2 layers, ReLU)."""

    d_model: int = 32
    """Token width of encoder and decoder (ACTOR latent_dim; paper: 32)."""
    ff: int = 128
    """Hidden width of each transformer feed-forward block (paper: 128)."""
    heads: int = 8
    """Attention heads (paper: 8); must divide d_model."""
    layers: int = 2
    """Layers in the encoder and, separately, in the decoder (paper: 2)."""
    dropout: float = 0.1
    """Dropout in attention, feed-forward and positional encoding (ACTOR default 0.1)."""
    latent: int = 32
    """Size of z (paper: 32). ACTOR reads mu and log sigma^2 straight off encoder tokens: = d_model."""
    kl_weight: float = 1e-6
    """Weight of the KL term, summed over batch and latent dims as in ACTOR (paper: 1e-6)."""

    def __post_init__(self) -> None:
        for name in ("d_model", "ff", "heads", "layers", "latent"):
            if getattr(self, name) < 1:
                raise ConfigError(f"vae.{name} must be >= 1, got {getattr(self, name)}")
        if self.d_model % self.heads:
            raise ConfigError(f"vae.heads ({self.heads}) must divide vae.d_model ({self.d_model})")
        if self.latent != self.d_model:
            raise ConfigError(
                f"vae.latent ({self.latent}) must equal vae.d_model ({self.d_model}): "
                "mu and log sigma^2 are encoder tokens (ACTOR)"
            )
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"vae.dropout must be in [0, 1), got {self.dropout}")
        if self.kl_weight < 0:
            raise ConfigError(f"vae.kl_weight must be >= 0, got {self.kl_weight}")
        check_ranges(self)


@dataclass(frozen=True)
class PretrainConfig:
    """Optimisation of the base policy (defaults: the `default` preset; `config.presets` for the others)."""

    lr: float = 3e-3
    """Peak AdamW learning rate (paper: 1e-5, constant)."""
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    """'constant' (paper) or a linear warm-up over `warmup_steps` then cosine decay to lr * lr_final_ratio."""
    warmup_steps: int = 100
    """Optimisation steps of linear warm-up (cosine schedule only)."""
    lr_final_ratio: float = 0.02
    """Learning rate at the last step as a fraction of `lr` (cosine schedule only)."""
    batch_unit: Literal["window", "flight"] = "window"
    """What `batch_size` counts: windows, or whole original flights with all their copies (paper)."""
    batch_size: int = 128
    """Windows (or flights, see batch_unit) per optimisation step (paper: 1 flight = 101 trajectories).
    With the KL summed over the batch this also sets the KL's strength: see the module docstring."""
    epochs: int = 2
    """Passes over the training windows (paper: 1500)."""
    weight_decay: float = 0.01
    """AdamW decoupled weight decay (PyTorch's default; the paper does not say)."""
    val_per_duration: int = 1
    """Whole original flights per reference duration held out for validation, with all their copies."""
    seed: int = 0
    """Seeds the weights, the flight split, the data order, dropout and z noise."""
    eval_every: int = 1
    """Epochs between validations; each also writes metrics, TensorBoard and the resume checkpoint."""
    target_val_mse: float | None = None
    """Stop after the first validation at or below this MSE (None: run all epochs)."""
    kl_reduction: Literal["sum", "mean"] = "sum"
    """KL summed over the batch ('sum', ACTOR and the paper: its strength grows with batch_size) or
    averaged over it ('mean': the same 1e-6 per window at any batch size)."""
    prev_action_noise: float = 0.0
    """Std of Gaussian noise added (then clipped to [0, 1]) to the a_{t-1} entry of each state of a training
    window (validation stays clean). Against the copycat problem of behaviour cloning with the previous
    action as input: with a clean a_{t-1} the cheapest fit is a_t ~ a_{t-1}, which closed loop (a_{t-1} =
    the policy's own 0) holds the wings folded until a late, strong cue. Perturbing it (DART-like input
    noise) makes the model read the onset from the flight state and pull a wrong a_{t-1} back."""
    onset_weight: float = 0.0
    """Extra loss weight of windows whose action changes, |a_t - a_{t-1}| > onset_threshold: each weighs
    1 + onset_weight (the rest 1), the MSE being the weighted mean. The onset is a few percent of the
    windows; weighting them makes its timing matter as much as the long constant stretches."""
    onset_threshold: float = 1e-4
    """|a_t - a_{t-1}| above which a window counts as changing (see onset_weight)."""
    model: VaeConfig = field(default_factory=VaeConfig)
    """Transformer-VAE sizes and KL weight."""

    def __post_init__(self) -> None:
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError(f"pretrain.lr must be > 0, got {self.lr}")
        for name in ("batch_size", "epochs", "eval_every"):
            if getattr(self, name) < 1:
                raise ConfigError(f"pretrain.{name} must be >= 1, got {getattr(self, name)}")
        if self.warmup_steps < 0 or self.val_per_duration < 0 or self.weight_decay < 0:
            raise ConfigError("pretrain.warmup_steps, val_per_duration and weight_decay must be >= 0")
        if not 0 <= self.lr_final_ratio <= 1:
            raise ConfigError(f"pretrain.lr_final_ratio must be in [0, 1], got {self.lr_final_ratio}")
        if self.prev_action_noise < 0 or self.onset_weight < 0 or self.onset_threshold < 0:
            raise ConfigError("pretrain.prev_action_noise, onset_weight and onset_threshold must be >= 0")
        if self.kl_reduction not in ("sum", "mean"):
            raise ConfigError(f"pretrain.kl_reduction {self.kl_reduction!r} unknown; use 'sum' or 'mean'")
        if self.batch_unit not in ("window", "flight") or self.lr_schedule not in ("constant", "cosine"):
            raise ConfigError(
                f"pretrain.batch_unit {self.batch_unit!r} or lr_schedule {self.lr_schedule!r} "
                "unknown; use 'window'/'flight' and 'constant'/'cosine'"
            )
        check_ranges(self)


TASKS = ("brake", "family")
"""The task names (flysquirrel/tasks: brake.py the paper's, family.py the maneuver family's)."""
OLD_TASK_NAMES = {"paper": "brake", "generalist": "family"}
"""Earlier spellings of the task names, still accepted (`TrainConfig.task_name` maps them)."""
GENERALIST_C_AUX = 1.0
"""The generalist's residual scale: the paper's largest (2.6 s), so the residual can override the base anywhere
(the base was cloned from 2.0-2.6 s, +70 deg flights only)."""


@dataclass(frozen=True)
class TrainConfig:
    """One policy for one reference duration (or for the maneuver family). Defaults are the paper's (appendix /
    §III-B)."""

    mode: str = "residual"
    """'residual' (PPO on top of the frozen base) or 'naive' (PPO alone, a = sigmoid(a_aux))."""
    task: Literal["brake", "family", "paper", "generalist"] = "paper"
    """'brake' (the default, spelled 'paper' so that recorded configs and results.json stay as they were): the
    paper's task, the reference of duration_s (one policy per duration). 'family': one policy for
    the maneuver family of config.task.ManeuverConfig (T 1.8-3.0 s, peak pitch 50-80 deg, braking gusts, mass
    +-10 %, servo speed +-30 %; docs/generalist.md), validated on a fixed set of maneuver draws; duration_s is not used.
    The earlier spellings 'paper' and 'generalist' are accepted (OLD_TASK_NAMES)."""
    duration_s: Annotated[float, tyro.conf.arg(aliases=("--duration",))] = 2.3
    """Reference duration T, s (one policy per duration, as the paper); flag --duration as everywhere."""
    num_envs: int = 4096
    """Parallel drones (paper: 4096)."""
    steps_per_env: int = 12
    """Rollout length per iteration, control steps (paper: 12 = 0.05 s at 240 Hz)."""
    iterations: int = 500
    """PPO iterations."""
    minibatch_size: int = 8192
    """Samples per minibatch (paper: 8192); num_envs * steps_per_env must be a multiple."""
    epochs: int = 8
    """Passes over each rollout (rl_games' mini-epochs: 8)."""
    learning_rate: float = 1e-3
    """Initial Adam learning rate, adapted to desired_kl (rl_games default 1e-3)."""
    desired_kl: float = 0.016
    """Target KL of rsl_rl's adaptive learning-rate schedule (rl_games default 0.016)."""
    value_loss_coef: float = 2.0
    """Weight of the value loss (rl_games default 2)."""
    gamma: float = 0.99
    """Discount per control step; the dense telescoped reward carries the credit to early steps."""
    lam: float = 0.95
    """GAE lambda."""
    clip_param: float = 0.2
    entropy_coef: float = 0.0
    """Entropy bonus (0: the residual's exploration is its std alone)."""
    hidden_dims: tuple[int, ...] = (128, 64, 32)
    """Actor and critic MLPs (paper: [128, 64, 32])."""
    activation: str = "elu"
    init_std: float | None = None
    """Initial std of a_aux for either mode; None: init_std_residual or init_std_naive."""
    init_std_residual: float = 0.05
    """A residual's initial std when init_std is None. The paper's 0.3 (preset `paper`) costs ~34x the available
    gain in action-rate penalty and drifts the mean to the clip limits; 0.05 was the one setting of the
    ablation that improved on the base (docs/ablation.md)."""
    init_std_naive: float = 1.0
    """A naive policy's initial std when init_std is None."""
    exploration_noise: Literal["white", "ar1", "pink"] = "white"
    """The exploration noise's spectrum (learn.ppo): white (i.i.d., rsl_rl's), ar1 (correlation time
    noise_correlation_steps) or pink (1/f); the per-step marginal is the policy's Gaussian in every case."""
    noise_correlation_steps: float = 24.0
    """AR(1) correlation time of the exploration noise, control steps (24 = 0.1 s)."""
    penalty_on: Literal["executed", "mean"] = "executed"
    """Which action the action-rate penalty sees during training: the executed (sampled) one, as the paper,
    or the policy's deterministic one (exploration noise then costs no penalty; evaluation is unchanged)."""
    c_aux: float | None = None
    """Residual scale; None: the paper's 0.75 / 0.75 / 1.0 for 2.0 / 2.3 / 2.6 s, 1.0 for the generalist."""
    critic_warmup_iterations: int = 10
    """First iterations in which only the critic learns."""
    value_normalization: bool = True
    randomize_coefs: bool = True
    """Lift/drag coefficient randomization during training (paper: on)."""
    stagger: bool = True
    """Desynchronize the episodes once before training (see learn.task.WingTaskEnv.stagger)."""
    max_episode_steps: int | None = None
    """Time-out in control steps, shorter than the reference (None: episodes end with the reference, a true
    terminal). A timed-out step is bootstrapped with V(final observation) (learn.ppo.WingPPO)."""
    save_interval: int = 10
    """Checkpoint every this many iterations (and at the end)."""
    eval_every: int = 25
    """Score the deterministic policy on a fixed validation set of lift/drag draws every this many iterations
    and before the first (iteration 0: the base alone for a residual); 0: never."""
    eval_episodes: int = 64
    """Validation drones (draws seeded by seed + 10000: disjoint from the training and the test draws)."""
    select_best: bool = True
    """policy.pt is the best validated snapshot, iteration 0 included (so a residual never ends below its base
    on the validation draws); False: the last iterate, as the paper (policy_last.pt is always written)."""
    seed: int = 0
    device: str = "cpu"
    """'cpu' or 'cuda' (or 'cuda:K'); the simulator and PPO run there."""

    def __post_init__(self) -> None:
        if self.mode not in ("residual", "naive"):
            raise ConfigError(f"unknown mode {self.mode!r}; use --mode residual or --mode naive")
        if self.task_name not in TASKS:
            raise ConfigError(f"unknown task {self.task!r}; use --task brake or --task family")
        lo, hi, _ = RANGES["TrainConfig.duration_s"]
        if not lo <= self.duration_s <= hi:
            raise ConfigError(f"duration {self.duration_s} s is outside {lo:g}..{hi:g} s; the paper's are 2.0, 2.3, "
                              "2.6")
        if (self.c_aux is None and round(self.duration_s, 3) not in paper.C_AUX and self.mode == "residual"
                and self.task_name == "brake"):
            raise ConfigError(
                f"duration {self.duration_s} s has no paper c_aux (2.0, 2.3, 2.6 have); pass --c-aux VALUE"
            )
        if self.eval_every < 0 or self.eval_episodes < 1:
            raise ConfigError(f"train.eval_every must be >= 0 and eval_episodes >= 1, got {self.eval_every}, "
                              f"{self.eval_episodes}")
        for name in ("num_envs", "steps_per_env", "iterations", "minibatch_size", "epochs", "save_interval"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        if (self.num_envs * self.steps_per_env) % self.minibatch_size:
            raise ConfigError(
                f"num_envs * steps_per_env = {self.num_envs * self.steps_per_env} is not a multiple of "
                f"minibatch_size {self.minibatch_size}; change one of them"
            )
        if self.max_episode_steps is not None and self.max_episode_steps < 1:
            raise ConfigError(f"train.max_episode_steps must be >= 1 or None, got {self.max_episode_steps}")
        if not (0 < self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ConfigError(f"need 0 < gamma <= 1 and 0 <= lam <= 1, got {self.gamma}, {self.lam}")
        check_ranges(self)

    @property
    def task_name(self) -> str:
        """The task's name, 'brake' or 'family', whichever spelling `task` has."""
        return OLD_TASK_NAMES.get(self.task, self.task)

    @property
    def resolved_c_aux(self) -> float:
        if self.c_aux is not None:
            return self.c_aux
        if self.task_name == "family":
            return GENERALIST_C_AUX
        return paper.C_AUX.get(round(self.duration_s, 3), 0.75)

    @property
    def resolved_init_std(self) -> float:
        if self.init_std is not None:
            return self.init_std
        return self.init_std_residual if self.mode == "residual" else self.init_std_naive


@dataclass(frozen=True)
class TriggerConfig:
    """The event-triggered generalist (`flysquirrel train --task generalist --method trigger`, learn/trigger.py):
    a learned opening threshold on t - t_B from the reference and the measured state, fitted by CMA-ES on the
    exact returns of `episodes` training maneuvers (seed) and kept only if it beats the best fixed schedule on
    `validation_episodes` other maneuvers (seed + 10000)."""

    episodes: int = 1024
    """Training maneuvers; each is flown once folded and once per opening step of the window (~90 each)."""
    validation_episodes: int = 256
    """Validation maneuvers (seed + 10000), flown the same way."""
    window_s: tuple[float, float] = (-0.30, 0.05)
    """Range of the opening threshold on t - t_B, s (the per-maneuver oracle opens within -0.25..-0.03 s)."""
    generations: int = 100
    """CMA-ES generations."""
    popsize: int = 24
    """CMA-ES population per generation."""
    seed: int = 0
    """Seed of the training maneuvers (validation: seed + 10000) and of CMA-ES."""

    def __post_init__(self) -> None:
        if self.episodes < 16 or self.validation_episodes < 16:
            raise ConfigError(f"trigger.episodes and trigger.validation_episodes must be >= 16, got "
                              f"{self.episodes}, {self.validation_episodes}")
        lo, hi = self.window_s
        if not (-1.0 <= lo < hi <= 0.5):
            raise ConfigError(f"trigger.window_s {self.window_s} must satisfy -1 <= lo < hi <= 0.5 (s relative to B)")
        if self.generations < 1 or self.popsize < 4:
            raise ConfigError(f"trigger.generations must be >= 1 and trigger.popsize >= 4, got "
                              f"{self.generations}, {self.popsize}")
        check_ranges(self)
