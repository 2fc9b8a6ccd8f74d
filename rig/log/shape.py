"""Does a decoded JSON value have the shape a topic or metadata record describes?

A small checker for the part of JSON Schema that rig.log.topics uses (type, properties, required,
additionalProperties, items, minItems, maxItems, minimum, maximum), so that one malformed message
is skipped and counted rather than failing whatever reads its fields later.
"""
from __future__ import annotations

from typing import Any

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
}


def problem(schema: dict, value: Any, where: str = "") -> str | None:
    """What is wrong with value against schema (the first thing found), or None if it fits."""
    types = schema.get("type")
    if types is not None:
        allowed = [types] if isinstance(types, str) else list(types)
        if not any(_TYPES[t](value) for t in allowed):
            return f"{where or 'the value'} is {_kind(value)}, not {' or '.join(allowed)}"
    if isinstance(value, dict):
        for key in schema.get("required", ()):
            if key not in value:
                return f"{_at(where, key)} missing"
        properties = schema.get("properties", {})
        extra = schema.get("additionalProperties", True)
        for key, item in value.items():
            sub = properties.get(key, extra if isinstance(extra, dict) else None)
            if sub is None and extra is False:
                return f"{_at(where, key)} not expected"
            if sub is not None:
                found = problem(sub, item, _at(where, key))
                if found:
                    return found
    elif isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            return f"{where or 'the array'} has {len(value)} items"
        items = schema.get("items")
        if items is not None:
            for i, item in enumerate(value):
                found = problem(items, item, f"{where}[{i}]")
                if found:
                    return found
    elif _TYPES["number"](value):
        if value < schema.get("minimum", value) or value > schema.get("maximum", value):
            return f"{where or 'the value'} {value} is out of range"
    return None


def _at(where: str, key: str) -> str:
    return f"{where}.{key}" if where else repr(key)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "an object", list: "an array", str: "a string", bool: "a boolean"}.get(
        type(value), "a number" if isinstance(value, (int, float)) else type(value).__name__)
