"""KEY=VALUE assignments from the command line: `--set`, sweep grids and `NAME:KEY=VALUE` variants.

One parser with one error type, so every command words a malformed setting the same way.
"""
from __future__ import annotations

import itertools

from ground.errors import BadInput


class AssignmentError(BadInput):
    """A malformed KEY=VALUE item; the message names the item and shows the expected form."""


def parse_assignments(items: list[str] | None, option: str = "--set") -> dict[str, str]:
    """`["tau_p=0.05", "M=40"]` -> {"tau_p": "0.05", "M": "40"}; one value per key."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise AssignmentError(f"{option} {item!r}: expected KEY=VALUE, e.g. {option} tau_p=0.05")
        out[key.strip()] = value.strip()
    return out


def parse_grid(items: list[str] | None, option: str = "--set") -> list[dict[str, str]]:
    """`["tau_p=0.01,0.1", "M=60,120"]` -> every combination, in the order given (first key slowest)."""
    axes = parse_axes(items, option)
    return [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())]


def parse_axes(items: list[str] | None, option: str = "--set") -> dict[str, list[str]]:
    """`["tau_p=0.01,0.1", "M=60,120"]` -> {"tau_p": ["0.01", "0.1"], "M": ["60", "120"]}: a grid's
    axes, so its size can be counted before it is built."""
    axes: dict[str, list[str]] = {}
    for key, values in parse_assignments(items, option).items():
        listed = [v.strip() for v in values.split(",") if v.strip()]
        if not listed:
            raise AssignmentError(f"{option} {key}={values!r}: expected KEY=V1,V2,..., e.g. {option} tau_p=0.01,0.1")
        axes[key] = listed
    return axes


def parse_variant(spec: str) -> tuple[str, dict[str, str]]:
    """`smo:D=100:tau_p=0.05` -> ("smo", {"D": "100", "tau_p": "0.05"}): an estimator with settings."""
    name, *settings = spec.strip().split(":")
    if not name.strip():
        raise AssignmentError(f"estimator {spec!r}: expected NAME or NAME:KEY=VALUE, e.g. smo:D=100")
    values = parse_assignments(settings, option=f"estimator {name}:")
    several = [k for k, v in values.items() if "," in v]
    if several:
        raise AssignmentError(f"estimator {spec!r}: one value per setting, e.g. smo:D=100")
    return name.strip(), values


def parse_lineup(text: str) -> list[tuple[str, str, dict[str, str]]]:
    """`smo,smo:D=100,kalman` -> [(label, name, settings), ...]; an empty line-up is an error.

    Commas separate estimators, so a variant cannot list several values: `smo:tau_p=1,2` is an
    error naming the stray `2`."""
    labels = [s.strip() for s in text.split(",") if s.strip()]
    if not labels:
        raise AssignmentError(f"--estimators {text!r}: name at least one estimator, e.g. --estimators smo,kalman")
    for label in labels:
        if not label[0].isalpha():
            raise AssignmentError(f"--estimators {text!r}: {label!r} is not an estimator name; commas separate "
                                  "estimators, and a variant takes one value per setting (smo:tau_p=0.05)")
    return [(label, *parse_variant(label)) for label in labels]
