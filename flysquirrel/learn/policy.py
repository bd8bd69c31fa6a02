"""The deployable wing controller: 3 stacked states -> wing command a_t in [0, 1] (paper §III-B, SPEC §8).

    residual  a_t = clip(a_dec + c_aux tanh(a_aux), 0, 1)   a_dec: the frozen Transformer-VAE base
    naive     a_t = sigmoid(a_aux)                           no base

a_aux is the deterministic output (the Gaussian's mean) of the PPO actor: an MLP on the observation
normalised with the running statistics learned during training. `WingPolicy` holds everything needed
at deployment (the base too), so one file flies, evaluates and exports to ONNX.

File ``policy.pt``: a plain dict readable with ``torch.load(weights_only=True)``:
{"kind": "flysquirrel.wingpolicy/1", "mode", "c_aux", "duration_s", "hidden_dims", "activation",
 "actor": {"mlp": state_dict, "obs_mean", "obs_std", "obs_eps"}, "base": the base's model.pt dict or None,
 "metrics": {...}, "state_dim", "history"}.
state_dim is 12 for the paper's task (absent in older files: 12) and 15 for the generalist (the maneuver's
reference appended to each state, tasks.family.MANEUVER_NAMES); the base always reads the first 12 of each state.
history: the states stacked per observation (absent in older files: the paper's 3); an env that stacks another
number refuses the policy (learn.task.check_layout).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from rsl_rl.modules import MLP
from torch import Tensor, nn

from flysquirrel import paper
from flysquirrel.errors import DataError
from flysquirrel.learn.trigger import KIND as TRIGGER_KIND
from flysquirrel.learn.trigger import trigger_from_dict
from flysquirrel.learn.vae import KIND as BASE_KIND
from flysquirrel.learn.vae import (
    TransformerVae,
    atomic_save,
    checkpoint_dict,
    frozen,
    model_from_checkpoint,
    read_torch_file,
)
from flysquirrel.tasks.brake import STATE_DIM

KIND = "flysquirrel.wingpolicy/1"
MODES = ("residual", "naive")
OBS_DIM = paper.HISTORY * STATE_DIM
"""The paper's observation width (3 x 12)."""


def compose_residual(base_action: Tensor, raw: Tensor, c_aux: float) -> Tensor:
    """a_t = clip(a_dec + c_aux tanh(a_aux), 0, 1) (paper eq. for the residual policy)."""
    return (base_action + c_aux * torch.tanh(raw)).clamp(0.0, 1.0)


def compose_naive(raw: Tensor) -> Tensor:
    """a_t = sigmoid(a_aux): the naive RL policy squashed into the wing range."""
    return torch.sigmoid(raw)


def build_actor_mlp(hidden_dims: Sequence[int], activation: str, obs_dim: int = OBS_DIM) -> nn.Module:
    """The actor's MLP, rsl_rl's own module (so a state_dict from training loads as is)."""
    return MLP(obs_dim, 1, list(hidden_dims), activation)


class WingPolicy(nn.Module):
    """obs (N, 3 state_dim) = (s_{t-2}, s_{t-1}, s_t) flattened, oldest first -> a_t (N,). Deterministic.
    state_dim: 12 (the paper's s_t) or 15 (with the maneuver's reference, the generalist's task)."""

    def __init__(
        self,
        *,
        mode: str,
        c_aux: float,
        mlp: nn.Module,
        obs_mean: Tensor,
        obs_std: Tensor,
        obs_eps: float,
        base: TransformerVae | None,
        duration_s: float | None = None,
        hidden_dims: Sequence[int] = (128, 64, 32),
        activation: str = "elu",
        state_dim: int = STATE_DIM,
        history: int = paper.HISTORY,
    ) -> None:
        super().__init__()
        if mode not in MODES:
            raise DataError(f"unknown policy mode {mode!r}; use residual or naive")
        if (mode == "residual") != (base is not None):
            raise DataError("a residual policy needs a base policy, a naive one has none")
        self.mode, self.c_aux, self.obs_eps = mode, float(c_aux), float(obs_eps)
        self.duration_s, self.hidden_dims, self.activation = duration_s, tuple(hidden_dims), activation
        if state_dim < STATE_DIM:
            raise DataError(f"state_dim {state_dim} < {STATE_DIM}: a state holds at least the paper's s_t")
        self.state_dim, self.history = int(state_dim), int(history)
        self.obs_dim = self.history * self.state_dim
        self.mlp = mlp
        self.base = base
        self.register_buffer("obs_mean", obs_mean.reshape(self.obs_dim).clone())
        self.register_buffer("obs_std", obs_std.reshape(self.obs_dim).clone())

    def residual(self, obs: Tensor) -> Tensor:
        """The actor's mean a_aux, (N,): rsl_rl's EmpiricalNormalization then the MLP."""
        return self.mlp((obs - self.obs_mean) / (self.obs_std + self.obs_eps)).reshape(-1)

    def forward(self, obs: Tensor) -> Tensor:
        raw = self.residual(obs)
        if self.base is None:
            return compose_naive(raw)
        frames = obs.reshape(-1, self.history, self.state_dim)[..., :STATE_DIM]  # the base reads the paper's s_t
        return compose_residual(self.base.action(frames), raw, self.c_aux)

    def act(self, windows: Tensor) -> Tensor:
        """(N, 3, state_dim) -> (N,), the interface `rollout.policy_wings` flies."""
        with torch.inference_mode():
            return self.forward(windows.reshape(-1, self.obs_dim))


def policy_dict(policy: WingPolicy, metrics: dict | None = None) -> dict:
    """The ``policy.pt`` content (plain types and tensors only)."""
    return {
        "kind": KIND,
        "mode": policy.mode,
        "c_aux": policy.c_aux,
        "duration_s": policy.duration_s,
        "hidden_dims": list(policy.hidden_dims),
        "activation": policy.activation,
        "actor": {
            "mlp": {k: v.detach().cpu().clone() for k, v in policy.mlp.state_dict().items()},
            "obs_mean": policy.obs_mean.detach().cpu().clone(),
            "obs_std": policy.obs_std.detach().cpu().clone(),
            "obs_eps": policy.obs_eps,
        },
        "base": checkpoint_dict(policy.base) if policy.base is not None else None,
        "metrics": dict(metrics or {}),
        "state_dim": policy.state_dim,
        "history": policy.history,
    }


def save_wing_policy(policy: WingPolicy, path: Path, *, metrics: dict | None = None) -> None:
    """Write ``policy.pt`` atomically."""
    atomic_save(policy_dict(policy, metrics), Path(path))


def wing_policy_from_dict(ckpt: object, path: Path) -> WingPolicy:
    fix = "point to a policy.pt written by `flysquirrel train`"
    if not isinstance(ckpt, dict) or ckpt.get("kind") != KIND:
        kind = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise DataError(f"{path}: not a wing-policy file (kind {kind!r}, expected {KIND!r}); {fix}")
    try:
        state_dim = int(ckpt.get("state_dim", STATE_DIM))
        history = int(ckpt.get("history", paper.HISTORY))
        mlp = build_actor_mlp(ckpt["hidden_dims"], ckpt["activation"], history * state_dim)
        mlp.load_state_dict(ckpt["actor"]["mlp"])
        base = model_from_checkpoint(ckpt["base"], path) if ckpt["base"] is not None else None
        policy = WingPolicy(
            mode=ckpt["mode"],
            c_aux=ckpt["c_aux"],
            mlp=mlp,
            obs_mean=ckpt["actor"]["obs_mean"],
            obs_std=ckpt["actor"]["obs_std"],
            obs_eps=ckpt["actor"]["obs_eps"],
            base=base,
            duration_s=ckpt.get("duration_s"),
            hidden_dims=ckpt["hidden_dims"],
            activation=ckpt["activation"],
            state_dim=state_dim,
            history=history,
        )
    except (KeyError, TypeError, RuntimeError, ValueError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise DataError(f"{path}: inconsistent wing-policy file ({first}); {fix}") from None
    return frozen(policy)


def load_wing_policy(path: Path) -> WingPolicy:
    """Load ``policy.pt`` for flying (eval mode, no grad, CPU)."""
    path = Path(path)
    ckpt = read_torch_file(
        path,
        missing="no such policy file; run `flysquirrel train` or fix the path",
        unreadable="unreadable as a torch file ({error}); point to a policy.pt from `flysquirrel train`",
    )
    return wing_policy_from_dict(ckpt, path)


def load_any_policy(path: Path):
    """A wing-policy file, a base-policy model.pt or a trigger policy (learn.trigger; all fly through `.act`), by
    the file's kind."""
    path = Path(path)
    ckpt = read_torch_file(
        path,
        missing="no such policy file; fix the path",
        unreadable="unreadable as a torch file ({error}); point to a policy.pt or a model.pt",
    )
    if isinstance(ckpt, dict) and ckpt.get("kind") == BASE_KIND:
        return frozen(model_from_checkpoint(ckpt, path))
    if isinstance(ckpt, dict) and ckpt.get("kind") == TRIGGER_KIND:
        return trigger_from_dict(ckpt, path)
    return wing_policy_from_dict(ckpt, path)
