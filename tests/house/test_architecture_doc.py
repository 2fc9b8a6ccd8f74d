"""docs/architecture.md is the design: its layer picture is tests/helpers/layers.py's table, and every
module of rig's packages is named in its package's row of the module table."""
from __future__ import annotations

import re

from tests.helpers.layers import ALLOWED, ROOT

DOC = (ROOT / "docs" / "architecture.md").read_text()
PACKAGES = ("rig", "drivers", "estimator", "simulators", "ground")


def layer_picture() -> list[list[str]]:
    """The picture's rows, top to bottom: the package names each row starts with."""
    picture = DOC.split("## Layers", 1)[1].split("```", 2)[1]
    rows = []
    for line in picture.splitlines():
        names = []
        for token in line.split():
            token = token.strip(",")
            if token in ALLOWED:
                names.append(token)
            elif "/" not in token:  # rig.profiles/protocol/units: the facades, of the `rig` layer
                break
        if names:
            rows.append(names)
    return rows


def module_rows() -> dict[str, str]:
    """Package -> its row of the module table."""
    rows = {}
    for line in DOC.splitlines():
        found = re.match(r"\| `([a-z.]+)` \|(.*)\|(.*)\|$", line)
        if found:
            rows[found.group(1)] = found.group(2)
    return rows


def test_the_picture_names_every_layer_of_the_table_once():
    pictured = [name for row in layer_picture() for name in row]
    assert sorted(pictured) == sorted(set(pictured)), pictured
    assert set(pictured) == set(ALLOWED) - {"protocols"}


def test_the_picture_stacks_each_layer_above_what_it_may_import():
    row_of = {name: i for i, row in enumerate(layer_picture()) for name in row}
    wrong = [f"{package} (row {row_of[package]}) may import {below} (row {row_of[below]})"
             for package, allowed in ALLOWED.items() if package in row_of
             for below in allowed if below in row_of and row_of[below] <= row_of[package]]
    assert wrong == []


def layer_of(parts: tuple[str, ...]) -> str:
    if parts[0] == "rig" and len(parts) > 2:
        return f"rig.{parts[1]}"
    return parts[0]


def test_every_module_is_named_in_its_package_row():
    rows = module_rows()
    missing = []
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            rel = path.relative_to(ROOT)
            if path.name in ("__init__.py", "__main__.py") or "_layer_probe" in path.name:
                continue
            sub = ".".join(rel.parts[:2])  # a sub-package with a row of its own (simulators.foreign)
            row = rows.get(sub if len(rel.parts) > 2 and sub in rows else layer_of(rel.parts), "")
            if f"`{path.stem}`" not in row and f"{path.stem}`" not in row and f"`{path.stem} " not in row:
                missing.append(str(rel))
    assert missing == [], "modules not named in docs/architecture.md's table: " + ", ".join(missing)
