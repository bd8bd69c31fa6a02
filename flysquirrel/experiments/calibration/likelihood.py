"""Gaussian likelihood of the paper's six Table III cells, and the vectorized log-posterior for emcee.

    log L(theta) = -1/2 sum_i ((y_i(theta) - d_i) / sigma_i)^2      (constants dropped)

d = the paper's nominal column (T = 2.0, 2.3, 2.6 s) and the wing gain, residual - nominal; y = the
simulated cells (`model.CellModel`: folded, and opened at B as the proxy of the residual policy).
The measurement errors sigma_i (docs/calibration.md, "Likelihood"): a relative error on each nominal
cell, the flight-to-flight spread of a mean of a few real flights; an absolute error on each gain, the
difference of two such means flown back to back, which the paper reports as a real effect in all three
cells (so sigma_gain below its smallest gain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flysquirrel.errors import ConfigError
from flysquirrel.experiments.calibration.model import MODEL_PARAMS, CellModel
from flysquirrel.experiments.calibration.prior import MODEL_PRIORS, Prior, check_priors, log_prior
from flysquirrel.paper import TABLE3_NOMINAL_M_S, TABLE3_RESIDUAL_M_S


@dataclass(frozen=True)
class Likelihood:
    """Measurement errors of the six cells."""

    sigma_nominal_rel: float = 0.03
    """sigma of each nominal cell as a fraction of the paper's value (3 %: 0.080 / 0.113 / 0.144 m/s)."""
    sigma_gain_m_s: float = 0.02
    """sigma of each wing gain, m/s: the smallest reported gain (0.042 m/s) is then a 2-sigma effect (v2).
    v3 uses `SIGMA_GAIN_V3_M_S`, which adds the battery sag and the unshared spread of the two flights' means."""

    def __post_init__(self) -> None:
        if not self.sigma_nominal_rel > 0 or not self.sigma_gain_m_s > 0:
            raise ConfigError(f"likelihood sigmas must be > 0, got {self.sigma_nominal_rel}, {self.sigma_gain_m_s}")

    @property
    def targets(self) -> np.ndarray:
        """d (6,) m/s: the nominal column, then residual - nominal."""
        nominal = np.asarray(TABLE3_NOMINAL_M_S)
        return np.concatenate((nominal, np.asarray(TABLE3_RESIDUAL_M_S) - nominal))

    @property
    def sigmas(self) -> np.ndarray:
        """sigma (6,) m/s, in the order of `targets`."""
        nominal = np.asarray(TABLE3_NOMINAL_M_S)
        return np.concatenate((self.sigma_nominal_rel * nominal, np.full(len(nominal), self.sigma_gain_m_s)))

    def log_likelihood(self, cells: np.ndarray) -> np.ndarray:
        """(P,) for simulated cells (P, 6); -inf where a cell is not finite (a flight that diverged)."""
        z = (np.atleast_2d(cells) - self.targets) / self.sigmas
        out = -0.5 * np.sum(z * z, axis=1)
        return np.where(np.isfinite(out), out, -np.inf)


SIGMA_GAIN_V3_M_S = 0.05
"""v3's sigma of each wing gain, m/s (docs/calibration.md, "The gain cells' sigma"): the issue's floor. The
battery-sag term S delta (S = d(v_B - v_E) / d(thrust fraction), delta = 0.02: two three-flight means 0.15 V
apart) is 0.01 m/s on the plausible drone (S = 0.40-0.55 m/s, `cost.thrust_sensitivity`) and 0.08 m/s on the
v2 drone (S ~ 3.8 m/s, saturated); the rest is the unshared part of two back-to-back means' flight-to-flight
spread (the nominal cells' 3 %, correlated at rho: sqrt(2 (1 - rho)) 0.03 v = 0.036-0.064 m/s at rho = 0.9)."""


class LogPosterior:
    """log p(theta | d) up to a constant, for a batch of parameter sets at once (emcee's vectorize=True).

    `__call__(theta (P, D))` returns P pairs (log-posterior, cells (6,)): emcee keeps the cells as blobs,
    which makes the posterior predictive of every cell free. Parameter sets outside the prior's support
    are not flown (their cells are NaN, their log-posterior -inf)."""

    def __init__(self, cells: CellModel, likelihood: Likelihood = Likelihood(),
                 priors: tuple[Prior, ...] | None = None):
        if priors is None:  # the priors of the cell model's parameter set
            priors = MODEL_PRIORS[next(k for k, v in MODEL_PARAMS.items() if v == cells.params)]
        check_priors(priors, cells.params)
        self.cells, self.likelihood, self.priors = cells, likelihood, priors
        self.calls = 0

    def evaluate(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(log-posterior (P,), cells (P, 6))."""
        theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
        lp = log_prior(theta, self.priors)
        cells = np.full((len(theta), 6), np.nan)
        inside = np.isfinite(lp)
        if inside.any():
            cells[inside] = self.cells.simulate(theta[inside])["cells"]
        self.calls += 1
        return lp + np.where(inside, self.likelihood.log_likelihood(np.nan_to_num(cells, nan=np.inf)), -np.inf), cells

    def __call__(self, theta: np.ndarray) -> list[tuple[float, np.ndarray]]:
        lp, cells = self.evaluate(theta)
        return list(zip(lp.tolist(), cells, strict=True))
