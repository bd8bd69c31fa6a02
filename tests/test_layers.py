"""The package's layering (README, Architecture): data flows down, nothing imports upward.

Every `import flysquirrel.X` / `from flysquirrel.X import` of every module, function-local ones included,
must name a module of the same or a lower layer. Within a layer the modules may use each other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "flysquirrel"
LAYERS = (
    ("errors", "io", "paper", "runfolder"),
    ("config",),
    ("sim",),
    ("env", "rollout"),
    ("demos",),
    ("learn",),
    ("eval",),
    ("experiments",),
    ("plots",),
    ("gym", "sb3"),  # gymnasium's entry points draw the plots' side view; sb3 adapts the gym env for SB3
    ("pipeline",),
    ("report",),
    ("bench",),
    ("commands", "cli"),
)
RANK = {name: i for i, names in enumerate(LAYERS) for name in names}


def _top(module: str) -> str:
    """flysquirrel.sim.dynamics -> sim; flysquirrel -> ''."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("flysquirrel"):
            if node.module == "flysquirrel":  # from flysquirrel import paper
                out += [(node.lineno, f"flysquirrel.{a.name}") for a in node.names]
            else:
                out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("flysquirrel.")]
    return out


MODULES = sorted(p for p in PACKAGE.rglob("*.py"))


def test_every_package_part_has_a_layer():
    parts = {p.relative_to(PACKAGE).parts[0].removesuffix(".py") for p in MODULES} - {"__init__", "__main__"}
    assert parts <= set(RANK), f"modules without a layer: {sorted(parts - set(RANK))}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_no_import_from_a_higher_layer(path):
    own = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
    if own == "__init__":
        return
    upward = [(line, mod) for line, mod in _imports(path) if RANK.get(_top(mod), -1) > RANK[own]]
    assert not upward, f"{path.name} ({own}, layer {RANK[own]}) imports upward: {upward}"
