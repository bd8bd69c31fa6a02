"""Transformer-VAE base policy (paper appendix; SPEC §7), an adaptation of ACTOR (Petrovich et al. 2021).

    encoder: [mu_q, sigma_q, E s_{t-2}, E s_{t-1}, E s_t] + PE -> TransformerEncoder -> tokens 0, 1
             = mu, log sigma^2
    sample:  z = mu + sigma eps (training), z = mu (use: RL, evaluation)
    decoder: one time query PE[0] attends to memory [z] -> TransformerDecoder -> Linear(d, 1) = a_t

E = Linear(12 -> d) on states normalised with the training split's mean/std, which live in the
model as buffers so callers pass raw states. Loss (ACTOR): MSE + kl_weight * KL, the KL summed over
batch and latent dims. Note what that sum implies: the KL's pull grows with the batch size, so
kl_weight 1e-6 is weak for 100 windows and strong for 60 000 (the paper's batch of one flight and
its 100 copies); see ``flysquirrel.learn.pretrain``.

Checkpoint ``model.pt``: a plain dict readable with ``torch.load(weights_only=True)``:
{"kind": "flysquirrel.vae/1", "config": VaeConfig fields, "state_dict", "norm": {mean, std, state_names,
history}, "metrics": {...}}.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Sequence
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flysquirrel import paper
from flysquirrel.config import VaeConfig
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import write_bytes
from flysquirrel.tasks.brake import STATE_DIM, STATE_NAMES

KIND = "flysquirrel.vae/1"
STD_FLOOR = 1e-2
"""Smallest per-column std used for input normalisation: a column nearly constant in the demos (e.g.
gravity_b y in planar flight) must not turn a small deviation at RL time into a huge input."""


def sinusoidal_encoding(length: int, d_model: int) -> Tensor:
    """(length, d): PE[p, 2i] = sin(p / 10000^(2i/d)), PE[p, 2i+1] = cos(p / 10000^(2i/d)) (as ACTOR)."""
    pos = torch.arange(length, dtype=torch.float64)[:, None]
    inv_freq = torch.exp(torch.arange(0, d_model, 2, dtype=torch.float64) * (-math.log(10000.0) / d_model))
    pe = torch.zeros(length, d_model, dtype=torch.float64)
    pe[:, 0::2] = torch.sin(pos * inv_freq)
    pe[:, 1::2] = torch.cos(pos * inv_freq)[:, : d_model // 2]
    return pe.float()


def kl_divergence(mu: Tensor, logvar: Tensor) -> Tensor:
    """KL(N(mu, sigma^2) || N(0, I)) = -1/2 sum(1 + log sigma^2 - mu^2 - sigma^2), summed over batch and
    latent dims (ACTOR)."""
    return -0.5 * torch.sum(1.0 + logvar - mu.pow(2) - logvar.exp())


def vae_loss(
    out: dict[str, Tensor],
    action: Tensor,
    *,
    kl_weight: float,
    weight: Tensor | None = None,
    kl_reduction: str = "sum",
) -> tuple[Tensor, Tensor, Tensor]:
    """(loss, mse, kl) with loss = mse + kl_weight * KL.

    mse = sum_i w_i (a_hat_i - a_i)^2 / sum_i w_i (plain mean without `weight`, (B,) >= 0); KL summed
    over batch and latent dims (kl_reduction 'sum', ACTOR) or averaged over the batch ('mean': the same
    pull per window whatever the batch size). The returned kl is always the batch sum.
    """
    err = (out["action"] - action) ** 2
    mse = err.mean() if weight is None else (weight * err).sum() / weight.sum()
    kl = kl_divergence(out["mu"], out["logvar"])
    if kl_reduction not in ("sum", "mean"):
        raise ConfigError(f"kl_reduction must be 'sum' or 'mean', got {kl_reduction!r}")
    scale = 1.0 if kl_reduction == "sum" else 1.0 / action.shape[0]
    return mse + kl_weight * scale * kl, mse, kl


class TransformerVae(nn.Module):
    """Windows of raw states (B, history, 12) -> action a_t (B,)."""

    def __init__(self, config: VaeConfig = VaeConfig(), *, obs_dim: int = STATE_DIM, history: int = paper.HISTORY):
        super().__init__()
        self.config = config
        self.obs_dim, self.history = obs_dim, history
        d = config.d_model
        self.embed = nn.Linear(obs_dim, d)
        self.mu_query = nn.Parameter(torch.randn(d))
        self.sigma_query = nn.Parameter(torch.randn(d))
        self.dropout = nn.Dropout(config.dropout)
        enc_layer = nn.TransformerEncoderLayer(
            d, config.heads, config.ff, config.dropout, activation="relu", batch_first=True
        )
        self.encoder = nn.TransformerEncoder(enc_layer, config.layers, enable_nested_tensor=False)
        dec_layer = nn.TransformerDecoderLayer(
            d, config.heads, config.ff, config.dropout, activation="relu", batch_first=True
        )
        self.decoder = nn.TransformerDecoder(dec_layer, config.layers)
        self.head = nn.Linear(d, 1)
        self.register_buffer("pe", sinusoidal_encoding(2 + history, d), persistent=False)
        self.register_buffer("state_mean", torch.zeros(obs_dim))
        self.register_buffer("state_std", torch.ones(obs_dim))

    def set_normalization(self, mean: Tensor, std: Tensor) -> None:
        """Store the training split's per-column state mean/std (std floored at STD_FLOOR)."""
        self.state_mean.copy_(mean)
        self.state_std.copy_(std.clamp_min(STD_FLOOR))

    def encode(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Raw windows (B, H, obs) -> mu, logvar (B, latent); dropout when training."""
        return self._encode(x, train=self.training, outputs=2)

    def decode(self, z: Tensor) -> Tensor:
        """z (B, latent) -> action (B,): the time query PE[0] attends to the one-token memory [z]."""
        return self._decode(z, train=self.training)

    def forward(self, x: Tensor) -> dict[str, Tensor]:
        mu, logvar = self.encode(x)
        # reparameterisation: z = mu + sigma eps, sigma = exp(log sigma^2 / 2); z = mu outside training
        z = mu + torch.exp(0.5 * logvar) * torch.randn_like(mu) if self.training else mu
        return {"action": self.decode(z), "mu": mu, "logvar": logvar}

    def action(self, x: Tensor) -> Tensor:
        """Deterministic base action clip(decoder(mu), 0, 1), (B, H, obs) -> (B,), no dropout whatever mode
        the module is in; the last encoder layer computes only the mu token. Traceable (export)."""
        return self._decode(self._encode(x, train=False, outputs=1)[0], train=False).clamp(0.0, 1.0)

    def act(self, x: Tensor) -> Tensor:
        """`action` without autograd (inference mode): what flies the drone."""
        with torch.inference_mode():
            return self.action(x)

    # The computation of torch.nn.TransformerEncoder/DecoderLayer (post-norm, ReLU, dropout on attention
    # weights, after attention, inside and after the feed-forward), written out token-major (L, B, d) so
    # that it is cheap for windows this short: PyTorch's attention spends most of its time in softmaxes
    # and bmms over rows of 5. The modules hold the parameters; `reference_forward` runs them, and the
    # tests check both routes agree.

    def _encode(self, x: Tensor, *, train: bool, outputs: int) -> tuple[Tensor, ...]:
        """Encoder outputs at the first `outputs` tokens (1: mu; 2: mu, logvar), each (B, d)."""
        if x.shape[1:] != (self.history, self.obs_dim):
            raise ValueError(f"expected windows (B, {self.history}, {self.obs_dim}), got {tuple(x.shape)}")
        p = self.config.dropout if train else 0.0
        d, heads, n = self.config.d_model, self.config.heads, x.shape[0]
        h = self.embed(((x - self.state_mean) / self.state_std).transpose(0, 1))  # (H, B, d)
        tokens = torch.cat((self.mu_query.expand(1, n, d), self.sigma_query.expand(1, n, d), h))
        tokens = F.dropout(tokens + self.pe[:, None], p, train)  # (L = 2 + H, B, d)
        # head_sum (d, heads) adds q_i k_i over each head's d/heads dims, scaled by 1/sqrt(d/heads);
        # head_spread (heads, d) copies a head's weight back onto its dims
        eye = torch.eye(heads, dtype=x.dtype, device=x.device)
        head_spread = torch.repeat_interleave(eye, d // heads, dim=1)
        head_sum = head_spread.T / math.sqrt(d // heads)
        layers = self.encoder.layers
        for i, layer in enumerate(layers):
            w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
            # the last layer computes only the tokens that are used: (Lq, B, d)
            xq = tokens[:outputs] if i == len(layers) - 1 else tokens
            q = F.linear(xq, w[:d], b[:d])
            k, v = F.linear(tokens, w[d : 2 * d], b[d : 2 * d]), F.linear(tokens, w[2 * d :], b[2 * d :])
            # scores[m] = q . k_m / sqrt(d_head) per head, (L, Lq * B, heads); softmax over the keys m
            scores = torch.stack([(q * k[m]).view(-1, d) @ head_sum for m in range(len(k))])
            weights = F.dropout(torch.softmax(scores, dim=0), p, train)
            att = (weights[0] @ head_spread).view_as(q) * v[0]  # sum_m weight_m v_m, (Lq, B, d)
            for m in range(1, len(k)):
                att.addcmul_((weights[m] @ head_spread).view_as(q), v[m])
            y = layer.norm1(F.dropout(layer.self_attn.out_proj(att), p, train).add_(xq))
            ff = layer.linear2(F.dropout(F.relu(layer.linear1(y), inplace=True), p, train))
            tokens = layer.norm2(F.dropout(ff, p, train).add_(y))
        return tuple(tokens[:outputs])

    def _decode(self, z: Tensor, *, train: bool) -> Tensor:
        """With one query and one memory token every attention weight is exactly 1 (dropout makes it 0 or
        1/(1-p) per head), so each attention is out_proj(weight * (W_v x + b_v))."""
        p = self.config.dropout if train else 0.0
        d, heads = self.config.d_model, self.config.heads

        def attend(layer_attn: nn.MultiheadAttention, value: Tensor) -> Tensor:
            v = F.linear(value, layer_attn.in_proj_weight[2 * d :], layer_attn.in_proj_bias[2 * d :])
            if train and p > 0:  # dropout of the (single) attention weight of each head
                keep = F.dropout(v.new_ones(v.shape[0], heads), p, True)
                v = v * torch.repeat_interleave(keep, d // heads, dim=1)
            return layer_attn.out_proj(v)

        y = F.dropout(self.pe[:1].expand(z.shape[0], d), p, train)  # the time query PE[0], (B, d)
        for layer in self.decoder.layers:
            y = layer.norm1(y + F.dropout(attend(layer.self_attn, y), p, train))
            y = layer.norm2(y + F.dropout(attend(layer.multihead_attn, z), p, train))
            ff = layer.linear2(F.dropout(F.relu(layer.linear1(y)), p, train))
            y = layer.norm3(y + F.dropout(ff, p, train))
        return self.head(y).reshape(-1)

    def reference_forward(self, x: Tensor) -> Tensor:
        """Action at z = mu through the torch.nn modules themselves (batch-first), in the module's mode
        (tests: equals `forward` in eval mode)."""
        h = self.embed((x - self.state_mean) / self.state_std)  # (B, H, d)
        queries = torch.stack((self.mu_query, self.sigma_query)).expand(x.shape[0], 2, -1)  # (B, 2, d)
        mu = self.encoder(self.dropout(torch.cat((queries, h), dim=1) + self.pe))[:, 0]  # (B, d)
        query = self.dropout(self.pe[:1].expand(x.shape[0], 1, -1))  # (B, 1, d)
        return self.head(self.decoder(query, mu[:, None])).reshape(-1)


def atomic_save(obj: object, path: Path) -> None:
    """torch.save into memory, then one atomic write (io.write_bytes): a reader never sees half a file, and a
    full disk is a one-line DiskFullError instead of torch's zip-writer traceback."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes(Path(path), buffer.getvalue())


def checkpoint_dict(model: TransformerVae, metrics: dict | None = None) -> dict:
    """The ``model.pt`` content: plain dicts, tensors, numbers and strings (weights_only loadable)."""
    return {
        "kind": KIND,
        "config": dataclasses.asdict(model.config),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
        "norm": {
            "mean": model.state_mean.tolist(),
            "std": model.state_std.tolist(),
            "state_names": list(STATE_NAMES),
            "history": model.history,
        },
        "metrics": dict(metrics or {}),
    }


def save_base_policy(model: TransformerVae, path: Path, *, metrics: dict | None = None) -> None:
    """Write ``model.pt`` atomically."""
    atomic_save(checkpoint_dict(model, metrics), path)


def model_from_checkpoint(ckpt: object, path: Path) -> TransformerVae:
    """Rebuild the model from a loaded ``model.pt`` dict; DataError (naming ``path``) if it is not one."""
    fix = "point to a model.pt written by `flysquirrel pretrain`"
    if not isinstance(ckpt, dict) or ckpt.get("kind") != KIND:
        kind = ckpt.get("kind") if isinstance(ckpt, dict) else type(ckpt).__name__
        raise DataError(f"{path}: not a base-policy checkpoint (kind {kind!r}, expected {KIND!r}); {fix}")
    norm = ckpt.get("norm", {})
    names = list(norm.get("state_names", []))
    history = norm.get("history")
    if names != list(STATE_NAMES) or not isinstance(history, int) or history < 1:
        raise DataError(
            f"{path}: observation mismatch (checkpoint has {len(names)} states x history {history}, "
            f"this code expects the {STATE_DIM} states of tasks.brake.STATE_NAMES x history >= 1); retrain with "
            "`flysquirrel pretrain`"
        )
    try:
        config = VaeConfig(**ckpt["config"])
        model = TransformerVae(config, history=history)  # the file's history: its one source
        model.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, RuntimeError, ConfigError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise DataError(f"{path}: inconsistent base-policy checkpoint ({first}); {fix}") from None
    return model


def read_torch_file(path: Path, *, missing: str, unreadable: str, allow: Sequence[type] = (),
                    map_location: str = "cpu") -> object:
    """torch.load(weights_only=True): tensors, plain containers and the classes of `allow` only, so a crafted
    file cannot run code. A DataError naming `path` when the file is missing ("{path}: {missing}") or not
    such a torch file ("{path}: {unreadable} ({error type}); ...")."""
    try:
        with torch.serialization.safe_globals(list(allow)):
            return torch.load(path, map_location=map_location, weights_only=True)
    except FileNotFoundError:
        raise DataError(f"{path}: {missing}") from None
    except IsADirectoryError:
        raise DataError(f"{path}: a folder, not a torch file; {missing.split('; ', 1)[-1]}") from None
    except Exception as err:  # unpickling errors have many types; all mean "not our file"
        raise DataError(f"{path}: {unreadable.format(error=type(err).__name__)}") from None


def load_base_policy(path: Path) -> TransformerVae:
    """Load ``model.pt`` frozen for RL: eval mode, requires_grad False, on the CPU."""
    path = Path(path)
    ckpt = read_torch_file(
        path,
        missing="no such base-policy file; run `flysquirrel pretrain` or fix the path",
        unreadable="unreadable as a torch checkpoint ({error}); point to a model.pt written by `flysquirrel pretrain`",
    )
    return frozen(model_from_checkpoint(ckpt, path))


def frozen(model: nn.Module) -> nn.Module:
    """Eval mode (no dropout) and no gradients: how a loaded policy flies."""
    model.eval()
    model.requires_grad_(False)
    return model
