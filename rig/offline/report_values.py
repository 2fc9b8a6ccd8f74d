"""A log's metadata values as people read them on the report page: lengths in um, Unix times as
dates, floats rounded, through nested lists and records alike."""
from __future__ import annotations

import datetime as dt

DIGITS = 6  # significant digits a metadata float is shown to
UNIX_SECONDS = ("time_offset", "wall_at_origin")  # clock fields holding a Unix time in s
EPOCH_FLOOR_S = 1e8  # a Unix time in s is over this (1973); smaller values are not dates
EPOCH_FLOOR_NS = 1e17
MICRO = {"_m": "um", "_m_s": "um/s", "_m_s2": "um/s^2"}  # SI suffix of a field -> the unit it is shown in (x 1e6)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _scaled(value, factor: float):
    """Numbers (or nested lists of numbers) times factor, rounded; None when anything else is in it."""
    if _is_number(value):
        return _rounded(value * factor)
    if isinstance(value, list) and value:
        items = [_scaled(v, factor) for v in value]
        return None if any(i is None for i in items) else items
    return None


def _rounded(v):
    return float(f"{v:.{DIGITS}g}") if isinstance(v, float) else v


def _text(value) -> str:
    import json

    return json.dumps(value)


def date(seconds: float) -> str:
    """A Unix time as the local date and time, to the millisecond."""
    return dt.datetime.fromtimestamp(seconds).astimezone().isoformat(timespec="milliseconds")


def human(key: str, value):
    """A metadata value as people read it: lengths, speeds and accelerations (`*_m`, a pose's x, y,
    z; `*_m_s`, `*_m_s2`) in um, Unix times (`*_ns`, `time_offset`, `wall_at_origin`) as local
    dates, floats to DIGITS significant digits; records and lists field by field; anything else as
    it is."""
    if isinstance(value, dict):
        return {k: human(k, v) for k, v in value.items()}
    suffix = next((s for s in MICRO if key.endswith(s)), None)
    if suffix is not None:
        pose = suffix == "_m" and isinstance(value, list) and len(value) == 4 and all(_is_number(v) for v in value)
        shown = _scaled(value[:3] if pose else value, 1e6)
        if shown is not None:
            return f"{_text(shown)} {MICRO[suffix]}" + (f", yaw {_text(_rounded(value[3]))} rad" if pose else "")
    if key.endswith("_ns") and isinstance(value, int) and not isinstance(value, bool) and value > EPOCH_FLOOR_NS:
        return date(value / 1e9)
    if key in UNIX_SECONDS and _is_number(value) and value > EPOCH_FLOOR_S:
        return date(value)
    if isinstance(value, list):
        return [human("", v) for v in value]
    return _rounded(value)
