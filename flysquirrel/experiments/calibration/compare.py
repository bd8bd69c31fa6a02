"""Which explanation the six cells support: the log-evidence of structural variants of calibration v3 (issue 17).

Each variant is v3 (`model.PARAMS_V3` on `config.flight.plausible_drone`) with one structural choice changed:

    v3              roll/pitch gains free, attitude-priority mixer, vortex-ring dip of free depth, membrane CoG
    gains fixed     control.gain_scale = 1 (this project's gains (20, 20, 5), the v2 assumption)
    mixer clip      control.mixer 'clip' (each motor clipped, the paper's Eq. 9)
    no VRS dip      vehicle.vrs_depth = 0 (the bounded descent's cap alone)
    CoG: vehicle    vehicle.wing_cog_reading 'vehicle' (the paper's 27.6 mm is the vehicle's CoG retreat)

log Z = log int L(theta) p(theta) dtheta by nested sampling (dynesty's static sampler, multi-ellipsoid bounds,
random walks of `walks` steps from a live point, 'rwalk'; Skilling 2006, Speagle 2020). Random walks cost a
fixed number of calls per new point, all proposals of a queue walk in lockstep and every batch is full;
uniform sampling in the ellipsoids ('unif') stalls in 11-12 dimensions (a first run: no variant done in 32 min).
The likelihood and priors are v3's (`likelihood.py`,
`prior.PRIORS_V3`); a fixed parameter leaves the integral (its prior is a point). Differences of log Z are the
log Bayes factors (Kass & Raftery 1995, on 2 d log Z): below 1 "not worth more than a bare mention", 1-3
positive, 3-5 strong, above 5 very strong.

Batching: dynesty proposes `queue_size` points at once and evaluates the likelihood inside each proposal's
own loop (`UniformBoundSampler.sample`); `BatchPool.map` runs those proposals in threads that stop at each
likelihood call, so that every round of calls is one batch of the simulator (`CellModel.simulate`).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable

import numpy as np

from flysquirrel.config import FlightConfig
from flysquirrel.config.flight import plausible_drone, prop_thrust_n
from flysquirrel.errors import ConfigError
from flysquirrel.experiments.calibration.likelihood import SIGMA_GAIN_V3_M_S, Likelihood
from flysquirrel.experiments.calibration.model import PARAMS_V3, CellModel
from flysquirrel.experiments.calibration.prior import PRIORS_V3

VARIANTS: dict[str, dict] = {
    "v3": {},
    "gains fixed": {"fixed": {"control.gain_scale": 1.0}},
    "mixer clip": {"flight": {"control": {"mixer": "clip"}}},
    "no VRS dip": {"fixed": {"vehicle.vrs_depth": 0.0}},
    "CoG: vehicle": {"flight": {"vehicle": {"wing_cog_reading": "vehicle"}}},
}
"""The structural variants (module docstring): config changes and parameters held fixed."""


def variant_flight(name: str, base: FlightConfig | None = None) -> FlightConfig:
    """plausible_drone(base) with the variant's config changes."""
    if name not in VARIANTS:
        raise ConfigError(f"unknown variant {name!r}; use one of {', '.join(VARIANTS)}")
    flight = plausible_drone(base)
    for section, fields in VARIANTS[name].get("flight", {}).items():
        flight = dataclasses.replace(flight, **{section: dataclasses.replace(getattr(flight, section), **fields)})
    return flight


class BatchPool:
    """A `pool` for dynesty whose `map` turns the likelihood calls of many proposals into simulator batches.

    `loglike(v)` (handed to dynesty as the likelihood) blocks its calling thread; `map` runs every item in a
    thread and, each time all of them are blocked or done, evaluates the blocked points in one call of
    `evaluate(points (P, D)) -> log L (P,)`."""

    def __init__(self, evaluate: Callable[[np.ndarray], np.ndarray],
                 progress: Callable[[int, int], None] | None = None) -> None:
        self.evaluate = evaluate
        self.progress = progress  # progress(batches, calls) after every 50th batch
        self._cv = threading.Condition()
        self._pending: dict[int, np.ndarray] = {}
        self._results: dict[int, float] = {}
        self._active = 0
        self.batches = 0
        self.calls = 0

    def loglike(self, v: np.ndarray) -> float:
        tid = threading.get_ident()
        with self._cv:
            self._pending[tid] = np.array(v, dtype=np.float64)
            self._cv.notify_all()
            self._cv.wait_for(lambda: tid in self._results)
            return self._results.pop(tid)

    def map(self, func, iterable):
        items = list(iterable)
        out: list = [None] * len(items)
        errors: list[BaseException] = []

        def run(i: int, item) -> None:
            try:
                out[i] = func(item)
            except BaseException as err:  # re-raised in the caller's thread below
                errors.append(err)
            finally:
                with self._cv:
                    self._active -= 1
                    self._cv.notify_all()

        with self._cv:
            self._active = len(items)
        threads = [threading.Thread(target=run, args=(i, it), daemon=True) for i, it in enumerate(items)]
        for th in threads:
            th.start()
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._active == 0 or len(self._pending) == self._active)
                if self._active == 0:
                    break
                batch, self._pending = self._pending, {}
            values = self.evaluate(np.stack(list(batch.values())))  # outside the lock
            self.batches += 1
            self.calls += len(batch)
            if self.progress is not None and self.batches % 50 == 0:
                self.progress(self.batches, self.calls)
            with self._cv:
                self._results.update(zip(batch.keys(), values.tolist(), strict=True))
                self._cv.notify_all()
        for th in threads:
            th.join()
        if errors:
            raise errors[0]
        return out


def log_evidence(name: str, *, nlive: int = 64, dlogz: float = 0.5, queue_size: int = 16, seed: int = 0,
                 likelihood: Likelihood = Likelihood(0.03, SIGMA_GAIN_V3_M_S), compile: bool = True,
                 base: FlightConfig | None = None, maxcall: int | None = None,
                 cells: CellModel | None = None, sample: str = "rwalk", walks: int = 12,
                 progress: Callable[[int, int], None] | None = None) -> dict:
    """Nested sampling of one variant: {"variant", "logz", "logz_err", "free", "ncall", "batches", "wall_s",
    "map": {param: value}, "cells_at_map" (6,), "logl_max", "posterior_mean": {param: value}}. cells: a
    CellModel of this variant's flight config with batch_members = queue_size (reused: no second compilation)."""
    import dynesty

    flight = variant_flight(name, base)
    fixed = VARIANTS[name].get("fixed", {})
    free = [k for k, p in enumerate(PARAMS_V3) if p not in fixed]
    full0 = np.array([fixed.get(p, np.nan) for p in PARAMS_V3], dtype=np.float64)
    priors = [PRIORS_V3[k] for k in free]
    if cells is None:
        cells = CellModel(flight, batch_members=queue_size, compile=compile, params=PARAMS_V3)
    elif cells.flight != flight or cells.batch_members != queue_size or cells.params != PARAMS_V3:
        raise ConfigError(f"variant {name!r}: the CellModel given was built for another config or batch size")

    def expand(v: np.ndarray) -> np.ndarray:  # free (P, d) -> full (P, D)
        full = np.repeat(full0[None], len(v), axis=0)
        full[:, free] = v
        return full

    def evaluate(v: np.ndarray) -> np.ndarray:
        out = []
        for i in range(0, len(v), queue_size):
            c = cells.simulate(expand(v[i : i + queue_size]))["cells"]
            out.append(likelihood.log_likelihood(np.nan_to_num(c, nan=np.inf)))
        logl = np.concatenate(out)
        return np.where(np.isfinite(logl), logl, -1e300)  # dynesty needs finite values

    def prior_transform(u: np.ndarray) -> np.ndarray:
        return np.array([p.ppf(np.array([x]))[0] for p, x in zip(priors, u, strict=True)])

    pool = BatchPool(evaluate, progress)
    t0 = time.perf_counter()
    extra = {"walks": walks} if sample == "rwalk" else {}
    sampler = dynesty.NestedSampler(pool.loglike, prior_transform, len(free), nlive=nlive, bound="multi",
                                    sample=sample, pool=pool, queue_size=queue_size,
                                    rstate=np.random.default_rng(seed), **extra)
    sampler.run_nested(dlogz=dlogz, print_progress=False, maxcall=maxcall)
    res = sampler.results
    weights = np.exp(res.logwt - res.logz[-1])
    best = int(np.argmax(res.logl))
    theta_map = expand(res.samples[best][None])[0]
    mean = expand((weights[:, None] * res.samples).sum(axis=0)[None] / weights.sum())[0]
    v = flight.vehicle
    thrust_map = prop_thrust_n(thrust_coef=theta_map[PARAMS_V3.index("vehicle.prop_thrust_coef")],
                               rotor_radius_m=v.rotor_radius_m, rotor_speed_rad_s=v.rotor_speed_max_rad_s,
                               air_density_kg_m3=flight.aero.air_density_kg_m3)
    return {
        "variant": name, "thrust_max_n_at_map": float(thrust_map),
        "logz": float(res.logz[-1]), "logz_err": float(res.logzerr[-1]),
        "free": [PARAMS_V3[k] for k in free], "fixed": fixed, "nlive": nlive, "dlogz": dlogz, "sample": sample,
        "walks": walks if sample == "rwalk" else None,
        "ncall": int(np.sum(res.ncall)), "batches": pool.batches, "wall_s": time.perf_counter() - t0,
        "logl_max": float(res.logl[best]), "map": dict(zip(PARAMS_V3, theta_map.tolist(), strict=True)),
        "cells_at_map": cells.simulate(theta_map[None])["cells"][0].tolist(),
        "posterior_mean": dict(zip(PARAMS_V3, mean.tolist(), strict=True)),
        "information_nats": float(res.information[-1]),
    }


def compare_variants(names: tuple[str, ...] = tuple(VARIANTS), *,
                     on_result: Callable[[dict], None] | None = None, **kwargs) -> list[dict]:
    """`log_evidence` of each variant, one CellModel (one compilation) per distinct flight config; on_result(r)
    after each (to write results as they come)."""
    models: dict[FlightConfig, CellModel] = {}
    queue = kwargs.get("queue_size", 16)
    out = []
    for name in names:
        flight = variant_flight(name, kwargs.get("base"))
        if flight not in models:
            models[flight] = CellModel(flight, batch_members=queue, compile=kwargs.get("compile", True),
                                       params=PARAMS_V3)
        out.append(log_evidence(name, cells=models[flight], **kwargs))
        if on_result is not None:
            on_result(out[-1])
    return out


def comparison_markdown(results: list[dict], targets: np.ndarray, sigmas: np.ndarray) -> str:
    """The model-comparison table of docs/calibration.md from `compare_variants`' results."""
    ref = next((r["logz"] for r in results if r["variant"] == "v3"), results[0]["logz"])
    lines = ["| variant | free params | log Z | d log Z vs v3 | max log L | f_max at MAP [N] | gain scale at MAP | "
             "nominal at MAP (error %) | gains at MAP [m/s] | max abs z at MAP | calls |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        cells = np.asarray(r["cells_at_map"])
        err = 100 * (cells[:3] / targets[:3] - 1)
        m = r["map"]
        lines.append(
            f"| {r['variant']} | {len(r['free'])} | {r['logz']:.2f} ± {r['logz_err']:.2f} | {r['logz'] - ref:+.2f} | "
            f"{r['logl_max']:.2f} | {r.get('thrust_max_n_at_map', float('nan')):.2f} | {m['control.gain_scale']:.2f} | "
            + " / ".join(f"{c:.3f} ({e:+.1f})" for c, e in zip(cells[:3], err, strict=True)) + " | "
            + " / ".join(f"{c:.3f}" for c in cells[3:]) + f" | {np.max(np.abs((cells - targets) / sigmas)):.2f} | "
            f"{r['ncall']} |")
    return "\n".join(lines) + "\n"
