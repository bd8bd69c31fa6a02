"""Supervised pretraining of the Transformer-VAE base policy on demonstration windows (paper appendix,
SPEC §7).

One loop: per epoch, shuffled batches -> loss = MSE + kl_weight * KL -> AdamW step; every `eval_every`
epochs the validation MSE of the deterministic policy (z = mu, output clipped to [0, 1]: what RL will
use) on held-out whole flights, a metrics.csv row, TensorBoard scalars and an atomic resume checkpoint.

Run folder:
    config.json     PretrainConfig (+ VaeConfig), data path and sha256, the flight split
    metrics.csv     one row per evaluation
    tb/             TensorBoard events
    checkpoint.pt   resume state: weights, optimizer, epoch, step, torch RNG, best so far
    model.pt        the best-validation base policy (`flysquirrel.learn.vae.load_base_policy`)

Reproducibility: weights are initialised after torch.manual_seed(seed); epoch e shuffles with its own
generator seeded by (seed, e); dropout and the reparameterisation noise draw from the global torch RNG,
whose state the checkpoint carries, so a resumed run equals an uninterrupted one (same thread count).

Batch size sets the KL's strength. Loss = mean MSE + kl_weight * KL summed over the batch (ACTOR)
= mean MSE + (kl_weight * B) * mean KL per window, so each nat z carries about a window costs
1e-6 * B: ~0.06 for the paper's batch (one flight and its 100 copies, ~60 000 windows), 1.3e-4 for
128. Measured on the synthetic 909-trajectory set (validation MSE on 3 held-out flights, 1M windows
seen): B = 1024 -> 3.9e-3, 256 -> 2.1e-3, 128 -> 1.3e-4 (a noise-free copy of a_{t-1} reaches the
precision only once it is cheap). The paper preset, emulated with 2 copies per flight and kl_weight
scaled to the same 1e-6 * 60 000 per window, creeps to 1.2e-3 over its 9000 steps at lr 1e-5; the
default preset (B = 128, lr 3e-3 cosine, 2 epochs) reaches 2.2e-4 in 90 s on one core.

Closed-loop onset (the copycat problem). The policy sees its own a_{t-1}; 94 % of the windows have
a_t = a_{t-1}, so plain MSE is met mostly by copying it, and the onset (a_t > a_{t-1} = 0 while the
wings are folded) is learned weakly: flown closed loop (`flysquirrel fly --wings policy:...`) the
unweighted default opened the wings (first a >= 0.5) +0.039 / +0.034 / -0.033 s from t_B for
T = 2.0 / 2.3 / 2.6 s, at or after B, whereas the pilots open 0.12-0.19 s before it. Measured on
runs/demos (seed 0 unless said): weighting the ~6 % changing windows 1 + onset_weight gives
-0.011 / -0.191 / -0.333 s (10), -0.095 / -0.262 / -0.417 (20), -0.090 / -0.245 / -0.396 (30),
+0.030 / -0.083 / -0.263 (3); seed 1: +0.035 / -0.004 / -0.338 (10), +0.030 / -0.166 / -0.425 (20),
+0.030 / -0.216 / -0.475 (30). T = 2.0 stays the weakest and seed dependent; 2.6, whose demos start
after B, opens earliest, and more weight moves it further from the pilots. kl_reduction 'mean'
with 10: -0.061 / -0.220 / -0.367 (one seed: not adopted, the paper sums).
Noise on the a_{t-1} input alone (DART-like; 0.1, 0.3) did not move the onset (+0.035 / +0.034 /
+0.033 and +0.022 / +0.021 / -0.113) and raised the validation MSE (1.4e-3, 2.3e-3); with
onset_weight 10 it gave -0.045 / -0.187 / -0.308. Doubling the epochs did not help (val MSE rises
after epoch 1). The default preset therefore uses onset_weight 10 and no input noise.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

import torch
from torch import Tensor
from torch.utils.tensorboard import SummaryWriter
from tqdm.auto import tqdm

from flysquirrel.config import PretrainConfig, VaeConfig
from flysquirrel.demos.dataset import WindowDataset, load_windows, split_flights
from flysquirrel.env import PREV_ACTION
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.io import file_sha256, write_json
from flysquirrel.learn.vae import TransformerVae, atomic_save, read_torch_file, save_base_policy, vae_loss
from flysquirrel.runfolder import prepare

STATE_KIND = "flysquirrel.pretrain-state/1"
CSV_FIELDS = (
    "epoch",
    "step",
    "lr",
    "train_loss",
    "train_mse",
    "train_kl",
    "val_mse",
    "best_val_mse",
    "wall_s",
)


def learning_rate(cfg: PretrainConfig, step: int, total_steps: int) -> float:
    """lr at optimisation step `step` (0-based): constant, or warm-up then cosine to lr * lr_final_ratio."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    progress = (step - cfg.warmup_steps) / max(1, total_steps - cfg.warmup_steps - 1)
    floor = cfg.lr * cfg.lr_final_ratio
    return floor + (cfg.lr - floor) * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def epoch_batches(data: WindowDataset, cfg: PretrainConfig, epoch: int) -> list[torch.Tensor]:
    """Window indices of each step of `epoch`, shuffled by a generator seeded with (seed, epoch)."""
    gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + epoch)
    if cfg.batch_unit == "window":
        return list(torch.randperm(len(data), generator=gen).split(cfg.batch_size))
    present = torch.unique(data.flight_index)
    order = present[torch.randperm(len(present), generator=gen)]
    batches = []
    for chunk in order.split(cfg.batch_size):
        idx = torch.nonzero(torch.isin(data.flight_index, chunk)).reshape(-1)
        batches.append(idx[torch.randperm(len(idx), generator=gen)])
    return batches


def training_batch(
    data: WindowDataset, idx: Tensor, cfg: PretrainConfig
) -> tuple[Tensor, Tensor, Tensor | None]:
    """(windows, actions, loss weights) of one step.

    The a_{t-1} entries of the windows get N(0, prev_action_noise^2) (global RNG, so a resumed run
    repeats it), clipped to [0, 1] as a policy's own output is. Weights (None when onset_weight is 0):
    1 + onset_weight where the clean |a_t - a_{t-1}| > onset_threshold, else 1.
    """
    x, a = data.windows[idx], data.actions[idx]
    weight = None
    if cfg.onset_weight > 0:
        changing = (a - x[:, -1, PREV_ACTION]).abs() > cfg.onset_threshold
        weight = 1.0 + cfg.onset_weight * changing.to(a.dtype)
    if cfg.prev_action_noise > 0:
        x = x.clone()
        noisy = x[..., PREV_ACTION] + cfg.prev_action_noise * torch.randn_like(x[..., PREV_ACTION])
        x[..., PREV_ACTION] = noisy.clamp(0.0, 1.0)
    return x, a, weight


def validation_mse(model: TransformerVae, data: WindowDataset, chunk: int = 16384) -> float:
    """Mean (act(s) - a)^2 of the deterministic, clipped policy over all windows (nan if none)."""
    if len(data) == 0:
        return math.nan
    total = 0.0
    for x, a in zip(data.windows.split(chunk), data.actions.split(chunk), strict=True):
        total += float(((model.act(x) - a) ** 2).sum())
    return total / len(data)


def _config_from_dict(d: dict) -> PretrainConfig:
    return PretrainConfig(**{**d, "model": VaeConfig(**d["model"])})


def can_resume(out: Path, cfg: PretrainConfig, data_path: Path) -> bool:
    """Whether run folder `out` holds an interrupted or finished pretraining of exactly `cfg` on this data
    file (its config.json and checkpoint kind say so). A config.json that is not JSON is a DataError."""
    out = Path(out)
    if not ((out / "checkpoint.pt").is_file() and (out / "config.json").is_file()):
        return False
    try:
        saved = json.loads((out / "config.json").read_text())
    except ValueError:  # not JSON, not UTF-8
        raise DataError(f"{out / 'config.json'}: not JSON; delete the run folder or pick another --out") from None
    if not isinstance(saved, dict):
        return False
    same = saved.get("pretrain") == json.loads(json.dumps(dataclasses.asdict(cfg)))
    if not same or saved.get("data_sha256") != file_sha256(data_path):
        return False
    state = read_torch_file(out / "checkpoint.pt", missing="no checkpoint",
                            unreadable="corrupt checkpoint ({error}); delete it to start the pretraining over")
    return isinstance(state, dict) and state.get("kind") == STATE_KIND


def _prepare_run_folder(
    out: Path, cfg: PretrainConfig, record: dict, *, resume: bool, force: bool
) -> dict | None:
    """Create/check the run folder; the resume state when resuming."""
    if resume:
        if not (out / "checkpoint.pt").is_file() or not (out / "config.json").is_file():
            raise ConfigError(f"{out}: nothing to resume (no checkpoint.pt/config.json); drop --resume")
        try:
            saved = json.loads((out / "config.json").read_text())
            started = _config_from_dict(saved["pretrain"])
        except (ValueError, KeyError, TypeError, ConfigError) as err:  # not JSON, not our record
            raise DataError(f"{out / 'config.json'}: not a pretraining record ({type(err).__name__}); start a new "
                            "run with --force") from None
        if started != cfg or saved.get("data_sha256") != record["data_sha256"]:
            diff = [k for k, v in dataclasses.asdict(cfg).items() if saved["pretrain"].get(k) != v]
            raise ConfigError(
                f"{out} was started with other settings ({diff or 'data file'} differ); "
                "resume with the same preset, flags and data, or start a new --out"
            )
        state = read_torch_file(out / "checkpoint.pt", missing="nothing to resume; drop --resume",
                                unreadable="corrupt checkpoint ({error}); start a new run with --force")
        if not isinstance(state, dict) or state.get("kind") != STATE_KIND:
            raise DataError(
                f"{out / 'checkpoint.pt'}: not a pretraining checkpoint; start a new run with --force"
            )
        return state
    if force:  # an earlier pretraining's files go; anything else in the folder stays
        prepare(out, force=True, holds=("config.json", "metrics.csv", "checkpoint.pt", "model.pt", "tb"))
    else:
        prepare(out)  # refuses a non-empty folder
    write_json(out / "config.json", record)
    return None


def pretrain(
    data_path: Path,
    out: Path,
    cfg: PretrainConfig,
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Train the base policy into run folder `out`; returns the final metrics (also in model.pt).

    progress: a tqdm bar (on a terminal); log: called with one line per validation (plain logs)."""
    data_path, out = Path(data_path), Path(out)
    data = load_windows(data_path)
    train_flights, val_flights = split_flights(
        data.flights, data.durations_s, val_per_duration=cfg.val_per_duration, seed=cfg.seed
    )
    train, val = data.subset(train_flights), data.subset(val_flights)
    split = {"train_flights": train_flights, "val_flights": val_flights}
    record = {
        "pretrain": dataclasses.asdict(cfg),
        "data": str(data_path),
        "data_sha256": file_sha256(data_path),
        **split,
        "torch": torch.__version__,
    }
    state = _prepare_run_folder(out, cfg, record, resume=resume, force=force)

    torch.manual_seed(cfg.seed)
    model = TransformerVae(cfg.model)
    current = train.windows[:, -1]  # every state is s_t of exactly one window: (W, 12)
    model.set_normalization(current.mean(0), current.std(0))
    # fused: one kernel for all parameters, 5x cheaper than the per-tensor loop on a CPU
    optimizer = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True)
    total_steps = cfg.epochs * len(epoch_batches(train, cfg, 0))
    epoch, step, wall_before, finished, best_val, best_epoch, metrics = 0, 0, 0.0, False, math.inf, -1, {}
    rows = []
    if state is not None:
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"])
        epoch, step, wall_before, finished = state["epoch"], state["step"], state["wall_s"], state["finished"]
        best_val, best_epoch, metrics = state["best_val_mse"], state["best_epoch"], state["metrics"]
        with open(out / "metrics.csv", newline="") as f:  # drop rows logged after the checkpoint
            rows = [r for r in csv.DictReader(f) if int(r["epoch"]) <= epoch]
    with open(out / "metrics.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    tb = SummaryWriter(str(out / "tb"), purge_step=step + 1 if state is not None else None)
    bar = tqdm(total=total_steps, initial=step, desc="pretrain", unit="step", disable=not progress)
    start = time.perf_counter()
    while epoch < cfg.epochs and not finished:
        model.train()
        sums = torch.zeros(3, dtype=torch.float64)  # loss, MSE and KL summed over the epoch's windows
        for idx in epoch_batches(train, cfg, epoch):
            for group in optimizer.param_groups:
                group["lr"] = learning_rate(cfg, step, total_steps)
            x, a, weight = training_batch(train, idx, cfg)
            out_b = model(x)  # (B, 3, 12) -> action, mu, logvar
            loss, mse, kl = vae_loss(
                out_b,
                a,
                kl_weight=cfg.model.kl_weight,
                weight=weight,
                kl_reduction=cfg.kl_reduction,
            )
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            step += 1
            n = len(idx)
            sums += torch.tensor((loss.item() * n, mse.item() * n, kl.item()), dtype=torch.float64)
            bar.update(1)
        epoch += 1
        if epoch % cfg.eval_every and epoch < cfg.epochs:
            continue

        val_mse = validation_mse(model, val)
        if not val_mse > best_val:  # also the first eval, and every eval without validation data (nan)
            best_val, best_epoch = val_mse, epoch
        train_loss, train_mse, train_kl = (sums / len(train)).tolist()
        metrics = dict(
            epoch=epoch,
            step=step,
            lr=optimizer.param_groups[0]["lr"],
            train_loss=train_loss,
            train_mse=train_mse,
            train_kl=train_kl,
            val_mse=val_mse,
            best_val_mse=best_val,
            wall_s=wall_before + time.perf_counter() - start,
        )
        with open(out / "metrics.csv", "a", newline="") as f:
            csv.DictWriter(f, fieldnames=CSV_FIELDS).writerow(metrics)
        for key in ("lr", "train_loss", "train_mse", "train_kl", "val_mse"):
            tb.add_scalar(f"pretrain/{key}", metrics[key], step)
        tb.flush()
        bar.set_postfix(train_mse=f"{train_mse:.2e}", val_mse=f"{val_mse:.2e}")
        if log is not None:
            log(f"epoch {epoch}/{cfg.epochs}: train MSE {train_mse:.3e}, val MSE {val_mse:.3e} "
                f"(best {best_val:.3e}), {metrics['wall_s']:.0f} s")
        if best_epoch == epoch:
            save_base_policy(model, out / "model.pt", metrics={**metrics, **split})
        finished = cfg.target_val_mse is not None and val_mse <= cfg.target_val_mse
        state = dict(
            kind=STATE_KIND,
            epoch=epoch,
            step=step,
            wall_s=metrics["wall_s"],
            finished=finished,
            model=model.state_dict(),
            optimizer=optimizer.state_dict(),
            rng=torch.get_rng_state(),
            best_val_mse=best_val,
            best_epoch=best_epoch,
            metrics=metrics,
        )
        atomic_save(state, out / "checkpoint.pt")
    bar.close()
    tb.close()
    reached = cfg.target_val_mse is not None and best_val <= cfg.target_val_mse
    return {
        **metrics,
        "best_epoch": best_epoch,
        "train_windows": len(train),
        "val_windows": len(val),
        "reached_target": reached,
    }
