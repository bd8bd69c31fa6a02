"""The committed posterior (`flysquirrel/data/posterior.npz`) and ensembles drawn from it.

The file holds `thin_to` samples of one `flysquirrel calibrate` run (the one behind the defaults in
`config/flight.py`): theta (M, D) in the order of `params`, the six simulated cells of each sample,
its log-posterior, and the run's provenance as JSON (command, commit, date, settings, priors, sigmas).
"""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from flysquirrel.config import FlightConfig
from flysquirrel.errors import ConfigError, DataError
from flysquirrel.experiments.calibration.model import MODEL_PARAMS, PARAMS, apply_params, ensemble_model, theta_of
from flysquirrel.io import save_npz
from flysquirrel.sim.flight import FlightModel

SCHEMA = "flysquirrel.posterior/1"


def packaged_path() -> Path:
    """flysquirrel/data/posterior.npz inside the installed package."""
    return Path(str(resources.files("flysquirrel") / "data" / "posterior.npz"))


@dataclass(frozen=True)
class Posterior:
    theta: np.ndarray  # (M, D) parameter sets, columns in the order of `params`
    cells: np.ndarray  # (M, 6) their simulated cells, m/s (model.CELLS)
    log_prob: np.ndarray  # (M,) log-posterior
    params: tuple[str, ...]
    provenance: dict

    @property
    def mean(self) -> dict[str, float]:
        return dict(zip(self.params, self.theta.mean(axis=0).tolist(), strict=True))

    def save(self, path: Path) -> Path:
        return save_npz(path, theta=self.theta, cells=self.cells, log_prob=self.log_prob,
                        params=np.array(self.params), provenance=np.array(json.dumps(self.provenance)))

    @staticmethod
    def load(path: Path | None = None) -> Posterior:
        """The posterior file at `path` (default: the packaged one)."""
        path = Path(path) if path is not None else packaged_path()
        try:
            with np.load(path, allow_pickle=False) as z:
                post = Posterior(theta=z["theta"], cells=z["cells"], log_prob=z["log_prob"],
                                 params=tuple(str(p) for p in z["params"]),
                                 provenance=json.loads(str(z["provenance"])))
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as err:
            reason = " ".join(str(err).split())  # one line
            raise DataError(f"{path}: not a posterior file ({type(err).__name__}: {reason}); write one with "
                            "`flysquirrel calibrate --package` or point to a run's posterior_thin.npz") from None
        m = len(post.theta)
        d = len(post.params)
        shapes_ok = (post.theta.ndim == 2 and post.theta.shape[1] == d and post.cells.shape == (m, 6)
                     and post.log_prob.shape == (len(post.theta),) and np.isfinite(post.theta).all())
        known = post.params in MODEL_PARAMS.values()
        if not isinstance(post.provenance, dict) or post.provenance.get("schema") != SCHEMA or not known:
            raise DataError(f"{path}: schema {post.provenance.get('schema')!r} with params {post.params}; expected "
                            f"{SCHEMA} with {PARAMS} (v2) or v3's: rerun `flysquirrel calibrate --package`")
        if not shapes_ok:
            raise DataError(f"{path}: theta {post.theta.shape}, cells {post.cells.shape}, log_prob "
                            f"{post.log_prob.shape} do not fit (M, {d}), (M, 6), (M,) with finite theta; "
                            "rerun `flysquirrel calibrate`")
        return post


def thin(theta: np.ndarray, cells: np.ndarray, log_prob: np.ndarray, k: int, seed: int,
         provenance: dict, params: tuple[str, ...] = PARAMS) -> Posterior:
    """k samples drawn without replacement (all of them if fewer), in their original order."""
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(theta), size=min(k, len(theta)), replace=False))
    return Posterior(theta=theta[idx], cells=cells[idx], log_prob=log_prob[idx], params=params,
                     provenance={"schema": SCHEMA, **provenance})


def posterior_members(k: int, seed: int = 0, *, path: Path | None = None) -> list[dict[str, float]]:
    """K parameter sets drawn (without replacement) from the committed posterior, deterministic for a seed:
    [{'vehicle.thrust_max_n': ..., ...}, ...]; pass each to `apply_params`."""
    post = Posterior.load(path)
    if not 1 <= k <= len(post.theta):
        raise ConfigError(f"posterior members: k must be in [1, {len(post.theta)}], got {k}")
    idx = np.random.default_rng(seed).choice(len(post.theta), size=k, replace=False)
    return [dict(zip(PARAMS, post.theta[i].tolist(), strict=True)) for i in idx]


def members_model(model: FlightModel, flight: FlightConfig, members: Sequence[Mapping[str, float]],
                  episodes: int) -> FlightModel:
    """`model` (built from `flight`, any durations) with per-env physics: env i flies member i // episodes.

    For members x episodes in one batch (a `FlySquirrelVecEnv(..., model=...)` with num_envs =
    len(members) * episodes); fields a member leaves out keep flight's values."""
    if episodes < 1 or not members:
        raise ConfigError("members_model needs at least one member and episodes >= 1")
    extra = {k for m in members for k in m} - set(PARAMS) - {p.split(".", 1)[1] for p in PARAMS}
    if extra:  # v3's parameters are not per-env physics of this v2 ensemble yet (issue 17, item 6)
        raise ConfigError(f"members_model takes v2's parameters {PARAMS}; got also {sorted(extra)}")
    theta = np.stack([theta_of(apply_params(flight, m)) for m in members])
    return ensemble_model(model, flight, theta, episodes)
