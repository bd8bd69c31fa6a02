"""Which parameter moves which cell: Sobol indices over the prior, and local slopes at the posterior mean.

Global (Saltelli / Sobol', SALib): N base points of a scrambled Sobol' sequence in the unit cube, mapped
to the priors by their inverse CDFs (so the indices are with respect to the prior distribution itself),
N (D + 2) parameter sets flown in batches. First-order S1_ij: the share of cell i's prior variance that
parameter j explains alone; total ST_ij: with all its interactions. A few parameter sets of the prior
make the pitch loop ring or diverge and give cells far outside the rest; they would decide the variance
alone, so each cell is winsorized at its 1 / 99 % quantiles before the analysis (the count is reported).

Local: d cell_i / d theta_j at the posterior mean by central differences (+-10 % of the posterior std),
scaled to "measurement sigmas per prior std": |dy_i / dtheta_j| std_prior_j / sigma_i. Above ~1 the cell
can tell the prior's spread of that parameter apart; below it the data cannot constrain it through that cell.
"""

from __future__ import annotations

import warnings

import numpy as np

from flysquirrel.experiments.calibration.model import CELLS, CellModel
from flysquirrel.experiments.calibration.prior import PRIORS, Prior, from_unit

WINSOR_Q = (0.01, 0.99)


def sobol_design(n_base: int, seed: int, priors: tuple[Prior, ...] = PRIORS) -> tuple[dict, np.ndarray]:
    """SALib's problem and the Saltelli design mapped to the priors, (n_base (D + 2), D)."""
    from SALib.sample import sobol as sobol_sample

    problem = {"num_vars": len(priors), "names": [p.param for p in priors], "bounds": [[0.0, 1.0]] * len(priors)}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SALib warns for n_base not a power of 2; the CLI checks that
        unit = sobol_sample.sample(problem, n_base, calc_second_order=False, scramble=True, seed=seed)
    return problem, from_unit(unit, priors)


def winsorize(y: np.ndarray) -> tuple[np.ndarray, int]:
    """y (M,) clipped to its WINSOR_Q quantiles (non-finite values to the nearest end); the count changed."""
    finite = np.isfinite(y)
    lo, hi = np.quantile(y[finite], WINSOR_Q)
    clipped = np.clip(np.where(finite, y, hi), lo, hi)
    return clipped, int(np.count_nonzero(clipped != y))


def sobol_indices(problem: dict, cells: np.ndarray, seed: int) -> dict:
    """{"S1", "S1_conf", "ST", "ST_conf"}: (6, D) lists (cells x parameters), and "winsorized" per cell."""
    from SALib.analyze import sobol

    out: dict[str, list] = {"S1": [], "S1_conf": [], "ST": [], "ST_conf": [], "winsorized": []}
    for i in range(cells.shape[1]):
        y, changed = winsorize(cells[:, i])
        res = sobol.analyze(problem, y, calc_second_order=False, num_resamples=200, seed=seed)
        for key in ("S1", "S1_conf", "ST", "ST_conf"):
            out[key].append(np.asarray(res[key], dtype=np.float64).tolist())
        out["winsorized"].append(changed)
    out["cells"], out["params"] = list(CELLS), list(problem["names"])
    return out


def local_slopes(model: CellModel, center: np.ndarray, step: np.ndarray) -> np.ndarray:
    """dy_i / dtheta_j (6, D) by central differences at `center` (D,) with steps `step` (D,)."""
    d = len(center)
    theta = np.repeat(center[None], 2 * d, axis=0)
    for j in range(d):
        theta[2 * j, j] += step[j]
        theta[2 * j + 1, j] -= step[j]
    cells = model.simulate(theta)["cells"]  # (2D, 6): one batch
    return ((cells[0::2] - cells[1::2]) / (2.0 * step[None, :].T)).T


def local_sensitivity(model: CellModel, center: np.ndarray, posterior_std: np.ndarray, prior_std: np.ndarray,
                      sigmas: np.ndarray) -> dict:
    """Local slopes at the posterior mean, and in measurement sigmas per prior std (module docstring)."""
    slopes = local_slopes(model, center, 0.1 * posterior_std)
    scaled = np.abs(slopes) * prior_std[None, :] / sigmas[:, None]
    return {"center": center.tolist(), "slopes": slopes.tolist(), "sigmas_per_prior_std": scaled.tolist(),
            "cells": list(CELLS), "params": list(model.params)}
