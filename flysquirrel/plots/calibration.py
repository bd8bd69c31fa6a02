"""Figures of a calibration run, from its samples and summary only (no simulation in here).

- corner plot of the posterior samples (`corner`), the prior's 5-95 % range shaded on each diagonal
  panel and the posterior mean marked;
- sensitivity heatmap: Sobol' total indices ST (cells x parameters, over the prior) beside the local
  sensitivity at the posterior mean in measurement sigmas per prior std (`calibration/sensitivity.py`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from flysquirrel.errors import DataError
from flysquirrel.io import atomic_path

LABELS = {
    "vehicle.thrust_max_n": "f_max [N]",
    "vehicle.motor_tau_s": "tau [ms]",
    "vehicle.body_drag_cda_m2": "CdA [cm²]",
    "vehicle.rotor_drag_kg_rad": "k_H [1e-6 kg/rad]",
    "vehicle.rotor_sigma_a": "sigma a [1/rad]",
    "aero.area_factor": "area factor",
    "aero.wing_cd0": "C_D0",
    "vehicle.prop_thrust_coef": "C_T",
    "control.gain_scale": "gain scale",
    "vehicle.vrs_depth": "VRS depth",
    **{f"schedule.delay_s_T{t}": f"delay T={t} [s]" for t in (2.0, 2.3, 2.6)},
    **{f"schedule.level_T{t}": f"level T={t}" for t in (2.0, 2.3, 2.6)},
}
DISPLAY_SCALE = {"vehicle.motor_tau_s": 1e3, "vehicle.body_drag_cda_m2": 1e4, "vehicle.rotor_drag_kg_rad": 1e6}
"""Units of the figures (ms, cm², 1e-6 kg/rad): readable tick labels."""


def _save(fig: Figure, path: Path, dpi: int = 110) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png", bbox_inches="tight")  # every title and legend whole
    return Path(path)


def plot_corner(theta: np.ndarray, params: list[str], summary: dict, path: Path) -> Path:
    """Corner plot of samples theta (M, D) in the order of `params`; summary: `calibration.summary` dict."""
    import corner

    if theta.ndim != 2 or theta.shape[1] != len(params) or len(theta) < len(params) + 1:
        raise DataError(f"corner plot: need samples (M > D, D = {len(params)}), got {theta.shape}")
    scale = np.array([DISPLAY_SCALE.get(p, 1.0) for p in params])
    rows = {r["param"]: r for r in summary["params"]}
    d = len(params)
    shown = theta * scale
    # each panel's range: the samples' own, widened where a short chain left a parameter at one value
    lo, hi = shown.min(axis=0), shown.max(axis=0)
    pad = np.where(hi - lo > 1e-9 * np.abs(hi), 0.0, 0.01 * np.abs(hi) + 1e-12)
    fig = Figure(figsize=(1.55 * d + 0.6, 1.55 * d + 0.6))
    corner.corner(
        shown, fig=fig, range=list(zip(lo - pad, hi + pad, strict=True)), labels=[LABELS.get(p, p) for p in params],
        bins=30, smooth=1.0,
        quantiles=(0.05, 0.5, 0.95), show_titles=True, title_fmt=".3g", title_kwargs={"fontsize": 7},
        label_kwargs={"fontsize": 8}, truths=[rows[p]["mean"] * s for p, s in zip(params, scale, strict=True)],
        truth_color="C3", plot_datapoints=False, fill_contours=True, levels=(0.39, 0.86),
    )
    axes = np.array(fig.axes).reshape(d, d)
    for k, p in enumerate(params):
        prior = rows[p]["prior"]
        axes[k, k].axvspan(prior["q05"] * scale[k], prior["q95"] * scale[k], color="0.85", zorder=0)
        for ax in axes[k, : k + 1]:
            ax.tick_params(labelsize=6)
    fig.suptitle("posterior (grey band: the prior's 5-95 %; red: posterior mean)", fontsize=9)
    return _save(fig, path)


def plot_sensitivity(summary: dict, path: Path) -> Path:
    """Two heatmaps, cells x parameters: Sobol' ST over the prior, and local sigmas per prior std."""
    sobol, local = summary["sobol"], summary["local_sensitivity"]
    params, cells = sobol["params"], sobol["cells"]
    st = np.clip(np.asarray(sobol["ST"], dtype=np.float64), 0.0, None)
    loc = np.asarray(local["sigmas_per_prior_std"], dtype=np.float64)
    if st.shape != (len(cells), len(params)) or loc.shape != st.shape:
        raise DataError(f"sensitivity figure: ST {st.shape} and local {loc.shape} must be (cells, params)")
    fig = Figure(figsize=(11.0, 3.4), constrained_layout=True)
    ax1, ax2 = fig.subplots(1, 2)
    labels = [LABELS.get(p, p) for p in params]
    for ax, data, title, fmt, vmax in (
        (ax1, st, f"Sobol' total index ST over the prior (N = {sobol['n_base']})", "{:.2f}", 1.0),
        (ax2, loc, "local, at the posterior mean: sigmas per prior std", "{:.1f}", max(1.0, float(np.nanmax(loc)))),
    ):
        im = ax.imshow(data, cmap="viridis", vmin=0.0, vmax=vmax, aspect="auto")
        ax.set_xticks(range(len(params)), labels, rotation=30, ha="right", fontsize=7)
        ax.set_yticks(range(len(cells)), cells, fontsize=7)
        ax.set_title(title, fontsize=8)
        for i in range(data.shape[0]):
            for j in range(data.shape[1]):
                color = "w" if data[i, j] < 0.6 * vmax else "k"
                ax.text(j, i, fmt.format(data[i, j]), ha="center", va="center", fontsize=6, color=color)
        fig.colorbar(im, ax=ax, shrink=0.9)
    return _save(fig, path)
