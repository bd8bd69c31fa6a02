"""Worker of `flysquirrel bench sim`: one configuration, prints one JSON line.

usage: python -m flysquirrel.bench_sim N SUBSTEPS eager|compiled SECONDS THREADS DEVICE
"""

from __future__ import annotations

import json
import resource
import sys
import time


def main() -> None:
    n, substeps, mode, seconds, threads, device = sys.argv[1:7]
    n, substeps, seconds, threads = int(n), int(substeps), float(seconds), int(threads)
    import torch

    from flysquirrel.config import FlightConfig, SimConfig
    from flysquirrel.sim.flight import FlightModel, FlightState, flight_step

    torch.set_num_threads(threads)
    cfg = FlightConfig(sim=SimConfig(substeps=substeps, device=device))
    model = FlightModel.build(cfg, (2.0,), device=device)
    dur_idx = torch.zeros(n, dtype=torch.long, device=device)
    fs = FlightState.initial(model, dur_idx)
    wing = torch.zeros(n, device=device)
    coef = torch.ones(n, 2, device=device)
    wind = torch.zeros(n, 3, device=device)
    step = torch.compile(flight_step, dynamic=False) if mode == "compiled" else flight_step
    t0 = time.perf_counter()
    for _ in range(3):  # warm-up (and compilation)
        fs, _, _ = step(fs, wing, coef, wind, model=model)
    warmup_s = time.perf_counter() - t0

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    steps = 0
    sync()
    t0 = time.perf_counter()
    while True:
        for _ in range(20):
            fs, _, _ = step(fs, wing, coef, wind, model=model)
            # keep the episode inside the reference: restart the step counter, as an env does
        fs.step.zero_()
        steps += 20
        sync()
        elapsed = time.perf_counter() - t0
        if elapsed >= seconds:
            break
    peak_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "num_envs": n,
                "substeps": substeps,
                "mode": mode,
                "device": device,
                "threads": threads,
                "env_steps_per_s": n * steps / elapsed,
                "step_us": elapsed / steps * 1e6,
                "peak_mem_mb": peak_kb / 1024.0,
                "warmup_s": warmup_s,
            }
        )
    )


if __name__ == "__main__":
    main()
