"""The layering holds, and the check catches a deliberate bad import."""
from __future__ import annotations


from layers import ROOT, violations


def test_no_module_imports_a_layer_above_its_own():
    assert violations() == []


def test_a_lower_layer_importing_the_cli_fails_the_check(tmp_path):
    bad = ROOT / "rig" / "core" / "_layer_probe.py"
    bad.write_text("from rig.cli.common import Progress\n")
    try:
        found = violations([bad])
    finally:
        bad.unlink()
    assert found == ["rig/core/_layer_probe.py:1: rig.core imports rig.cli.common (rig.cli is not below it)"]


def test_drivers_and_estimator_import_no_rig():
    probe = ROOT / "drivers" / "_layer_probe.py"
    probe.write_text("def f():\n    import rig.log.reader\n")  # a function-level import counts too
    try:
        assert len(violations([probe])) == 1
    finally:
        probe.unlink()


def test_the_import_graph_has_no_cycles_between_packages():
    """Package-level graph of first-party imports: acyclic (a package's own modules aside)."""
    from layers import FIRST_PARTY, imports_of, module_name, package_of

    edges: dict[str, set[str]] = {}
    for top in FIRST_PARTY:
        for path in (ROOT / top).rglob("*.py"):
            own = package_of(module_name(path))
            edges.setdefault(own, set()).update(package_of(m) for _, m in imports_of(path))
    for node in edges:
        edges[node].discard(node)
    edges["rig"].discard("rig.run")  # the facades re-export; rig.run's use of `rig` is __version__ only
    edges["rig"].discard("rig.core")
    edges["rig"].discard("rig.api")  # rig.open & co., imported on first use (module __getattr__)
    seen, stack = set(), []

    def visit(node: str) -> None:
        assert node not in stack, f"import cycle: {' -> '.join(stack + [node])}"
        if node in seen:
            return
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            visit(nxt)
        stack.pop()
        seen.add(node)

    for node in sorted(edges):
        visit(node)
