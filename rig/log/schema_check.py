"""Does a decoded JSON value have the shape a topic or metadata record describes?

A small checker for the part of JSON Schema that rig.log.topics uses (type, properties, required,
additionalProperties, items, minItems, maxItems, minimum, maximum), so that one malformed message
is skipped and counted rather than failing whatever reads its fields later.
"""
from __future__ import annotations

from typing import Any, Callable

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


Check = Callable[[Any, str], "str | None"]


def checker(schema: dict) -> Check:
    """The schema compiled to nested closures: called with (value, where), what is wrong with the
    value (the first thing found) or None. Compile once, check every message with it."""
    return _compile(schema)


def problem(schema: dict, value: Any, where: str = "") -> str | None:
    """What is wrong with value against schema (the first thing found), or None if it fits; for a
    one-off check (a stream of messages keeps its checker())."""
    return _compile(schema)(value, where)


def _compile(schema: dict) -> Check:
    types = schema.get("type")
    allowed = None if types is None else ([types] if isinstance(types, str) else list(types))
    fits = None if allowed is None else [_TYPES[t] for t in allowed]
    required = tuple(schema.get("required", ()))
    properties = {k: _compile(v) for k, v in schema.get("properties", {}).items()}
    extra = schema.get("additionalProperties", True)
    extra_check = _compile(extra) if isinstance(extra, dict) else None
    items = _compile(schema["items"]) if isinstance(schema.get("items"), dict) else None
    low_n, high_n = schema.get("minItems", 0), schema.get("maxItems")
    low, high = schema.get("minimum"), schema.get("maximum")
    numbers_only = _plain_numbers(schema["items"]) if isinstance(schema.get("items"), dict) else None

    def check(value: Any, where: str) -> str | None:
        if fits is not None and not any(fit(value) for fit in fits):
            return f"{where or 'the value'} is {_kind(value)}, not {' or '.join(allowed)}"
        if isinstance(value, dict):
            for key in required:
                if key not in value:
                    return f"{_at(where, key)} missing"
            for key, item in value.items():
                sub = properties.get(key, extra_check)
                if sub is None:
                    if extra is False:
                        return f"{_at(where, key)} not expected"
                    continue
                found = sub(item, _at(where, key))
                if found:
                    return found
        elif isinstance(value, list):
            if len(value) < low_n or (high_n is not None and len(value) > high_n):
                return f"{where or 'the array'} has {len(value)} items"
            if numbers_only is not None and all(type(v) in numbers_only for v in value):
                return None  # the common case, checked without a call per item
            if items is not None:
                for i, item in enumerate(value):
                    found = items(item, f"{where}[{i}]")
                    if found:
                        return found
        elif (low is not None or high is not None) and _TYPES["number"](value):
            if (low is not None and value < low) or (high is not None and value > high):
                return f"{where or 'the value'} {value} is out of range"
        return None
    return check


def _plain_numbers(schema: dict) -> frozenset | None:
    """The Python types an item of this schema may have, if that is all it checks (numbers, null)."""
    if set(schema) - {"type", "description"}:
        return None
    types = schema.get("type")
    types = [types] if isinstance(types, str) else list(types or ())
    if not types or set(types) - {"number", "null"}:
        return None
    return frozenset({int, float} | ({type(None)} if "null" in types else set()))


def _at(where: str, key: str) -> str:
    return f"{where}.{key}" if where else repr(key)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(value), "a number" if isinstance(value, (int, float)) else type(value).__name__)
