"""A driver spec's `?key=value` options, as a driver's from_spec reads them.

Each driver parses its own options (drivers.registry only splits the spec), so the rules for a
driver's options live beside the driver. SpecOptions makes the common shapes one line each and
rejects whatever the driver did not read, so a misspelt option is an error, never ignored.
"""
from __future__ import annotations

import math

from ground.errors import BadInput


class SpecError(BadInput):
    """A --stage/--camera spec that names no known driver or has bad options."""


class SpecOptions:
    """Read options by key (each read consumes it); done() refuses the ones left over."""

    def __init__(self, options: dict[str, str], where: str) -> None:
        self._options = dict(options)
        self._known: list[str] = []
        self.where = where

    def text(self, key: str, default: str | None = None) -> str | None:
        self._known.append(key)
        return self._options.pop(key, default)

    def number(self, key: str, default: float) -> float:
        """A finite float."""
        raw = self.text(key)
        if raw is None:
            return float(default)
        try:
            value = float(raw)
        except ValueError:
            raise SpecError(f"{self.where}: option {key}={raw!r} is not a number") from None
        if not math.isfinite(value):
            raise SpecError(f"{self.where}: option {key}={raw!r} is not a finite number")
        return value

    def positive(self, key: str, default: float) -> float:
        value = self.number(key, default)
        if not value > 0:
            raise SpecError(f"{self.where}: option {key}={value:g} must be > 0")
        return value

    def integer(self, key: str, default: int) -> int:
        value = self.number(key, default)
        if value != int(value):
            raise SpecError(f"{self.where}: option {key}={value:g} is not a whole number")
        return int(value)

    def choice(self, key: str, choices: tuple[str, ...]) -> str:
        """One of choices; the first is the default."""
        value = self.text(key, choices[0])
        if value not in choices:
            raise SpecError(f"{self.where}: option {key} must be {' or '.join(choices)}, not {value!r}")
        return value

    def done(self) -> None:
        """SpecError naming every option not read, and the ones this driver knows."""
        if self._options:
            known = ", ".join(self._known) or "none"
            raise SpecError(f"{self.where}: unknown option(s) {', '.join(sorted(self._options))} (known: {known})")
