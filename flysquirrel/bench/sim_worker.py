"""Worker of `flysquirrel bench sim` (`bench.sim`): one configuration in its own process, prints one JSON line.

usage: python -m flysquirrel.bench.sim_worker N SUBSTEPS eager|compiled SECONDS THREADS DEVICE [K [brake|family]]

The step is `build_step_fn(model, compile=...)` of the default flight model, as the env uses it, from
a perturbed start (moving, tilted, wings half open) so that the aero and the clipping are exercised;
with K (steps per call) > 1, `sim.multistep.build_multistep_fn`: K control periods in one call (one graph).
call_us is the wall time of one call (K steps); at N = 1 it is nearly all the fixed cost of a call.
Task family: the maneuver family's bank (91 references, drawn per env) and per-env masses and servo rates
(sim.params.VehicleParams), an input of the same step, as the family's env flies it.
Throughput is measured in windows of ~0.2 s; on a shared machine the median window is the typical
speed, the best window the least disturbed one, and the CPU-time rate (env-steps per second of
process CPU time, user + system) the one that other processes' time slices do not dilute. Peak
memory is the process's maximum RSS, compilation included.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import sys
import time

_WINDOW_S = 0.2


def main() -> None:
    n, substeps, mode, seconds, threads, device = sys.argv[1:7]
    n, substeps, seconds, threads = int(n), int(substeps), float(seconds), int(threads)
    k = int(sys.argv[7]) if len(sys.argv) > 7 else 1
    task = sys.argv[8] if len(sys.argv) > 8 else "brake"
    import torch

    from flysquirrel.config import FlightConfig, SimConfig
    from flysquirrel.sim.flight import FlightModel, FlightState, build_step_fn
    from flysquirrel.sim.multistep import build_multistep_fn
    from flysquirrel.sim.rotation import component_major, quat_exp

    torch.set_num_threads(threads)
    cfg = FlightConfig(sim=SimConfig(substeps=substeps, device=device))
    gen = torch.Generator(device=device).manual_seed(0)
    extra = ()  # the step's per-env vehicle parameters (the family's)
    if task == "family":
        from flysquirrel.config import ManeuverConfig
        from flysquirrel.sim.params import VehicleParams
        from flysquirrel.tasks.family import maneuver_model

        model = maneuver_model(cfg, ManeuverConfig(), device=device)
        ref_idx = torch.randint(0, len(model.times), (n,), device=device, generator=gen)
        u = torch.rand(n, 2, device=device, generator=gen)
        extra = (VehicleParams.scaled(model.dyn, 0.9 + 0.2 * u[:, 0], 0.7 + 0.6 * u[:, 1]),)
    else:
        model = FlightModel.build(cfg, (2.0,), device=device)
        ref_idx = torch.zeros(n, dtype=torch.long, device=device)
    fs = FlightState.initial(model, ref_idx)
    v = fs.vehicle
    vehicle = v.replace(
        vel_w=component_major(torch.randn(n, 3, device=device, generator=gen)),
        quat_wb=quat_exp(0.2 * torch.randn(n, 3, device=device, generator=gen)),
        wing_opening=torch.full((n,), 0.5, device=device),
    )
    fs = FlightState(vehicle=vehicle, ctrl=fs.ctrl, step=fs.step, dur_idx=fs.dur_idx)
    wing = torch.full((n,), 0.5, device=device)
    coef = component_major(torch.ones(n, 2, device=device))
    wind = component_major(torch.zeros(n, 3, device=device))
    if k == 1:
        step = build_step_fn(model, compile=mode == "compiled")
    else:
        multi = build_multistep_fn(model, steps=k, compile=mode == "compiled")

        def step(fs, wing, coef, wind):
            return multi(fs, wing, coef, wind), None, None

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    t0 = time.perf_counter()
    for _ in range(3):  # warm-up (and compilation)
        fs, _, _ = step(fs, wing, coef, wind, *extra)
    sync()
    warmup_s = time.perf_counter() - t0

    rates, cpu_rates, total_steps, chunk = [], [], 0, max(1, 10 // k)
    t_start = time.perf_counter()
    while time.perf_counter() - t_start < seconds or len(rates) < 3:
        steps, w0, c0 = 0, time.perf_counter(), time.process_time()
        while time.perf_counter() - w0 < _WINDOW_S:
            for _ in range(chunk):
                fs, _, _ = step(fs, wing, coef, wind, *extra)
            fs.step.zero_()  # stay inside the reference, as an env's reset does
            steps += chunk * k
        sync()
        rates.append(n * steps / (time.perf_counter() - w0))
        cpu_rates.append(n * steps / max(time.process_time() - c0, 1e-9))
        total_steps += steps
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    median = statistics.median(rates)
    print(
        json.dumps(
            {
                "task": task,
                "num_envs": n,
                "substeps": substeps,
                "mode": mode,
                "steps_per_call": k,
                "device": device,
                "threads": threads,
                "env_steps_per_s": median,
                "env_steps_per_s_best": max(rates),
                "step_us": n / median * 1e6,
                "call_us": n * k / median * 1e6,
                "cpu_env_steps_per_s": statistics.median(cpu_rates),
                "peak_mem_mb": peak_kb / 1024.0,
                "warmup_s": warmup_s,
                "steps": total_steps,
                "finite": bool(torch.isfinite(fs.vehicle.vel_w).all()),
                "malloc_env": {k: v for k, v in os.environ.items() if k.startswith("MALLOC_")},
            }
        )
    )


if __name__ == "__main__":
    main()
