"""The whole wing controller as one ONNX graph for deployment: obs (N, 36) float32 -> action (N,).

The graph holds everything `WingPolicy.forward` computes (SPEC §7), the base's attention rewritten
batch-major for a smaller graph (`lean_base_mu`, checked against the policy's own forward):
    residual  a_t = clip(a_dec + c_aux tanh(mlp(norm(obs))), 0, 1), a_dec = clip(decoder(mu(obs)), 0, 1)
    naive     a_t = sigmoid(mlp(norm(obs)))
    base      a_t = clip(decoder(mu(obs)), 0, 1)   (a pretrained model.pt alone)
with obs = (s_{t-2}, s_{t-1}, s_t) flattened, oldest first, raw (the normalisations are inside).

Exporters (torch 2.13): 'dynamo' (torch.export + onnxscript, the supported one; ~10 s for the residual
policy on this CPU) or 'torchscript' (the legacy tracer, deprecated upstream, ~0.3 s). Both give the
same graph semantics here; every export is checked against torch with onnxruntime before the file is
renamed into place, so a file at `path` always passed the check.
"""

from __future__ import annotations

import copy
import logging
import math
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import atomic_path
from flysquirrel.learn.policy import OBS_DIM, WingPolicy, compose_naive, compose_residual
from flysquirrel.learn.vae import TransformerVae

ONNX_KIND = "flysquirrel.onnx/1"
INPUT_NAME, OUTPUT_NAME = "obs", "action"
EXPORTERS = ("dynamo", "torchscript")
DEFAULT_OPSET = 18


def lean_base_mu(base: TransformerVae, obs: Tensor) -> Tensor:
    """mu (N, d) of the base's encoder for raw obs (N, 36): the math of `TransformerVae._encode` in eval
    mode (post-norm layers, ReLU, no dropout; the last layer computes only the mu token), laid out
    batch-major with one batched matmul per attention, so the exported graph has ~110 nodes instead of
    ~200 (onnxruntime at batch 1: ~55 us instead of ~95 us here). The export check and the tests hold
    it to the policy's own forward."""
    d, heads = base.config.d_model, base.config.heads
    d_head = d // heads
    x = obs.reshape(-1, base.history, base.obs_dim)
    h = base.embed((x - base.state_mean) / base.state_std)  # (N, H, d)
    queries = torch.stack((base.mu_query, base.sigma_query)).unsqueeze(0).expand(x.shape[0], 2, d)
    tokens = torch.cat((queries, h), dim=1) + base.pe  # (N, L = 2 + H, d)
    length = tokens.shape[1]
    layers = base.encoder.layers
    for i, layer in enumerate(layers):
        xq = tokens[:, :1] if i == len(layers) - 1 else tokens  # (N, Lq, d)
        lq = xq.shape[1]
        w, b = layer.self_attn.in_proj_weight, layer.self_attn.in_proj_bias
        q = F.linear(xq, w[:d], b[:d]).reshape(-1, lq, heads, d_head).transpose(1, 2)  # (N, h, Lq, dh)
        k = F.linear(tokens, w[d : 2 * d], b[d : 2 * d]).reshape(-1, length, heads, d_head).permute(0, 2, 3, 1)
        v = F.linear(tokens, w[2 * d :], b[2 * d :]).reshape(-1, length, heads, d_head).transpose(1, 2)
        # softmax(q k^T / sqrt(d_head)) v per head, (N, h, Lq, dh) -> (N, Lq, d)
        att = (torch.softmax((q @ k) * (1.0 / math.sqrt(d_head)), dim=-1) @ v).transpose(1, 2).reshape(-1, lq, d)
        y = layer.norm1(xq + layer.self_attn.out_proj(att))
        tokens = layer.norm2(y + layer.linear2(F.relu(layer.linear1(y))))
    return tokens[:, 0]


class DeployedController(nn.Module):
    """obs (N, 36) -> a_t (N,) in [0, 1], for a WingPolicy or a base TransformerVae; eval mode, no grad.

    `forward` is the graph that is exported (the base through `lean_base_mu`); `reference` is the
    policy's own computation, what the rollouts fly, and what every export is checked against."""

    def __init__(self, policy: WingPolicy | TransformerVae) -> None:
        super().__init__()
        if not isinstance(policy, WingPolicy | TransformerVae):
            raise DataError(f"cannot export a {type(policy).__name__} to ONNX (the event-triggered generalist flies "
                            "from its policy.pt); pass a policy.pt of PPO training or a model.pt of pretraining")
        # a frozen copy: exporting from a live trainer must not switch its policy's mode or gradients
        self.policy = copy.deepcopy(policy)
        self.eval()
        self.requires_grad_(False)

    def forward(self, obs: Tensor) -> Tensor:
        p = self.policy
        if isinstance(p, TransformerVae):  # a base alone: clip(decoder(mu), 0, 1), as TransformerVae.act
            return p._decode(lean_base_mu(p, obs), train=False).clamp(0.0, 1.0)
        if p.base is None:
            return compose_naive(p.residual(obs))
        base_action = p.base._decode(lean_base_mu(p.base, obs), train=False).clamp(0.0, 1.0)
        return compose_residual(base_action, p.residual(obs), p.c_aux)

    def reference(self, obs: Tensor) -> Tensor:
        """The policy's own forward, (N, 36) -> (N,), no autograd."""
        with torch.inference_mode():
            if isinstance(self.policy, TransformerVae):
                return self.policy.act(obs.reshape(-1, self.policy.history, self.policy.obs_dim))
            return self.policy(obs)

    def describe(self) -> dict[str, str]:
        """Metadata stored in the ONNX file (strings)."""
        p = self.policy
        if isinstance(p, WingPolicy):
            return {"mode": p.mode, "c_aux": repr(p.c_aux), "duration_s": repr(p.duration_s)}
        return {"mode": "base", "c_aux": "None", "duration_s": "None"}

    def sample_observations(self, batch: int, *, seed: int = 0) -> Tensor:
        """(batch, 36) float32 around the policy's normalisation: mean + 2 std N(0, 1) (a wide spread, so
        that the clip and the squashing are exercised)."""
        p = self.policy
        if isinstance(p, WingPolicy):
            mean, std = p.obs_mean, p.obs_std + p.obs_eps
        else:
            mean, std = p.state_mean.repeat(p.history), p.state_std.repeat(p.history)
        gen = torch.Generator().manual_seed(seed)
        return (mean + 2.0 * std * torch.randn(batch, mean.numel(), generator=gen)).float()


def onnx_session(path: Path, *, threads: int = 1):
    """An onnxruntime CPU session with `threads` intra-op threads (1: the deployment case), sequential."""
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


def max_onnx_error(
    controller: DeployedController, path: Path, *, batches: Sequence[int] = (1, 7, 256), seed: int = 0
) -> float:
    """max |onnxruntime - policy's own forward| over random observations at each batch size."""
    session = onnx_session(path)
    err = 0.0
    for i, batch in enumerate(batches):
        obs = controller.sample_observations(batch, seed=seed + i)
        want = controller.reference(obs).numpy()
        got = session.run([OUTPUT_NAME], {INPUT_NAME: obs.numpy()})[0]
        if got.shape != want.shape:
            raise ConfigError(f"ONNX output has shape {got.shape} at batch {batch}, torch {want.shape}; exporter bug")
        err = max(err, float(np.max(np.abs(got.astype(np.float64) - want))))
    return err


def export_onnx(
    policy: WingPolicy | TransformerVae,
    path: Path,
    *,
    force: bool = False,
    exporter: str = "dynamo",
    opset: int = DEFAULT_OPSET,
    atol: float = 1e-5,
    check_batches: Sequence[int] = (1, 7, 256),
    seed: int = 0,
    source: str = "",
) -> dict:
    """Write the controller as ONNX at `path` (atomically; refuses an existing file unless force), after
    checking onnxruntime against torch to `atol` on random observations. Returns a summary dict."""
    path = Path(path)
    if exporter not in EXPORTERS:
        raise ConfigError(f"unknown exporter {exporter!r}; use one of {', '.join(EXPORTERS)}")
    if opset < 17:
        raise ConfigError(f"opset must be >= 17 (LayerNormalization), got {opset}")
    if path.is_dir():
        raise ConfigError(f"{path} is a folder; give a file name for --onnx, e.g. {path / 'policy.onnx'}")
    if path.exists() and not force:
        raise ConfigError(f"{path} already exists; pass --force to overwrite it or pick another --onnx")
    controller = DeployedController(policy)
    start = time.perf_counter()
    with atomic_path(path) as tmp:
        _export(controller, tmp, exporter=exporter, opset=opset)
        model = onnx.load(str(tmp))
        onnx.checker.check_model(model)
        meta = {"kind": ONNX_KIND, "exporter": exporter, "source": source, **controller.describe()}
        onnx.helper.set_model_props(model, meta)
        onnx.save(model, str(tmp))
        err = max_onnx_error(controller, tmp, batches=check_batches, seed=seed)
        if not err <= atol:
            other = next(e for e in EXPORTERS if e != exporter)
            raise ConfigError(
                f"ONNX output differs from torch by {err:.3g} > {atol:g}; nothing written. Try --exporter {other}"
            )
    return {
        "onnx": str(path),
        "exporter": exporter,
        "opset": opset,
        "mode": meta["mode"],
        "max_abs_err": err,
        "atol": atol,
        "check_batches": list(check_batches),
        "size_bytes": path.stat().st_size,
        "export_s": time.perf_counter() - start,
    }


def _export(controller: DeployedController, path: Path, *, exporter: str, opset: int) -> None:
    """torch.onnx.export with a dynamic batch axis on "obs" and "action"."""
    example = controller.sample_observations(8)  # not 1: a size-1 example would be specialised
    # the dynamo exporter logs missing torchvision ops and the tracer warns about Python-level shape use
    # (all shapes but the batch are static here): both are noise for this graph
    quiet = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = quiet.level
    quiet.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if exporter == "dynamo":
                program = torch.onnx.export(
                    controller,
                    (example,),
                    input_names=[INPUT_NAME],
                    output_names=[OUTPUT_NAME],
                    dynamic_shapes=({0: torch.export.Dim("batch")},),
                    opset_version=opset,
                    dynamo=True,
                    verbose=False,
                )
                program.save(str(path))
            else:
                torch.onnx.export(
                    controller,
                    (example,),
                    str(path),
                    input_names=[INPUT_NAME],
                    output_names=[OUTPUT_NAME],
                    dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
                    opset_version=opset,
                    dynamo=False,
                )
    finally:
        quiet.setLevel(level)


class OnnxPolicy:
    """A controller exported by `export_onnx`, flown with onnxruntime: `act((N, 3, 12)) -> (N,)` like a
    WingPolicy, so an .onnx file flies, evaluates and compares wherever a policy.pt does."""

    def __init__(self, path: Path, *, threads: int = 1) -> None:
        path = Path(path)
        if not path.is_file():
            raise DataError(f"{path}: no such ONNX file; run `flysquirrel export --onnx` or fix the path")
        try:
            meta = {p.key: p.value for p in onnx.load(str(path), load_external_data=False).metadata_props}
            self.session = onnx_session(path, threads=threads)
        except Exception as err:  # protobuf and onnxruntime raise many types; all mean "not our file"
            raise DataError(f"{path}: unreadable as ONNX ({type(err).__name__}); point to an export of "
                            "`flysquirrel export --onnx`") from None
        if meta.get("kind") != ONNX_KIND:
            kind = str(meta.get("kind"))[:60]
            raise DataError(f"{path}: not a flysquirrel controller export (kind {kind!r}, expected "
                            f"{ONNX_KIND!r}); export it with `flysquirrel export --onnx`")
        check_contract(self.session, path)
        self.path, self.mode = path, str(meta.get("mode"))[:40]
        try:
            duration = meta.get("duration_s", "None")
            self.duration_s = None if duration == "None" else float(duration)
        except ValueError:
            raise DataError(f"{path}: duration_s metadata {duration[:40]!r} is not a number; re-export it with "
                            "`flysquirrel export --onnx`") from None

    def act(self, windows: Tensor) -> Tensor:
        """(N, 3, 12) raw states -> a_t (N,) float32, on the CPU."""
        obs = windows.reshape(-1, OBS_DIM).to("cpu", torch.float32).numpy()
        (action,) = self.session.run([OUTPUT_NAME], {INPUT_NAME: obs})
        action = np.asarray(action)
        if action.size != obs.shape[0]:
            raise DataError(f"{self.path}: the model gave {action.size} actions for {obs.shape[0]} observations "
                            f"(output shape {action.shape[:4]}); export it with `flysquirrel export --onnx`")
        return torch.from_numpy(action.astype(np.float32, copy=False)).reshape(-1)


def check_contract(session, path: Path) -> None:
    """The controller contract of an export: one float input `obs` (batch, 36) and one float output `action`
    (batch,) or (batch, 1); a DataError naming what differs (dynamic batch sizes are names, not numbers)."""
    fix = "export the controller with `flysquirrel export --onnx`"
    ins, outs = session.get_inputs(), session.get_outputs()
    if [i.name for i in ins] != [INPUT_NAME] or [o.name for o in outs] != [OUTPUT_NAME]:
        names = ([i.name[:30] for i in ins[:4]], [o.name[:30] for o in outs[:4]])
        raise DataError(f"{path}: inputs {names[0]} and outputs {names[1]}, the controller contract is "
                        f"[{INPUT_NAME!r}] -> [{OUTPUT_NAME!r}]; {fix}")
    in_shape, out_shape = list(ins[0].shape), list(outs[0].shape)
    if len(in_shape) != 2 or in_shape[1] != OBS_DIM or isinstance(in_shape[0], int) and in_shape[0] != -1:
        raise DataError(f"{path}: input {INPUT_NAME!r} has shape {str(in_shape)[:60]}, the contract is (batch, "
                        f"{OBS_DIM}) with a dynamic batch; {fix}")
    if not (len(out_shape) == 1 or len(out_shape) == 2 and out_shape[1] == 1) or isinstance(out_shape[0], int):
        raise DataError(f"{path}: output {OUTPUT_NAME!r} has shape {str(out_shape)[:60]}, the contract is (batch,) "
                        f"with a dynamic batch; {fix}")
    for what, arg in (("input", ins[0]), ("output", outs[0])):
        if arg.type != "tensor(float)":
            raise DataError(f"{path}: {what} type {arg.type[:40]}, the contract is tensor(float); {fix}")

