"""The import rules of the house, as data: which packages a package may import.

Layers, top to bottom: rig.cli; the pipelines rig.run and rig.offline; the live view rig.live
they feed; rig.report; rig.log and rig.core; then drivers and estimator at the ground (simulators: development tools beside them).
A module may import its own package and anything below it, never above or sideways between the
pipelines; only rig.cli imports rig.cli."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# package -> the packages it may import besides itself (the stdlib and third parties always)
ALLOWED: dict[str, set[str]] = {
    "rig.cli": {"rig", "rig.api", "rig.run", "rig.offline", "rig.live", "rig.report", "rig.log", "rig.core", "drivers",
                "estimator", "simulators"},
    "rig.api": {"rig", "rig.run", "rig.offline", "rig.live", "rig.report", "rig.log", "rig.core", "drivers",
                "estimator"},  # the Python API, beside the CLI: library calls without argparse
    "rig.run": {"rig", "rig.live", "rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.offline": {"rig", "rig.live", "rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.live": {"rig", "rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.report": {"rig", "rig.core"},
    "rig.log": {"rig", "rig.core", "drivers"},
    "rig.core": {"rig", "drivers", "estimator"},
    "rig": {"rig", "rig.run", "rig.core", "rig.api"},  # the facades protocol scripts import; the lazy API
    "drivers": {"drivers"},
    "estimator": {"estimator"},
    "simulators": {"simulators", "drivers", "estimator"},  # the foreign corpus renders with drivers.sim, fits models
}
FIRST_PARTY = ("rig", "drivers", "estimator", "simulators")


def package_of(module: str) -> str:
    """The layer a dotted module name belongs to: rig.<sub> for rig's packages, else the top name."""
    parts = module.split(".")
    if parts[0] == "rig" and len(parts) > 1 and parts[1] in {"cli", "api", "run", "offline", "live", "report", "log", "core"}:
        return ".".join(parts[:2])
    return parts[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, str]]:
    """(line, imported module) of every first-party import, at any depth (function-level ones too)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if node.module == "rig"]
    return [(line, m) for line, m in found if m.split(".")[0] in FIRST_PARTY]


def violations(paths: list[Path] | None = None) -> list[str]:
    """One line per import that breaks ALLOWED."""
    if paths is None:
        paths = [p for top in FIRST_PARTY for p in (ROOT / top).rglob("*.py")]
    out = []
    for path in paths:
        own = package_of(module_name(path))
        for line, imported in imports_of(path):
            target = package_of(imported)
            if target != own and target not in ALLOWED[own]:
                out.append(f"{path.relative_to(ROOT)}:{line}: {own} imports {imported} ({target} is not below it)")
    return out
