"""What a calibration costs and what the gain cells' sigma must hold (issue 17, docs/calibration.md).

- `likelihood_cost`: wall seconds per batch of the compiled (or eager) cell model at one batch size, i.e.
  per emcee half-step (walkers / 2 members), after the compilation; with the chain length emcee's rule
  asks for (kept steps >= 50 tau) it gives the run's CPU minutes:
      minutes = (burn + 50 tau) x 2 batches per step x seconds per batch / 60.
- `thrust_sensitivity`: S = d(v_B - v_E) / d(thrust fraction) of the three nominal cells at a parameter set,
  by a central difference of +-2 % of the maximum thrust (in the prop model: of C_T). A thrust difference
  delta between the flights behind two means (battery sag) moves a measured gain by S delta.
"""

from __future__ import annotations

import time

import numpy as np

from flysquirrel.config import FlightConfig
from flysquirrel.experiments.calibration.model import CellModel


def likelihood_cost(flight: FlightConfig, params: tuple[str, ...], theta: np.ndarray, *, batch_members: int,
                    repeats: int = 3, compile: bool = True) -> dict:
    """{"compile_s", "batch_s" (median of `repeats`), "member_s", "batch_members"} for batches of theta (D,)
    jittered by 1e-4 relative (so no two batches are identical)."""
    model = CellModel(flight, batch_members=batch_members, compile=compile, params=params)
    rng = np.random.default_rng(0)

    def batch() -> np.ndarray:
        return theta[None] * (1.0 + 1e-4 * rng.standard_normal((batch_members, len(theta))))

    t0 = time.perf_counter()
    model.simulate(batch())  # compiles (compile=True) and warms up
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.simulate(batch())
        times.append(time.perf_counter() - t0)
    batch_s = float(np.median(times))
    return {"compile_s": first - batch_s, "batch_s": batch_s, "member_s": batch_s / batch_members,
            "batch_members": batch_members, "repeats": repeats, "compiled": compile}


def chain_minutes(batch_s: float, tau_steps: float, burn_steps: int, rule: float = 50.0) -> float:
    """CPU minutes of burn + rule x tau steps at two batches per emcee step."""
    return (burn_steps + rule * tau_steps) * 2.0 * batch_s / 60.0


def thrust_sensitivity(flight: FlightConfig, params: tuple[str, ...], theta: np.ndarray,
                       rel_step: float = 0.02) -> np.ndarray:
    """S (3,) m/s per unit thrust fraction for the nominal cells (module docstring)."""
    name = "vehicle.prop_thrust_coef" if "vehicle.prop_thrust_coef" in params else "vehicle.thrust_max_n"
    k = params.index(name)
    up, down = theta.copy(), theta.copy()
    up[k] *= 1.0 + rel_step
    down[k] *= 1.0 - rel_step
    cells = CellModel(flight, batch_members=2, params=params).simulate(np.stack((up, down)))["cells"]
    return (cells[0, :3] - cells[1, :3]) / (2.0 * rel_step)
