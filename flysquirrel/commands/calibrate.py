"""`flysquirrel calibrate`: a posterior over the parameters the paper omits, fitted to Table III (SPEC §8)."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from flysquirrel.commands import FlightFlags, say
from flysquirrel.config import FlightConfig
from flysquirrel.io import write_bytes
from flysquirrel.runfolder import run_folder

QUICK = {"walkers": 14, "steps": 2, "sobol_base": 2, "thin_to": 28, "compile": False}
"""--quick: a smoke-test budget (tens of seconds; a result of no statistical value): 14 walkers x 2 steps,
18 Sobol' sets, eager."""


@dataclass(frozen=True)
class CalibrateArgs:
    """Fit thrust, motor lag, drags, inflow and wing factors to Table III with emcee; Sobol' sensitivities."""

    out: Path = Path("runs/calibrate")
    """Run folder: summary.json, summary.md, posterior.npz (all chains), posterior_thin.npz, corner.png,
    sensitivity.png."""
    walkers: int = 128
    """emcee walkers (even, >= 14); each step flies walkers x 6 drones in two batches."""
    steps: int = 180
    """emcee steps per walker (the first 40 % are burn-in). The default budget: ~6 min of one core's time; the
    committed run took 10 min 51 s of wall time on the shared 2-core machine (docs/calibration.md)."""
    sobol_base: int = 256
    """N of the Sobol' design over the prior (a power of 2): 9 N parameter sets."""
    move: str = "de"
    """emcee moves: 'de' (differential evolution + snooker) or 'stretch'."""
    sigma_nominal_rel: float = 0.03
    """Measurement error of each nominal cell, as a fraction of the paper's value."""
    sigma_gain_m_s: float | None = None
    """Measurement error of each wing gain (residual - nominal), m/s; default: 0.02 (v2), 0.05 with --model v3
    (battery sag and the unshared spread of two flights' means, docs/calibration.md)."""
    model: str = "v2"
    """'v2': the committed posterior's model (thrust, lag, drags, inflow, wing; opened fully at B). 'v3' (issue 17):
    on `config.flight.plausible_drone()` of the flight flags (prop-derived rotor, Glauert inflow, bounded descent,
    attitude-priority mixer), free prop C_T, lag, body C_d A, roll/pitch gain scale, vortex-ring depth, area factor,
    and an opening delay and level per T (nuisance)."""
    compare: bool = False
    """Instead of the posterior: the log-evidence (dynesty) of v3 and its structural variants (gains fixed, mixer
    clip, no VRS dip, CoG: vehicle), `experiments/calibration/compare.py`; writes compare.json and compare.md."""
    nlive: int = 32
    """--compare: dynesty live points per variant."""
    variants: tuple[str, ...] = ()
    """--compare: the variants to run (default: all)."""
    chain_file: Path | None = None
    """Write the production chain step by step to this HDF5 file (emcee's HDFBackend): a stopped long run keeps
    its chain."""
    seed: int = 0
    """Seed of the Sobol' scrambling, the sampler and the thinning."""
    thin_to: int = 2000
    """Posterior samples kept in posterior_thin.npz (the file --package installs)."""
    compile: bool = True
    """torch.compile the step once (~15-60 s on 2 cores, then ~3x faster per batch)."""
    quick: bool = False
    """Smoke-test budget instead of the budget flags above: 14 walkers x 2 steps, Sobol' N = 2, eager (~30-60 s)."""
    show: Path | None = None
    """Print the posterior file at this path (a run's posterior_thin.npz or flysquirrel/data/posterior.npz)
    and exit; nothing is flown."""
    force: bool = False
    """Overwrite an existing non-empty --out."""
    docs: bool = False
    """Also rewrite docs/calibration.md's generated section and its figures in docs/figures/."""
    docs_dir: Path = Path("docs")
    """The docs folder --docs writes into."""
    package: bool = False
    """Also write the thinned posterior to flysquirrel/data/posterior.npz (the defaults' source)."""
    json: bool = False
    """Print the summary as JSON."""
    config: Path | None = None
    """YAML/JSON file with any subset of the flight config's fields (the fixed physics); flags override it."""
    flight: FlightFlags = field(default_factory=FlightConfig)


def _progress(tty: bool):
    """On a terminal a tqdm bar per stage; otherwise plain lines (about every 10 %) on stderr."""
    from tqdm import tqdm

    bars: dict[str, object] = {}
    printed: dict[str, int] = {}  # last tenth printed per stage
    t0 = time.perf_counter()

    def on(stage: str, done: int, total: int, info: dict) -> None:
        if tty:
            if stage not in bars:
                bars[stage] = tqdm(total=total, desc=stage, unit="set" if stage == "sobol" else "step", file=sys.stderr)
            bar = bars[stage]
            bar.update(done - bar.n)
            if info:
                bar.set_postfix(acc=f"{info['acceptance']:.2f}", lp_max=f"{info['log_prob_max']:.1f}")
            if done == total:
                bar.close()
            return
        tenth = 10 * done // total
        if tenth > printed.get(stage, 0) or done == total:
            printed[stage] = tenth
            extra = (f", acceptance {info['acceptance']:.2f}, max log-prob {info['log_prob_max']:.1f}" if info else "")
            say(f"[{time.perf_counter() - t0:6.0f} s] {stage} {done}/{total}{extra}")

    return on


def show(path: Path, as_json: bool) -> int:
    """Print a posterior file's mean, spread and provenance (a DataError, exit 2, if it is not one)."""
    import numpy as np

    from flysquirrel.experiments.calibration.posterior import Posterior

    post = Posterior.load(path)
    rows = {p: {"mean": float(post.theta[:, k].mean()), "std": float(post.theta[:, k].std()),
                "q05": float(np.quantile(post.theta[:, k], 0.05)), "q95": float(np.quantile(post.theta[:, k], 0.95))}
            for k, p in enumerate(post.params)} if len(post.theta) else {}
    info = {"path": str(path), "samples": len(post.theta), "params": rows,
            "command": post.provenance.get("command"), "commit": post.provenance.get("commit")}
    if as_json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"{path}: {len(post.theta)} samples from `{info['command']}` at {str(info['commit'])[:10]}")
    for p, r in rows.items():
        print(f"  {p:28s} mean {r['mean']:.4g}  std {r['std']:.3g}  5-95 % {r['q05']:.4g}-{r['q95']:.4g}")
    return 0


def run(args: CalibrateArgs) -> int:
    if args.show is not None:
        return show(args.show, args.json)
    if args.compare:
        return run_compare(args)
    from flysquirrel.experiments.calibrate import CalibrationConfig, Likelihood

    budget = {"walkers": args.walkers, "steps": args.steps, "sobol_base": args.sobol_base, "thin_to": args.thin_to,
              "compile": args.compile}
    if args.quick:
        budget |= QUICK
        if args.model == "v3":  # emcee needs 2 x the 12 parameters
            budget["walkers"] = 24
    from flysquirrel.experiments.calibration.likelihood import SIGMA_GAIN_V3_M_S

    sigma_gain = args.sigma_gain_m_s if args.sigma_gain_m_s is not None else (
        SIGMA_GAIN_V3_M_S if args.model == "v3" else Likelihood().sigma_gain_m_s)
    cfg = CalibrationConfig(**budget, move=args.move, seed=args.seed, model=args.model,
                            chain_file=None if args.chain_file is None else str(args.chain_file),
                            likelihood=Likelihood(args.sigma_nominal_rel, sigma_gain))
    flight = args.flight
    if args.model == "v3":
        from flysquirrel.config.flight import plausible_drone

        flight = plausible_drone(flight)
    if (args.package or args.docs) and args.model != "v2":
        from flysquirrel.errors import ConfigError

        raise ConfigError("--package and --docs write the defaults' source and its record, v2's until the defaults "
                          "switch (issue 17, item 6); drop them with --model v3")
    with run_folder(args.out, force=args.force, resumable=False, clear=False):  # locked until the end
        return _calibrate(args, cfg, flight)


def _calibrate(args: CalibrateArgs, cfg, flight) -> int:
    import torch

    from flysquirrel.experiments.calibrate import run_calibration
    from flysquirrel.experiments.calibration.posterior import packaged_path
    from flysquirrel.experiments.calibration.report import update_docs

    if args.docs and not (args.docs_dir / "calibration.md").is_file():
        from flysquirrel.errors import ConfigError

        raise ConfigError(f"--docs: {args.docs_dir / 'calibration.md'} not found; run from the repository root "
                          "or set --docs-dir")
    torch.set_num_threads(1)  # batches of a few hundred drones: one thread is fastest on the 2-core CPU
    from flysquirrel.plots.calibration import plot_corner, plot_sensitivity

    summary = run_calibration(flight, cfg, args.out, progress=_progress(sys.stderr.isatty() and not args.json),
                              plots=(plot_corner, plot_sensitivity))
    if args.package:
        target = packaged_path()
        write_bytes(target, (args.out / "posterior_thin.npz").read_bytes())
        say(f"packaged: {target}")
    if args.docs:
        for name in ("corner", "sensitivity"):
            write_bytes(args.docs_dir / "figures" / f"calibration-{name}.png", (args.out / f"{name}.png").read_bytes())
        write_bytes(args.docs_dir / "calibration.json", (args.out / "summary.json").read_bytes())
        update_docs(args.docs_dir / "calibration.md", summary)
        say(f"rewrote the generated section of {args.docs_dir / 'calibration.md'}, and "
            f"{args.docs_dir / 'calibration.json'}")
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print_summary(summary)
    print(f"written: {args.out}")
    return 0


def run_compare(args: CalibrateArgs) -> int:
    """--compare: each variant's log-evidence into --out (compare.json rewritten after each, compare.md)."""
    from flysquirrel.experiments.calibration.compare import VARIANTS
    from flysquirrel.experiments.calibration.likelihood import SIGMA_GAIN_V3_M_S, Likelihood

    names = args.variants or tuple(VARIANTS)
    lik = Likelihood(args.sigma_nominal_rel, args.sigma_gain_m_s if args.sigma_gain_m_s is not None
                     else SIGMA_GAIN_V3_M_S)
    with run_folder(args.out, force=args.force, resumable=False, clear=False):  # locked until the end
        return _compare(args, names, lik)


def _compare(args: CalibrateArgs, names, lik) -> int:
    import torch

    from flysquirrel.experiments.calibration.compare import compare_variants, comparison_markdown
    from flysquirrel.io import write_json, write_text

    torch.set_num_threads(1)
    results: list[dict] = []

    def done(r: dict) -> None:
        results.append(r)
        write_json(args.out / "compare.json", {"command": " ".join(sys.argv), "likelihood": {
            "sigma_nominal_rel": lik.sigma_nominal_rel, "sigma_gain_m_s": lik.sigma_gain_m_s}, "results": results})
        write_text(args.out / "compare.md", comparison_markdown(results, lik.targets, lik.sigmas))
        say(f"{r['variant']}: log Z {r['logz']:.2f} +- {r['logz_err']:.2f}, {r['ncall']} calls, {r['wall_s']:.0f} s")

    t0 = time.perf_counter()

    def progress(batches: int, calls: int) -> None:
        say(f"[{time.perf_counter() - t0:6.0f} s] {batches} batches, {calls} likelihood calls")

    compare_variants(names, on_result=done, nlive=args.nlive, seed=args.seed, likelihood=lik, compile=args.compile,
                     base=args.flight, progress=progress)
    print((args.out / "compare.md").read_text())
    return 0


def print_summary(summary: dict) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 200)
    table = Table(title="posterior (mean, 5-95 %) and prior")
    for col in ("parameter", "mean", "5 %", "95 %", "prior 5-95 %", "post/prior std", "median's prior q", "informed"):
        table.add_column(col, justify="right")
    for r in summary["params"]:
        p = r["prior"]
        table.add_row(r["param"], f"{r['mean']:.4g}", f"{r['q05']:.4g}", f"{r['q95']:.4g}",
                      f"{p['q05']:.3g}-{p['q95']:.3g}", f"{r['std_ratio']:.2f}",
                      f"{100 * r['prior_quantile_of_median']:.1f} %", "yes" if r["identified"] else "prior")
    console.print(table)
    cells = Table(title="cells at the posterior mean [m/s]")
    for col in ("cell", "paper", "sigma", "at mean", "error %", "predictive 5-95 %"):
        cells.add_column(col, justify="right")
    for c in summary["cells"]:
        cells.add_row(c["cell"], f"{c['paper']:.4f}", f"{c['sigma']:.3f}", f"{c['at_mean']:.4f}",
                      f"{c['error_at_mean_pct']:+.1f}", f"{c['predictive_q05']:.3f}-{c['predictive_q95']:.3f}")
    console.print(cells)
    s = summary["sampler"]
    ess = "n/a" if s["effective_samples"] is None else f"{s['effective_samples']:.0f}"
    tau = s["autocorr_time_max"]
    tau = "n/a" if tau is None or tau != tau else f"{tau:.1f}"
    console.print(escape(
        f"acceptance {s['acceptance_mean']:.2f}; largest autocorrelation time {tau} steps; "
        f"{s['samples']} samples, ~{ess} effective; converged: {s['converged']}; "
        f"wall {summary['timing_s']['total']:.0f} s"))
    for note in summary["notes"]:
        console.print(escape(note))
