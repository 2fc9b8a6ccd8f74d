"""The layering holds, every import counts, and the check catches deliberate bad imports."""
from __future__ import annotations

import pytest

from tests.helpers.layers import ALLOWED, FIRST_PARTY, ROOT, imports_of, module_name, modules, package_of, violations

# a probe module's path in each package below the facades (nothing is written there)
PROBES = {package: ROOT / package.replace(".", "/") / "_layer_probe.py" for package in ALLOWED
          if package not in {"rig", "protocols"}}


def test_no_module_imports_a_layer_above_its_own():
    assert violations() == []


def test_a_lower_layer_importing_the_cli_fails_the_check():
    bad = PROBES["rig.core"]
    found = violations(sources={bad: "from rig.cli.common import Progress\n"})
    assert found == ["rig/core/_layer_probe.py:1: rig.core imports rig.cli.common (rig.cli is not below it)"]


def test_from_rig_import_open_in_core_fails_the_check():
    """`rig` is the facades' layer, on top: `from rig import open` is no shortcut past the rules."""
    found = violations(sources={PROBES["rig.core"]: "from rig import open\n"})
    assert found == ["rig/core/_layer_probe.py:1: rig.core imports rig (rig is not below it)",
                     "rig/core/_layer_probe.py:1: rig.core imports rig.open (rig is not below it)"]


@pytest.mark.parametrize("package", sorted(PROBES))
@pytest.mark.parametrize("source", ["import rig\n", "from rig import __version__\n", "from rig.profiles import dwell\n",
                                    "def f():\n    import rig.units\n"])
def test_importing_the_top_package_fails_from_every_layer(package, source):
    found = violations(sources={PROBES[package]: source})
    assert found and all(f"{package} imports rig" in line and "(rig is not below it)" in line for line in found)


def test_protocol_scripts_may_import_the_facades_only():
    probe = ROOT / "protocols" / "_layer_probe.py"
    assert violations(sources={probe: "from rig.profiles import dwell\nfrom rig.units import um\n"}) == []
    assert violations(sources={probe: "from rig.run.runner import Runner\n"}) == [
        "protocols/_layer_probe.py:1: protocols imports rig.run.runner (rig.run is not below it)"]


def test_drivers_and_estimator_import_no_rig():
    for package in ("drivers", "estimator"):
        found = violations(sources={PROBES[package]: "def f():\n    import rig.log.reader\n"})  # function-level counts
        assert len(found) == 1, found


def test_every_package_may_import_the_error_tree():
    assert all(violations(sources={probe: "from ground.errors import BadInput\n"}) == [] for probe in PROBES.values())


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One cycle of a directed graph as a path, or None."""
    done, stack = set(), []

    def visit(node: str) -> list[str] | None:
        if node in stack:
            return stack[stack.index(node):] + [node]
        if node in done:
            return None
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if (found := visit(nxt)) is not None:
                return found
        stack.pop()
        done.add(node)
        return None

    for node in sorted(edges):
        if (found := visit(node)) is not None:
            return found
    return None


def test_the_import_graph_has_no_cycles_between_packages():
    """Package-level graph of every first-party import: acyclic (a package's own modules aside), no edge discarded."""
    edges: dict[str, set[str]] = {}
    for path in modules():
        own = package_of(module_name(path))
        edges.setdefault(own, set()).update(package_of(m) for _, m in imports_of(path))
    for node in edges:
        edges[node].discard(node)
    assert _cycle(edges) is None, f"import cycle: {' -> '.join(_cycle(edges))}"


def test_no_two_modules_import_each_other():
    """Module-level graph, every import (function-level and TYPE_CHECKING ones too): acyclic."""
    names = {module_name(path) for path in modules()}
    edges: dict[str, set[str]] = {}
    for path in modules():
        own = module_name(path)
        for _, imported in imports_of(path):
            target = imported if imported in names else imported.rpartition(".")[0]  # `from pkg.mod import name`
            if target in names and target != own and not own.startswith(target + "."):  # a package's __init__ aside
                edges.setdefault(own, set()).add(target)
    assert _cycle(edges) is None, f"import cycle: {' -> '.join(_cycle(edges))}"


def test_the_cycle_check_finds_a_circle():
    assert _cycle({"a": {"b"}, "b": {"a"}}) == ["a", "b", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None
    assert set(FIRST_PARTY) <= set(ALLOWED)
