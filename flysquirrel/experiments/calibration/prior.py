"""Physical priors of the calibrated parameters (sources: docs/calibration.md, "Priors").

Each prior is a uniform or a truncated log-normal distribution on a bounded support: log-normal where
the physics gives an order of magnitude (a median and a factor), uniform where it gives a range. Outside
the support the log-density is -inf, so the sampler never simulates an unphysical drone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from flysquirrel.errors import ConfigError
from flysquirrel.experiments.calibration.model import MODEL_PARAMS, PARAMS, PARAMS_V3


@dataclass(frozen=True)
class Prior:
    """One parameter's prior: 'uniform' on [lower, upper], or 'lognormal' (median, sigma_log) cut to it."""

    param: str
    """`section.field` of FlightConfig."""
    kind: str
    """'uniform' or 'lognormal'."""
    lower: float
    """Lower end of the support (the physical range)."""
    upper: float
    """Upper end of the support."""
    median: float = math.nan
    """Median of the untruncated log-normal (lognormal only)."""
    sigma_log: float = math.nan
    """Standard deviation of the log (lognormal only): the 5-95 % factor is exp(1.645 sigma_log)."""
    unit: str = ""
    source: str = ""
    """Why this range (one line; the full argument is in docs/calibration.md)."""

    def __post_init__(self) -> None:
        if self.param not in PARAMS + PARAMS_V3:
            raise ConfigError(f"prior for unknown parameter {self.param!r}; use one of {PARAMS + PARAMS_V3}")
        if not self.lower < self.upper or (self.kind == "lognormal" and self.lower < 0):
            raise ConfigError(f"prior {self.param}: need lower < upper (and 0 <= lower for a log-normal), got "
                              f"{self.lower}, {self.upper}")
        if self.kind == "lognormal":
            if not (self.median > 0 and self.sigma_log > 0):
                raise ConfigError(f"prior {self.param}: a log-normal needs median > 0 and sigma_log > 0")
        elif self.kind != "uniform":
            raise ConfigError(f"prior {self.param}: kind must be 'uniform' or 'lognormal', got {self.kind!r}")

    @property
    def dist(self):
        """The truncated scipy distribution."""
        if self.kind == "uniform":
            return stats.uniform(self.lower, self.upper - self.lower)
        mu = math.log(self.median)
        lo, hi = (math.log(x) if x > 0 else -math.inf for x in (self.lower, self.upper))
        return _TruncLogNormal(mu, self.sigma_log, lo, hi)

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        inside = (x >= self.lower) & (x <= self.upper) & (x > 0 if self.kind == "lognormal" else True)
        out = np.full(x.shape, -np.inf)
        out[inside] = self.dist.logpdf(x[inside])
        return out

    def ppf(self, u: np.ndarray) -> np.ndarray:
        """Inverse CDF: u ~ U(0, 1) -> a draw of this prior."""
        return self.dist.ppf(np.asarray(u, dtype=np.float64))


class _TruncLogNormal:
    """exp(X), X ~ N(mu, sigma) truncated to [lo, hi] (the logs of the support)."""

    def __init__(self, mu: float, sigma: float, lo: float, hi: float) -> None:
        self.mu, self.sigma = mu, sigma
        self.norm = stats.truncnorm((lo - mu) / sigma, (hi - mu) / sigma, loc=mu, scale=sigma)

    def logpdf(self, x: np.ndarray) -> np.ndarray:
        return self.norm.logpdf(np.log(x)) - np.log(x)  # change of variables: p(x) = p(log x) / x

    def ppf(self, u: np.ndarray) -> np.ndarray:
        return np.exp(self.norm.ppf(u))

    def cdf(self, x: np.ndarray) -> np.ndarray:
        return self.norm.cdf(np.log(x))

    def mean(self) -> float:
        return float(self.norm.expect(np.exp))

    def std(self) -> float:
        m = self.mean()
        return float(math.sqrt(self.norm.expect(lambda y: np.exp(2 * y)) - m * m))


PRIORS: tuple[Prior, ...] = (
    Prior("vehicle.thrust_max_n", "lognormal", 2.0, 12.0, median=6.0, sigma_log=0.3, unit="N",
          source="2004-class motor, 4-5 in props: 7-8 N on a 16.8 V test stand, x (14.8/16.8)^2 at the paper's 14.8 V"),
    Prior("vehicle.motor_tau_s", "lognormal", 0.005, 0.15, median=0.03, sigma_log=0.4, unit="s",
          source="thrust lag of small brushless motors with 4-5 in props: tens of ms (RotorS 0.0125 up / 0.025 down)"),
    Prior("vehicle.body_drag_cda_m2", "lognormal", 0.002, 0.05, median=0.014, sigma_log=0.35, unit="m^2",
          source="40 cm quadrotor with servos and battery: frontal area 0.01-0.02 m^2 x C_d ~ 1"),
    Prior("vehicle.rotor_drag_kg_rad", "lognormal", 1e-7, 1e-4, median=1.1e-5, sigma_log=0.67, unit="kg/rad",
          source="Crazyflie's k_H (Foerster 2015) scaled by rho A R to a 4 in prop, within a factor 3"),
    Prior("vehicle.rotor_sigma_a", "uniform", 0.3, 0.9, unit="1/rad",
          source="solidity 0.06-0.15 of 2-3 blade 4-5 in props x lift slope 5-6 /rad"),
    Prior("aero.area_factor", "uniform", 0.0, 1.0, unit="",
          source="0 < f <= 1: flat-plate theory over-predicts this membrane (arXiv 2504.09609)"),
    Prior("aero.wing_cd0", "uniform", 0.01, 0.05, unit="",
          source="zero-lift drag of thin low-aspect-ratio plates at Re ~ 1e5 (Torres & Mueller 2004)"),
)
"""The default priors, one per entry of `PARAMS`, in its order."""

_BY_NAME = {p.param: p for p in PRIORS}
PRIORS_V3: tuple[Prior, ...] = (
    Prior("vehicle.prop_thrust_coef", "lognormal", 0.05, 0.25, median=0.11, sigma_log=0.23, unit="",
          source="static C_T of 4-5 in props 0.09-0.15 (UIUC), widened by the loaded speed ratio 0.7-0.85 "
                 "(f ~ C_T r^2): f_max 3.2-6.8 N at 5-95 %"),
    _BY_NAME["vehicle.motor_tau_s"],
    _BY_NAME["vehicle.body_drag_cda_m2"],
    Prior("control.gain_scale", "lognormal", 0.3, 3.0, median=1.0, sigma_log=0.35, unit="",
          source="the paper gives no gains: this project's (20, 20, 5) within a factor 1.8 (5-95 %)"),
    Prior("vehicle.vrs_depth", "uniform", 0.0, 0.3, unit="",
          source="thrust loss at the vortex-ring peak, small props at fixed rpm: 0-30 % (Shetty & Selig 2011)"),
    _BY_NAME["aero.area_factor"],
    *(Prior(f"schedule.delay_s_T{t}", "uniform", -0.3, 0.3, unit="s",
            source="the residual policy's opening time around t_B (the paper's Fig. 6: it opens near B)")
      for t in (2.0, 2.3, 2.6)),
    *(Prior(f"schedule.level_T{t}", "uniform", 0.2, 1.0, unit="",
            source="the residual policy's opening level (the paper replays its learned sequence open loop)")
      for t in (2.0, 2.3, 2.6)),
)
"""The v3 priors (issue 17), one per entry of `PARAMS_V3`, in its order."""
MODEL_PRIORS = {"v2": PRIORS, "v3": PRIORS_V3}


def check_priors(priors: tuple[Prior, ...], params: tuple[str, ...] | None = None) -> None:
    """priors must name `params` (default: any calibration model's set) in its order."""
    names = tuple(p.param for p in priors)
    if names != params if params is not None else names not in MODEL_PARAMS.values():
        raise ConfigError(f"priors must be given for {params or PARAMS} in this order, got {names}")


def log_prior(theta: np.ndarray, priors: tuple[Prior, ...] = PRIORS) -> np.ndarray:
    """Sum of the log-densities, (P,) for theta (P, D); -inf where any parameter leaves its support."""
    theta = np.atleast_2d(np.asarray(theta, dtype=np.float64))
    out = np.zeros(len(theta))
    for k, prior in enumerate(priors):
        out += prior.logpdf(theta[:, k])
    return out


def from_unit(u: np.ndarray, priors: tuple[Prior, ...] = PRIORS) -> np.ndarray:
    """Map points of the unit cube (P, D) to prior draws (P, D), column by column (inverse CDF)."""
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    return np.stack([p.ppf(u[:, k]) for k, p in enumerate(priors)], axis=1)


def sample_prior(n: int, rng: np.random.Generator, priors: tuple[Prior, ...] = PRIORS) -> np.ndarray:
    """n independent prior draws (n, D)."""
    return from_unit(rng.uniform(size=(n, len(priors))), priors)


def prior_table(priors: tuple[Prior, ...] = PRIORS) -> list[dict]:
    """Mean, std, 5 / 50 / 95 % quantiles of every prior (for the summary and the docs)."""
    rows = []
    for p in priors:
        d = p.dist
        rows.append({
            "param": p.param, "kind": p.kind, "lower": p.lower, "upper": p.upper,
            "median_untruncated": None if p.kind == "uniform" else p.median,
            "sigma_log": None if p.kind == "uniform" else p.sigma_log,
            "mean": float(d.mean()), "std": float(d.std()),
            "q05": float(d.ppf(0.05)), "q50": float(d.ppf(0.5)), "q95": float(d.ppf(0.95)),
            "unit": p.unit, "source": p.source,
        })
    return rows
