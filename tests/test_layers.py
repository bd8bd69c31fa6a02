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
    ("tasks",),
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


def _runtime_imports(path: Path) -> list[str]:
    """The flysquirrel modules `path` imports at run time (function-local ones included; the annotation-only
    imports under `if TYPE_CHECKING:` left out), each resolved to a module file: `from flysquirrel.a import b`
    names flysquirrel.a.b when that is a module, else flysquirrel.a."""
    tree = ast.parse(path.read_text())
    typing_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and getattr(node.test, "id", getattr(node.test, "attr", None)) == "TYPE_CHECKING"
                   for n in ast.walk(node)}
    out = []
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("flysquirrel"):
            subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in MODULE_NAMES]
            out += subs if len(subs) == len(node.names) else [*subs, node.module]
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names if a.name.startswith("flysquirrel.")]
    return [m for m in out if m in MODULE_NAMES]


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULE_NAMES = {_module_name(p) for p in MODULES}


def test_no_import_cycles():
    # a package's __init__ re-exports its modules; a module importing its own package's names through it
    # (from flysquirrel.config import X inside flysquirrel/config/) is not a cycle of the code, so an edge from
    # a package to its own submodules is left out
    graph = {}
    for path in MODULES:
        name = _module_name(path)
        own_package = path.name == "__init__.py"
        graph[name] = {m for m in _runtime_imports(path) if m != name
                       and not (own_package and m.startswith(name + "."))}
    cycles, seen = [], set()

    def walk(node: str, stack: list[str]) -> None:
        if node in stack:
            cycles.append(stack[stack.index(node):] + [node])
            return
        if node in seen:
            return
        seen.add(node)
        for nxt in sorted(graph.get(node, ())):
            walk(nxt, [*stack, node])

    for name in sorted(graph):
        walk(name, [])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles[:5])
