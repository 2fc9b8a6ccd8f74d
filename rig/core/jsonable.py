"""Values as strict JSON: numpy arrays and scalars as lists and numbers, NaN and infinities as null.

The one cleaner for everything rig writes as JSON (log records, --json output, reports), so a
non-finite number never becomes the bare `NaN` that strict JSON readers refuse.
"""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def jsonable(value: Any) -> Any:
    """`value` in plain JSON types; non-finite floats become None, dict keys strings."""
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    return value


def json_bytes(value: Any) -> bytes:
    """Compact strict JSON as UTF-8, as log records carry it."""
    return dumps(value, separators=(",", ":")).encode()


def dumps(value: Any, **kwargs: Any) -> str:
    """Strict JSON text of `value` (never NaN); objects JSON does not know are written as str()."""
    return json.dumps(jsonable(value), allow_nan=False, default=str, **kwargs)
