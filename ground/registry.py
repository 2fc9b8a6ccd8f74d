"""The one registry form: a table `{name: Entry}` whose rows name where a class lives, so listing
the names (for --help) imports nothing heavy, and loading one imports only its module."""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Mapping

from ground.errors import BadInput


@dataclass(frozen=True)
class Entry:
    """One row: the module and class (or function) of a registered thing, its one-line help, and whatever else
    its table records (`extra`, e.g. an estimator's `rig compare` variants)."""

    module: str
    attr: str  # the class (or function) in module
    help: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def load(self) -> Any:
        return getattr(importlib.import_module(self.module), self.attr)


def lookup(table: Mapping[str, Entry], name: Any, kind: str) -> Entry:
    """The row named `name`; an unknown name is a BadInput naming the known ones."""
    try:
        return table[name]
    except (KeyError, TypeError):
        raise BadInput(f"unknown {kind} '{name}' (known: {', '.join(table)})") from None


def help_text(table: Mapping[str, Entry], default: str | None = None) -> str:
    """The names of a table for a --help line, with their help where rows have it: generated, not kept by hand."""
    names = ", ".join(f"{name} ({row.help})" if row.help else name for name, row in table.items())
    return names + (f" (default: {default})" if default else "")
