"""The calibration run: Sobol' sensitivity over the prior, then emcee over the posterior (SPEC §8).

1. Sobol' design over the prior (`sensitivity.py`), flown in batches: the global sensitivities, and the
   starting ensemble, the `walkers` design points of highest log-posterior (a cheap look at the whole
   prior before the chains start).
2. emcee's ensemble sampler with the vectorized log-posterior (`likelihood.LogPosterior`): each move
   updates half the walkers, so one step flies walkers / 2 x 6 drones twice. Moves: differential
   evolution (0.8) and its snooker variant (0.2), which follow the ensemble's shape (the posterior is
   skewed and correlated: thrust against rotor drag), by default; emcee's stretch move on request.
3. Burn-in, the first `burn_fraction` of the steps, in two halves. The design's best points still include
   walkers far from the mode (a first run without restarts kept walkers at 5-9 N per motor, hundreds of
   nats below the mode, for 150+ steps: the DE moves of an outlier are built from the other walkers'
   differences and rarely reach the bulk). After each half every walker more than `straggler_drop` below
   the best one restarts beside a random good walker; then the chain is reset and the production steps
   are the sample.
4. The autocorrelation time of the production chain (emcee's integrated estimate,
   `get_autocorr_time(quiet=True)`) and the acceptance fraction are reported as they are.
5. `chain_file`: the production chain is written step by step to an HDF5 file (emcee's HDFBackend), so a
   long run that is stopped leaves its chain on disk (read it with `emcee.backends.HDFBackend(path,
   read_only=True)`).
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import stats

from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError
from flysquirrel.experiments.calibration.likelihood import Likelihood, LogPosterior
from flysquirrel.experiments.calibration.model import MODEL_PARAMS, CellModel
from flysquirrel.experiments.calibration.prior import MODEL_PRIORS, Prior
from flysquirrel.experiments.calibration.sensitivity import sobol_design, sobol_indices

MOVES = ("de", "stretch")


def straggler_drop(d: int) -> float:
    """Log-posterior drop below the best walker beyond which a walker is not a posterior draw: for a
    Gaussian posterior in d dimensions, max - log p ~ chi2_d / 2, and 0.5 chi2_d(0.999) = 12.2 for d = 7."""
    return 0.5 * float(stats.chi2.ppf(0.999, d))


def restart_stragglers(state, rng: np.random.Generator):
    """Walkers more than `straggler_drop` below the best restart at a random good walker, jittered by 5 % of
    the good walkers' spread (not a duplicate); returns the new state (log-prob left to emcee) and the count."""
    import emcee

    coords, lp = np.array(state.coords), np.asarray(state.log_prob)
    good = lp >= lp.max() - straggler_drop(coords.shape[1])
    bad = np.flatnonzero(~good)
    if not len(bad):
        return state, 0
    pick = rng.choice(np.flatnonzero(good), size=len(bad))
    spread = coords[good].std(axis=0) if good.sum() > 1 else np.abs(coords[good][0]) * 1e-2
    coords[bad] = coords[pick] + 0.05 * spread * rng.standard_normal((len(bad), coords.shape[1]))
    return emcee.State(coords), len(bad)


@dataclass(frozen=True)
class CalibrationConfig:
    """Budget and settings of one calibration run."""

    walkers: int = 128
    """emcee walkers (even, >= 2 x the 7 parameters); each step flies walkers x 6 drones."""
    steps: int = 180
    """emcee steps per walker."""
    burn_fraction: float = 0.4
    """Share of the first steps discarded as burn-in (with restarts of stuck walkers)."""
    sobol_base: int = 256
    """N of the Saltelli design (a power of 2): N (D + 2) = 9 N parameter sets over the prior."""
    move: str = "de"
    """'de' (differential evolution 0.8 + snooker 0.2) or 'stretch' (emcee's default)."""
    seed: int = 0
    """Seed of the Sobol' scrambling, the walkers' moves and the thinning."""
    thin_to: int = 2000
    """Posterior samples kept in the thinned file (posterior_thin.npz)."""
    compile: bool = True
    """torch.compile the step once (~1 min, then ~3x faster); off for tiny runs and tests."""
    likelihood: Likelihood = Likelihood()
    priors: tuple[Prior, ...] | None = None
    """The priors, one per parameter of `model` in its order; None: the model's (`prior.MODEL_PRIORS`)."""
    model: str = "v2"
    """Calibration model: 'v2' (the committed posterior, `model.PARAMS`) or 'v3' (issue 17, `model.PARAMS_V3`:
    prop C_T, gain scale, vortex-ring depth, the opening schedule as nuisance; on `plausible_drone`)."""
    chain_file: str | None = None
    """HDF5 file the production chain is written to step by step (module docstring, 5); None: memory only."""

    def __post_init__(self) -> None:
        if self.model not in MODEL_PARAMS:
            raise ConfigError(f"--model must be one of {tuple(MODEL_PARAMS)}, got {self.model!r}")
        if self.priors is None:
            object.__setattr__(self, "priors", MODEL_PRIORS[self.model])
        d = len(self.priors)
        if self.walkers < 2 * d or self.walkers % 2:
            raise ConfigError(f"--walkers must be even and >= {2 * d} (2 x the parameters), got {self.walkers}")
        if self.steps < 2:
            raise ConfigError(f"--steps must be >= 2, got {self.steps}")
        if not 0 <= self.burn_fraction < 1:
            raise ConfigError(f"burn_fraction must be in [0, 1), got {self.burn_fraction}")
        if self.sobol_base < 2 or self.sobol_base & (self.sobol_base - 1):
            raise ConfigError(f"--sobol-base must be a power of 2 >= 2, got {self.sobol_base}")
        if self.move not in MOVES:
            raise ConfigError(f"--move must be one of {MOVES}, got {self.move!r}")
        if self.thin_to < 1:
            raise ConfigError(f"--thin-to must be >= 1, got {self.thin_to}")

    @property
    def params(self) -> tuple[str, ...]:
        return MODEL_PARAMS[self.model]

    @property
    def burn(self) -> int:
        return int(self.burn_fraction * self.steps)


Progress = Callable[[str, int, int, dict], None]
"""progress(stage, done, total, info): stage 'sobol' or 'mcmc'."""


def _moves(name: str):
    import emcee

    if name == "stretch":
        return emcee.moves.StretchMove()
    return [(emcee.moves.DEMove(), 0.8), (emcee.moves.DESnookerMove(), 0.2)]


def run_sampler(flight: FlightConfig, cfg: CalibrationConfig, *, progress: Progress | None = None) -> dict:
    """Sobol' design and MCMC; returns the raw arrays and timings (`summary.py` turns them into numbers)."""
    import emcee

    t0 = time.perf_counter()
    tell = progress or (lambda *a: None)
    # compiled: one batch size, the half-ensemble's; eager: batches as large as the design allows (per-op
    # overhead dominates below a few thousand drones, so fewer, larger batches are faster)
    cells = CellModel(flight, batch_members=cfg.walkers // 2 if cfg.compile else max(cfg.walkers // 2, 512),
                      compile=cfg.compile, params=cfg.params)
    post = LogPosterior(cells, cfg.likelihood, cfg.priors)

    # 1. Sobol' design over the prior, in batches of walkers / 2 members (the compiled batch size)
    problem, design = sobol_design(cfg.sobol_base, cfg.seed, cfg.priors)
    b = cells.batch_members
    lp_design, cells_design = np.empty(len(design)), np.empty((len(design), 6))
    for i in range(0, len(design), b):
        lp_design[i : i + b], cells_design[i : i + b] = post.evaluate(design[i : i + b])
        tell("sobol", min(i + b, len(design)), len(design), {})
    t_sobol = time.perf_counter()
    sobol = sobol_indices(problem, cells_design, cfg.seed)

    # 2. emcee from the best design points
    order = np.argsort(-np.where(np.isfinite(lp_design), lp_design, -np.inf), kind="stable")
    p0 = design[order[: cfg.walkers]]
    if not np.isfinite(lp_design[order[cfg.walkers - 1]]):
        raise ConfigError("fewer finite design points than walkers: raise --sobol-base or lower --walkers")
    start = emcee.State(p0, log_prob=lp_design[order[: cfg.walkers]], blobs=cells_design[order[: cfg.walkers]])
    np.random.seed(cfg.seed)  # the sampler's generator starts from numpy's global state
    sampler = emcee.EnsembleSampler(cfg.walkers, len(cfg.priors), post, vectorize=True, moves=_moves(cfg.move))
    t_mcmc0 = time.perf_counter()

    def advance(state, steps: int, stage: str, check: bool = True):
        # the restarted walkers are near-copies of good ones on purpose: emcee's check of the ensemble's
        # condition number would refuse them, and they separate within a few steps
        runs = sampler.sample(state, iterations=steps, store=True, skip_initial_state_check=not check)
        for k, state in enumerate(runs, start=1):  # noqa: B020
            tell(stage, k, steps, {"acceptance": float(np.mean(sampler.acceptance_fraction)),
                                   "log_prob_max": float(np.max(state.log_prob)),
                                   "elapsed_s": time.perf_counter() - t_mcmc0})
        return state

    # burn-in, then the walkers stuck far below the mode restart beside good ones (module docstring)
    state, chains, log_probs, restarted = start, [], [], 0
    rng = np.random.default_rng(cfg.seed)
    halves = [n for n in (cfg.burn // 2, cfg.burn - cfg.burn // 2) if n]
    for i, steps in enumerate(halves):  # a restart after each half
        state = advance(state, steps, f"burn-in {i + 1}/{len(halves)}", check=i == 0)
        chains.append(sampler.get_chain())
        log_probs.append(sampler.get_log_prob())
        state, n = restart_stragglers(state, rng)
        restarted += n
        sampler.reset()
    burn = {"chain": np.concatenate(chains), "log_prob": np.concatenate(log_probs)} if chains else {}
    if cfg.chain_file is not None:  # the production chain on disk, step by step (module docstring, 5)
        backend = emcee.backends.HDFBackend(cfg.chain_file, name="mcmc")
        backend.reset(cfg.walkers, len(cfg.priors))
        sampler = emcee.EnsembleSampler(cfg.walkers, len(cfg.priors), post, vectorize=True, moves=_moves(cfg.move),
                                        backend=backend)
    state = advance(state, cfg.steps - cfg.burn, "mcmc", check=not halves)
    t_end = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # quiet=True warns when the chain is short: the summary says so itself
        emcee_log = logging.getLogger("emcee.autocorr")
        level, emcee_log.level = emcee_log.level, logging.ERROR
        try:
            tau = sampler.get_autocorr_time(quiet=True)
        finally:
            emcee_log.setLevel(level)
    return {
        "chain": sampler.get_chain(),  # (steps - burn, walkers, D): the production chain
        "log_prob": sampler.get_log_prob(),  # (steps - burn, walkers)
        "blobs": np.asarray(sampler.get_blobs(), dtype=np.float64),  # (steps - burn, walkers, 6) cells
        "burn_chain": burn.get("chain"),  # (burn, walkers, D) or None
        "burn_log_prob": burn.get("log_prob"),
        "restarted": restarted,  # walkers restarted after the burn-in
        "acceptance": sampler.acceptance_fraction,  # (walkers,)
        "tau": np.asarray(tau, dtype=np.float64),  # (D,) steps
        "p0": p0,
        "design": design,
        "design_cells": cells_design,
        "design_log_prob": lp_design,
        "sobol": sobol,
        "cells_model": cells,
        "timing_s": {"sobol": t_sobol - t0, "mcmc": t_end - t_mcmc0, "total": t_end - t0},
        "batches": cells.batches,
    }
