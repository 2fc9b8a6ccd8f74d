"""Protocol parameters: the knobs a protocol script declares, so one script runs as a grid.

A script declares its parameters and their defaults in `PARAMS` and builds its Protocol in a
function of them, `def protocol(**params) -> Protocol`:

    PARAMS = {"speed_um_s": 6.0}

    def protocol(speed_um_s: float) -> Protocol:
        ...

    PROTOCOL = protocol(**PARAMS)   # optional: the script also loads as a plain one

Values given for a run (`rig run --vary`, `rig.run_protocol(..., params=...)`) replace the
defaults; each takes the type of its default, and a name the script does not declare is an
error naming the ones it does. A function rather than re-executing the script with injected
globals: the script stays plain Python that reads top to bottom, and what varies is explicit.
"""
from __future__ import annotations

import math
from typing import Any, Mapping

from ground.errors import BadInput


class ParamError(BadInput):
    """A parameter value or name the protocol does not accept; the message names both."""


def declared(namespace: Mapping[str, Any]) -> dict[str, Any] | None:
    """The script's PARAMS (a copy), or None when it declares none."""
    params = namespace.get("PARAMS")
    if params is None:
        return None
    if not isinstance(params, dict) or not all(isinstance(k, str) for k in params):
        raise ParamError(f"PARAMS is a {type(params).__name__}, expected a dict of name -> default value")
    return dict(params)


def merge(defaults: dict[str, Any], given: Mapping[str, Any] | None) -> dict[str, Any]:
    """The defaults with the given values in their place, each converted to its default's type."""
    merged = dict(defaults)
    for name, value in (given or {}).items():
        if name not in defaults:
            known = ", ".join(defaults) or "none"
            raise ParamError(f"unknown parameter {name!r} (the protocol's PARAMS: {known})")
        merged[name] = convert(name, value, defaults[name])
    return merged


def convert(name: str, value: Any, default: Any) -> Any:
    """`value` (a string from the command line, or a Python value) as the type of `default`."""
    try:
        if isinstance(default, bool):
            if isinstance(value, str):
                lowered = value.strip().lower()
                if lowered not in ("true", "false", "1", "0", "yes", "no"):
                    raise ValueError(value)
                return lowered in ("true", "1", "yes")
            return bool(value)
        if isinstance(default, int):
            number = float(value)
            if not number.is_integer():
                raise ValueError(value)
            return int(number)
        if isinstance(default, float):
            number = float(value)
            if not math.isfinite(number):
                raise ValueError(value)
            return number
    except (TypeError, ValueError):
        raise ParamError(f"parameter {name}={value!r}: expected a {type(default).__name__} like "
                         f"its default {default!r}") from None
    return str(value) if isinstance(default, str) else value


def label(params: Mapping[str, Any]) -> str:
    """`speed_um_s=4_radius_um=10`: parameters as one file-name part (%g for numbers)."""
    def text(v: Any) -> str:
        """%g for floats: 4.0 -> 4."""
        return f"{v:g}" if isinstance(v, float) else str(v)
    return "_".join(f"{k}={text(v)}" for k, v in params.items())
