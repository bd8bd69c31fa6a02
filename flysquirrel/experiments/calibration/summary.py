"""From the sampler's arrays to the numbers a reader needs: posterior table, identifiability, fit per cell.

Identifiability: the six cells inform a parameter when they narrow it, posterior std below half the
prior std (`IDENTIFIED_RATIO`, both on the scale the prior is stated on: the log for the log-normal
priors, the value for the uniform ones), or when they move it, posterior median outside the prior's
5-95 % (`EDGE_QUANTILE`); otherwise its posterior is its prior. A moved parameter's width is set by the
data and the prior's tail together. Edges: the posterior median's quantile in the prior says where the
data put a parameter; a 5-95 % interval within 2 % of the prior's range from a bound means the data push
it against its physical range.
"""

from __future__ import annotations

import math

import numpy as np

from flysquirrel.experiments.calibration.model import CELLS, CellModel, short_name
from flysquirrel.experiments.calibration.prior import Prior, prior_table
from flysquirrel.experiments.calibration.sensitivity import local_sensitivity

IDENTIFIED_RATIO = 0.5
EDGE_QUANTILE = 0.05
WITHIN_PCT = 5.0
"""The issue's done-when: the nominal column within 5 % of the paper in every cell."""


def flat(run: dict) -> dict[str, np.ndarray]:
    """The production chain's samples of all walkers: theta (M, D), cells (M, 6), log_prob (M,)."""
    d = run["chain"].shape[-1]
    return {"theta": run["chain"].reshape(-1, d), "cells": run["blobs"].reshape(-1, 6),
            "log_prob": run["log_prob"].reshape(-1)}


def _scale(prior: Prior, x: np.ndarray) -> np.ndarray:
    return np.log(x) if prior.kind == "lognormal" else x


def parameter_rows(theta: np.ndarray, priors: tuple[Prior, ...]) -> list[dict]:
    rows = []
    for k, (prior, ptab) in enumerate(zip(priors, prior_table(priors), strict=True)):
        x = theta[:, k]
        # prior std on the same scale as the posterior's (log for log-normals): from many prior draws
        u = (np.arange(20000) + 0.5) / 20000
        prior_std = float(np.std(_scale(prior, prior.ppf(u))))
        ratio = float(np.std(_scale(prior, x)) / prior_std)
        median = float(np.median(x))
        quantile = float(prior.dist.cdf(median))
        q05, q95 = (float(v) for v in np.quantile(x, (0.05, 0.95)))
        width = prior.upper - prior.lower
        rows.append({
            "param": prior.param, "unit": prior.unit, "prior": ptab,
            "mean": float(np.mean(x)), "median": median, "std": float(np.std(x)), "q05": q05, "q95": q95,
            "std_ratio": ratio, "std_ratio_scale": "log" if prior.kind == "lognormal" else "linear",
            "narrowed": ratio < IDENTIFIED_RATIO,
            "moved": not EDGE_QUANTILE <= quantile <= 1 - EDGE_QUANTILE,
            "identified": ratio < IDENTIFIED_RATIO or not EDGE_QUANTILE <= quantile <= 1 - EDGE_QUANTILE,
            "prior_quantile_of_median": quantile,
            "at_lower_bound": q05 - prior.lower < 0.02 * width,
            "at_upper_bound": prior.upper - q95 < 0.02 * width,
        })
    for row in rows:
        row["note"] = edge_note(row)
    return rows


def edge_note(row: dict) -> str:
    """One plain sentence where the data pull a parameter to the edge of its prior or its physical range."""
    name, q = short_name(row["param"]), row["prior_quantile_of_median"]
    unit = f" {row['unit']}" if row["unit"] else ""
    if row["at_lower_bound"]:
        return f"{name} is pushed against the lower bound of its physical range ({row['prior']['lower']:g}{unit})."
    if row["at_upper_bound"]:
        return f"{name} is pushed against the upper bound of its physical range ({row['prior']['upper']:g}{unit})."
    if q < EDGE_QUANTILE:
        return (f"{name} sits in the lower tail of its prior (posterior median {row['median']:.4g}{unit} = the "
                f"prior's {100 * q:.1f} % quantile): the paper's numbers want less than the physical prior expects.")
    if q > 1 - EDGE_QUANTILE:
        return (f"{name} sits in the upper tail of its prior (posterior median {row['median']:.4g}{unit} = the "
                f"prior's {100 * q:.1f} % quantile): the paper's numbers want more than the physical prior expects.")
    return ""


def correlations(theta: np.ndarray, priors: tuple[Prior, ...]) -> list[list[float]]:
    """Posterior correlation matrix (D, D), on each prior's scale (log for the log-normal ones)."""
    z = np.stack([_scale(p, theta[:, k]) for k, p in enumerate(priors)], axis=1)
    return np.corrcoef(z, rowvar=False).tolist()


def cell_rows(targets: np.ndarray, sigmas: np.ndarray, at_mean: np.ndarray, at_map: np.ndarray,
              predictive: np.ndarray) -> list[dict]:
    rows = []
    for i, name in enumerate(CELLS):
        finite = predictive[np.isfinite(predictive[:, i]), i]
        rows.append({
            "cell": name, "paper": float(targets[i]), "sigma": float(sigmas[i]),
            "at_mean": float(at_mean[i]), "error_at_mean": float(at_mean[i] - targets[i]),
            "error_at_mean_pct": float(100 * (at_mean[i] / targets[i] - 1)),
            "z_at_mean": float((at_mean[i] - targets[i]) / sigmas[i]),
            "at_map": float(at_map[i]), "error_at_map_pct": float(100 * (at_map[i] / targets[i] - 1)),
            "predictive_mean": float(finite.mean()), "predictive_std": float(finite.std()),
            "predictive_q05": float(np.quantile(finite, 0.05)), "predictive_q95": float(np.quantile(finite, 0.95)),
        })
    return rows


def summarize(run: dict, cfg, model: CellModel) -> dict:
    """The summary dict of a run (`sampler.run_sampler`'s output); flies the posterior mean and the local
    sensitivities in one more batch."""
    priors, lik = cfg.priors, cfg.likelihood
    params_names = model.params
    post = flat(run)
    theta, lp = post["theta"], post["log_prob"]
    params = parameter_rows(theta, priors)
    mean = np.array([r["mean"] for r in params])
    best = int(np.argmax(lp))
    at_mean = model.simulate(mean[None])["cells"][0]
    prior_std = np.array([r["prior"]["std"] for r in params])
    local = local_sensitivity(model, mean, theta.std(axis=0), prior_std, lik.sigmas)
    cells = cell_rows(lik.targets, lik.sigmas, at_mean, post["cells"][best], post["cells"])
    tau = run["tau"]
    kept = run["chain"].shape[0]
    tau_max = float(np.nanmax(tau)) if np.isfinite(tau).any() else math.nan
    nominal_ok = all(abs(c["error_at_mean_pct"]) <= WITHIN_PCT for c in cells[:3])
    return {
        "params": params,
        "correlations": {"params": list(params_names), "matrix": correlations(theta, priors)},
        "mean": dict(zip(params_names, mean.tolist(), strict=True)),
        "map": dict(zip(params_names, theta[best].tolist(), strict=True)),
        "log_prob_at_map": float(lp[best]),
        "cells": cells,
        "nominal_within_5pct_at_mean": nominal_ok,
        "likelihood": {"sigma_nominal_rel": lik.sigma_nominal_rel, "sigma_gain_m_s": lik.sigma_gain_m_s,
                       "targets": lik.targets.tolist(), "sigmas": lik.sigmas.tolist()},
        "sampler": {
            "model": cfg.model, "walkers": cfg.walkers, "steps": cfg.steps, "burn": cfg.burn, "production_steps": kept,
            "restarted_after_burn_in": run["restarted"], "move": cfg.move, "seed": cfg.seed,
            "samples": int(len(theta)),
            "acceptance_mean": float(np.mean(run["acceptance"])),
            "acceptance_min": float(np.min(run["acceptance"])),
            "acceptance_max": float(np.max(run["acceptance"])),
            "autocorr_time_steps": dict(zip(params_names, tau.tolist(), strict=True)),
            "autocorr_time_max": tau_max,
            "kept_steps_per_tau": kept / tau_max if tau_max > 0 else None,
            "effective_samples": cfg.walkers * kept / tau_max if tau_max > 0 else None,
            "converged": bool(tau_max > 0 and kept > 50 * tau_max),
            "converged_rule": "kept steps > 50 x the largest autocorrelation time (emcee's rule of thumb)",
        },
        "sobol": run["sobol"] | {"n_base": cfg.sobol_base, "n_sets": len(run["design"])},
        "local_sensitivity": local,
        "identified": [r["param"] for r in params if r["identified"]],
        "prior_only": [r["param"] for r in params if not r["identified"]],
        "notes": [r["note"] for r in params if r["note"]],
        "timing_s": run["timing_s"],
        "batches": run["cells_model"].batches,
    }
