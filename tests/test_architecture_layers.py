"""The floors of docs/architecture.md, checked on the import graph (module-level and function-level imports alike).

A module may import its own package, a package on a lower floor, or a sibling on its floor along an arrow of
``SIBLING_ARROWS``. Anything else (an arrow up, or two packages on one floor that import each other) fails with the
importing file, its line and the imported module.
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Package (the first two name parts, or a top-level module) -> floor. data_tools is a client of the library floors;
# the pipeline calls its functions (pack_dataset, fit_anchors, ...), so it sits just under the pipeline / cli floor.
FLOORS = {
    "lad_drive": 0, "lad_drive.constants": 0, "lad_drive.errors": 0, "lad_drive.config": 0, "lad_drive.seeding": 0,
    "lad_drive.fingerprints": 0, "lad_drive.subcommands": 0, "lad_drive.parts": 0, "lad_drive.atomic": 0,
    "lad_drive.schemas": 0,
    "lad_drive.data": 1,
    "lad_drive.models": 2,
    "lad_drive.training": 3, "lad_drive.eval": 3, "lad_drive.agent": 3, "lad_drive.sim": 3,
    "data_tools": 4,
    "lad_drive.pipeline": 5, "lad_drive.cli": 5, "lad_drive.reproduce": 5,
}
# The only imports between siblings of one floor: the config raises ConfigError and stores the schemas; stamps are written atomically;
# training logs the evaluation metrics and plots; the closed loop drives the agent in the world, whose observation
# types the agent reads; `lad-train` runs the pipeline; the study sweeps it.
SIBLING_ARROWS = {
    ("lad_drive.config", "lad_drive.errors"), ("lad_drive.config", "lad_drive.schemas"), ("lad_drive.parts", "lad_drive.errors"),
    ("lad_drive.fingerprints", "lad_drive.atomic"),
    ("lad_drive.training", "lad_drive.eval"),
    ("lad_drive.eval", "lad_drive.agent"), ("lad_drive.eval", "lad_drive.sim"), ("lad_drive.agent", "lad_drive.sim"),
    ("lad_drive.cli", "lad_drive.pipeline"), ("lad_drive.reproduce", "lad_drive.pipeline"),
}


def _modules() -> dict[str, Path]:
    modules = {}
    for package in ("lad_drive", "data_tools"):
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def _package(module: str) -> str:
    if module.startswith("data_tools"):
        return "data_tools"
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else parts[0]


def _imports(module: str, path: Path, modules: dict[str, Path]):
    """``(line, imported module)`` for every import of a project module anywhere in the file."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")[: len(module.split(".")) - node.level + (path.name == "__init__.py")]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # `from package import submodule` needs the submodule; `from module import name` the module
            names = [f"{target}.{alias.name}" if f"{target}.{alias.name}" in modules else target for alias in node.names]
        else:
            continue
        for name in names:
            while name and name not in modules:  # `import a.b.c` of a project module c, or a name inside a module
                name = name.rpartition(".")[0]
            if name and name != module:
                yield node.lineno, name


def _graph():
    modules = _modules()
    return modules, {m: sorted(set(_imports(m, p, modules))) for m, p in modules.items()}


def test_every_package_has_a_floor():
    modules, _ = _graph()
    missing = sorted({_package(m) for m in modules} - set(FLOORS))
    assert not missing, f"give these packages a floor in FLOORS and docs/architecture.md: {missing}"


def test_no_import_goes_up_a_floor_or_across_it_without_an_arrow():
    modules, graph = _graph()
    bad = []
    for module, imports in graph.items():
        src = _package(module)
        for line, target in imports:
            dst = _package(target)
            if src == dst or FLOORS[dst] < FLOORS[src] or (src, dst) in SIBLING_ARROWS:
                continue
            where = "up" if FLOORS[dst] > FLOORS[src] else "across"
            bad.append(f"{modules[module].relative_to(ROOT)}:{line} imports {target} ({where}: {src} is on floor "
                       f"{FLOORS[src]}, {dst} on floor {FLOORS[dst]})")
    assert not bad, "imports against the floors of docs/architecture.md:\n" + "\n".join(bad)


def test_sibling_arrows_and_modules_have_no_cycle():
    """No two modules import each other, directly or around a loop; the sibling arrows form no loop either."""
    _, graph = _graph()
    edges = {module: {target for _, target in imports} for module, imports in graph.items()}
    for a, b in SIBLING_ARROWS:
        edges.setdefault(f"<{a}>", set()).add(f"<{b}>")
    try:
        graphlib.TopologicalSorter(edges).prepare()
    except graphlib.CycleError as exc:
        raise AssertionError("import cycle: " + " -> ".join(reversed(exc.args[1]))) from None
