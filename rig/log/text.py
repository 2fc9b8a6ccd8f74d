"""Text from a log made safe: printable for a terminal, strict when parsed as JSON.

Names and strings in a log are written by whoever made it; printed raw, an escape sequence in a
topic name can retitle or clear the terminal. JSON in a log may hold NaN, Infinity or 1e999
(Python's json accepts them) or nest deeper than any consumer expects.
"""
from __future__ import annotations

import json
import math
import re
from typing import Any

from ground.errors import BadInput
from rig.log import reader_caps


def printable(text: object) -> str:
    """str(text) with every non-printable character (controls, escapes, bidi overrides, line
    breaks) written as a Python escape (\\x1b, \\u202e), so it prints as one inert line."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else _escape(ch) for ch in text)


def _escape(ch: str) -> str:
    code = ord(ch)
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


class JsonError(BadInput):
    """Text that is not strict JSON: malformed, non-finite numbers, or nested too deep."""


def _reject_constant(name: str) -> Any:
    raise JsonError(f"{name} is not a JSON number")


def _finite(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise JsonError(f"{text[:20]} is not a finite number")
    return value


# a number that may overflow a float: a 3-digit exponent, or hundreds of digits
_HUGE = re.compile(r"[eE][+]?\d{3}|\d{300}")
_HUGE_BYTES = re.compile(_HUGE.pattern.encode())


def strict_json(text: str | bytes) -> Any:
    """json.loads, refusing NaN, Infinity, numbers that overflow to inf and nesting deeper than
    reader_caps.MAX_JSON_DEPTH; JsonError says why. The checks that cost a call per value run only
    where a scan of the text (in C) says they could fail."""
    is_bytes = isinstance(text, (bytes, bytearray))
    huge = (_HUGE_BYTES if is_bytes else _HUGE).search(text)
    try:
        value = json.loads(text, parse_constant=_reject_constant, parse_float=_finite if huge else None)
    except JsonError:
        raise
    except RecursionError:
        raise JsonError("nested too deep") from None
    except (ValueError, TypeError) as error:  # JSONDecodeError, bad UTF-8, int digit limits
        raise JsonError(" ".join(str(error).split())[:100]) from None
    opens = (b"[", b"{") if is_bytes else ("[", "{")
    if text.count(opens[0]) + text.count(opens[1]) > reader_caps.MAX_JSON_DEPTH \
            and depth(value) > reader_caps.MAX_JSON_DEPTH:
        raise JsonError(f"nested deeper than {reader_caps.MAX_JSON_DEPTH} levels")
    return value


def depth(value: Any) -> int:
    """Nesting depth of lists and dicts (a scalar is 0), without recursion."""
    deepest, stack = 0, [(value, 0)]
    while stack:
        item, level = stack.pop()
        if isinstance(item, (list, dict)):
            level += 1
            deepest = max(deepest, level)
            stack.extend((v, level) for v in (item.values() if isinstance(item, dict) else item))
    return deepest
