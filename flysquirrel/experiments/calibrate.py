"""Fit the parameters the paper does not give to its Table III, with uncertainty (SPEC §8, issue 11).

`run_calibration` = Sobol' sensitivities over the physical priors + an emcee posterior over max thrust,
motor lag, body C_d A, rotor drag k_H, inflow sigma a, wing-area factor and membrane C_D0, from the six
cells: the nominal column (wings always folded) and the wing gain (opened at B, the residual policy's
behaviour, minus nominal) for T = 2.0, 2.3, 2.6 s, nominal coefficients. The pieces live in
`experiments/calibration/`; this module is the public face:

    run_calibration(flight, cfg, out)        -> summary dict; writes the run folder
    posterior_members(k, seed)               -> K parameter sets from the committed posterior
    apply_params(flight, params)             -> the flight config with a member's values
    members_model(model, flight, members, n) -> per-env physics for members x episodes in one batch
    simulate_table(flight)                   -> the six cells of one flight config
"""

from __future__ import annotations

import dataclasses
import datetime
import sys
from pathlib import Path

import numpy as np

from flysquirrel.config import FlightConfig, to_dict
from flysquirrel.experiments.calibration.likelihood import Likelihood
from flysquirrel.experiments.calibration.model import (
    CELLS,
    PARAMS,
    CellModel,
    apply_params,
    simulate_members,
    theta_of,
)
from flysquirrel.experiments.calibration.posterior import Posterior, members_model, posterior_members, thin
from flysquirrel.experiments.calibration.prior import PRIORS, prior_table
from flysquirrel.experiments.calibration.sampler import CalibrationConfig, Progress, run_sampler
from flysquirrel.experiments.calibration.summary import flat, summarize
from flysquirrel.io import code_version, save_npz, write_json, write_text

__all__ = [
    "CELLS",
    "PARAMS",
    "PRIORS",
    "CalibrationConfig",
    "Likelihood",
    "Posterior",
    "apply_params",
    "members_model",
    "posterior_members",
    "run_calibration",
    "simulate_members",
    "simulate_table",
]

RUN_FILES = ("config.json", "summary.json", "summary.md", "posterior.npz", "posterior_thin.npz", "corner.png",
             "sensitivity.png")


def simulate_table(flight: FlightConfig) -> dict[str, np.ndarray]:
    """The six cells of one flight config: {"nominal": (3,), "after_b": (3,), "gain": (3,)} in m/s."""
    cells = CellModel(flight, batch_members=1).simulate(theta_of(flight)[None])["cells"][0]
    return {"nominal": cells[:3], "gain": cells[3:], "after_b": cells[:3] + cells[3:]}


def provenance(cfg: CalibrationConfig, flight: FlightConfig) -> dict:
    """Command, commit, date, versions and every setting of the run."""
    from importlib import metadata

    versions = {}
    for dist in ("flysquirrel", "torch", "numpy", "emcee", "SALib", "corner"):
        try:
            versions[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            versions[dist] = None
    settings = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.name not in ("likelihood", "priors")}
    return {
        "command": " ".join(["flysquirrel", *sys.argv[1:]]) if Path(sys.argv[0]).name == "flysquirrel"
        else " ".join(sys.argv),
        **code_version(),
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "versions": versions,
        "settings": settings,
        "likelihood": dataclasses.asdict(cfg.likelihood),
        "priors": prior_table(cfg.priors),
        "flight": to_dict(flight),
    }


def run_calibration(flight: FlightConfig, cfg: CalibrationConfig, out: Path, *,
                    progress: Progress | None = None, plots=None) -> dict:
    """Run the sampler, summarize, and write the run folder (RUN_FILES); returns the summary. `plots`:
    (plot_corner, plot_sensitivity) of `flysquirrel.plots.calibration` (the plots sit above this layer, so the
    command hands them in); None writes no figures."""
    from flysquirrel.experiments.calibration.report import run_markdown

    out = Path(out)
    prov = provenance(cfg, flight)
    write_json(out / "config.json", {"calibration": prov["settings"], "likelihood": prov["likelihood"],
                                     "flight": prov["flight"]})
    run = run_sampler(flight, cfg, progress=progress)
    summary = summarize(run, cfg, run["cells_model"])
    summary["provenance"] = {k: v for k, v in prov.items() if k != "flight"}
    summary["priors"] = prior_table(cfg.priors)
    burn = {} if run["burn_chain"] is None else {"burn_chain": run["burn_chain"], "burn_log_prob": run["burn_log_prob"]}
    save_npz(out / "posterior.npz", chain=run["chain"], log_prob=run["log_prob"], cells=run["blobs"],
             acceptance=run["acceptance"], tau=run["tau"], p0=run["p0"], design=run["design"],
             design_cells=run["design_cells"], params=np.array(cfg.params), cell_names=np.array(CELLS), **burn)
    post = flat(run)
    thinned = thin(post["theta"], post["cells"], post["log_prob"], cfg.thin_to, cfg.seed, prov, cfg.params)
    thinned.save(out / "posterior_thin.npz")
    summary["thinned_samples"] = len(thinned.theta)
    write_json(out / "summary.json", summary)
    if plots is not None:
        plot_corner, plot_sensitivity = plots
        plot_corner(thinned.theta, list(cfg.params), summary, out / "corner.png")
        plot_sensitivity(summary, out / "sensitivity.png")
    write_text(out / "summary.md", run_markdown(summary))
    return summary
