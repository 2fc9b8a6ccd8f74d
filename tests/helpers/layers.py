"""The import rules of the house, as data: which packages a package may import.

Layers, top to bottom: the facades protocol scripts import (`rig`, `rig.profiles`, `rig.protocol`,
`rig.units`: the top package, importable by protocol scripts and tests only); rig.cli and rig.api;
the pipelines rig.run and rig.offline; the live view rig.live they feed; rig.report; rig.log; rig.core;
then drivers and estimator (simulators: development tools beside them); `ground` (the one error
tree and the one registry row) at the very bottom. A module may import its own package and anything below it, never above
or sideways between the pipelines; only rig.cli imports rig.cli. Every import counts, the
function-level ones and `from rig import NAME` too."""
from __future__ import annotations

import ast
import functools
from pathlib import Path

from tests.helpers import ROOT


GROUND = {"ground"}  # the error tree and the registry row: every package may import it
# package -> the packages it may import besides itself and GROUND (the stdlib and third parties always)
ALLOWED: dict[str, set[str]] = {
    "rig": {"rig.run", "rig.core", "rig.api"},  # the facades protocol scripts import; the lazy API
    "rig.cli": {"rig.api", "rig.run", "rig.offline", "rig.live", "rig.report", "rig.log", "rig.core", "drivers",
                "estimator", "simulators"},
    "rig.api": {"rig.run", "rig.offline", "rig.live", "rig.report", "rig.log", "rig.core", "drivers",
                "estimator"},  # the Python API, beside the CLI: library calls without argparse
    "rig.run": {"rig.live", "rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.offline": {"rig.live", "rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.live": {"rig.report", "rig.log", "rig.core", "drivers", "estimator"},
    "rig.report": {"rig.core"},
    "rig.log": {"rig.core", "drivers"},
    "rig.core": {"drivers", "estimator"},
    "drivers": set(),
    "estimator": set(),
    "simulators": {"drivers", "estimator"},  # the foreign corpus renders with drivers.sim, fits with estimator.models
    "ground": set(),
    "protocols": {"rig"},  # protocol scripts: the facades only
}
FIRST_PARTY = ("ground", "rig", "drivers", "estimator", "simulators", "protocols")
RIG_PACKAGES = {"cli", "api", "run", "offline", "live", "report", "log", "core"}


def package_of(module: str) -> str:
    """The layer a dotted module name belongs to: rig.<sub> for rig's packages, `rig` for the top
    package and its facade modules (rig.profiles, rig.protocol, rig.units, rig.open...), else the top name."""
    parts = module.split(".")
    if parts[0] == "rig" and len(parts) > 1 and parts[1] in RIG_PACKAGES:
        return ".".join(parts[:2])
    return parts[0]


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path, source: str | None = None) -> list[tuple[int, str]]:
    """(line, imported module) of every first-party import, at any depth (function-level ones too).
    `source`: the module's text, when it is not (yet) the file's."""
    return list(_imports_in(str(path), path.read_text() if source is None else source))


@functools.lru_cache(maxsize=4096)
def _imports_in(filename: str, source: str) -> tuple[tuple[int, str], ...]:
    """imports_of of one text, cached by the text itself (an edited file is parsed anew): the three
    whole-tree checks of tests/house/test_layers.py parse every module once between them."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
            found += [(node.lineno, f"{node.module}.{a.name}") for a in node.names if node.module == "rig"]
    return tuple((line, m) for line, m in found if m.split(".")[0] in FIRST_PARTY)


def modules() -> list[Path]:
    """Every first-party module the rules cover."""
    return [p for top in FIRST_PARTY for p in (ROOT / top).rglob("*.py")]


def violations(paths: list[Path] | None = None, sources: dict[Path, str] | None = None) -> list[str]:
    """One line per import that breaks ALLOWED. `sources`: synthetic module texts by path (a test's
    probe, nothing written to the tree)."""
    sources = sources or {}
    if paths is None:
        paths = modules() if not sources else list(sources)
    out = []
    for path in paths:
        own = package_of(module_name(path))
        for line, imported in imports_of(path, sources.get(path)):
            target = package_of(imported)
            if target != own and target not in ALLOWED[own] | GROUND:
                out.append(f"{path.relative_to(ROOT)}:{line}: {own} imports {imported} ({target} is not below it)")
    return out
