"""Two runs' results.json, key by key: every value that differs, apart from when and how fast each ran.

    python -m flysquirrel.pipeline.compare RUN_A/results.json RUN_B/results.json

Prints the number of differences per top-level key (and the first few paths) and exits 0 when the two agree in
every number, 1 otherwise. It is how `reproduce --ray local` was checked against the process pool, and how a rerun
is checked against a recorded run (README, Reproducibility): exact equality, which holds on one machine and build.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

IGNORED = ("created_utc", "stage_timings_s", "wall_s", "iteration_s")
"""Path parts that say when or how fast a run ran, not what it computed."""


def differences(a: object, b: object, path: str = "") -> list[tuple[str, str]]:
    """(path, what) for every leaf where a and b differ (dict keys, list lengths, values), IGNORED paths left out."""
    if any(part in path for part in IGNORED):
        return []
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append((f"{path}/{k}", f"missing in {'a' if k not in a else 'b'}"))
            else:
                out += differences(a[k], b[k], f"{path}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [(path, f"length {len(a)} vs {len(b)}")]
        return [d for i, (u, v) in enumerate(zip(a, b, strict=True)) for d in differences(u, v, f"{path}[{i}]")]
    return [] if a == b else [(path, f"{a!r} vs {b!r}")]


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print("usage: python -m flysquirrel.pipeline.compare A/results.json B/results.json", file=sys.stderr)
        return 2
    a, b = (json.loads(Path(p).read_text()) for p in argv)
    found = differences(a, b)
    for key in sorted(set(a) | set(b)):
        mine = [d for d in found if d[0].startswith(f"/{key}")]
        print(f"{key}: {len(mine)} differences")
        for d in mine[:8]:
            print(f"    {d[0]}: {d[1]}")
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
