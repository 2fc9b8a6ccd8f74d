"""How much a ROS 2 message can decode to, bounded from its message definition before decoding.

CDR carries no sizes for fixed arrays, and an element of an empty type can take no bytes at all,
so a definition holding `Nothing[1000000000]` decodes a billion objects from a few bytes. From the
definition (parsed as mcap_ros2 parses it, so both agree on every array) this works out, per type,
the objects one instance creates at least, the fewest bytes it takes on the wire, and the most
objects per byte its variable-length parts can add; a message is then bounded by its length.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from mcap_ros2._dynamic import TimeDefinition, _for_each_msgdef

from ground.errors import BadInput
from rig.log import reader_caps

_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4,
          "uint32": 4, "float32": 4, "int64": 8, "uint64": 8, "float64": 8, "string": 4, "wstring": 4}
_BYTES = frozenset({"byte", "uint8"})  # arrays of these decode to one bytes object


@dataclass(frozen=True)
class _Cost:
    objects: int  # objects one instance creates, variable-length content aside
    min_bytes: int  # fewest wire bytes one instance takes
    per_byte: float  # most objects per wire byte its variable-length content adds


class Ros2Bound:
    """The decoding bound of one schema: ValueError at construction if the schema alone is over
    reader_caps.MAX_DECODED_OBJECTS (or unbounded), and from check() for a message that could be."""

    def __init__(self, schema_name: str, text: str) -> None:
        self._defs = {"builtin_interfaces/Time": TimeDefinition, "builtin_interfaces/Duration": TimeDefinition}

        def add(name: str, short: str, msgdef) -> None:
            self._defs[name] = self._defs[short] = msgdef

        _for_each_msgdef(schema_name, text, add)
        self._costs: dict[str, _Cost] = {}
        root = self._defs.get(schema_name)
        self._root = self._cost(schema_name, root, ()) if root is not None else _Cost(1, 0, 0.0)
        if not math.isfinite(self._root.per_byte):
            raise BadInput(f"schema {schema_name!r} has a variable-length array of a type that takes "
                             "no bytes: its messages could decode to any number of objects")
        if self._root.objects > reader_caps.MAX_DECODED_OBJECTS:
            raise BadInput(f"schema {schema_name!r}: one message decodes to {self._root.objects} objects "
                             f"at least, over the cap of {reader_caps.MAX_DECODED_OBJECTS} "
                             "(reader_caps.MAX_DECODED_OBJECTS)")

    def check(self, size: int) -> None:
        """ValueError if a message of `size` bytes could decode to more than the cap."""
        bound = self._root.objects + size * self._root.per_byte
        if bound > reader_caps.MAX_DECODED_OBJECTS:
            raise BadInput(f"a message of {size} bytes could decode to {bound:.0f} objects, over the cap "
                             f"of {reader_caps.MAX_DECODED_OBJECTS} (reader_caps.MAX_DECODED_OBJECTS): not decoded")

    def _cost(self, name: str, msgdef, visiting: tuple[str, ...]) -> _Cost:
        if name in self._costs:
            return self._costs[name]
        if name in visiting:
            raise BadInput(f"message definition {name!r} contains itself")
        objects, min_bytes, per_byte = 1, 0 if msgdef.fields else 1, 0.0
        for field in msgdef.fields:
            ftype = field.type
            fixed = ftype.is_array and ftype.is_fixed_size_array() and ftype.array_size is not None
            if ftype.is_primitive_type():
                size = _SIZES.get(ftype.type, 1)
                if not ftype.is_array:
                    min_bytes += size
                elif fixed:
                    objects += 1 if ftype.type in _BYTES else ftype.array_size
                    min_bytes += ftype.array_size * size
                else:
                    objects += 1
                    min_bytes += 4
                    per_byte = max(per_byte, 0.0 if ftype.type in _BYTES else 1.0 / size)
                continue
            nested_name = f"{ftype.pkg_name}/{ftype.type}"
            nested = self._defs.get(nested_name)
            if nested is None:  # the decoder fails on it before creating anything
                continue
            cost = self._cost(nested_name, nested, (*visiting, name))
            if not ftype.is_array:
                objects, min_bytes = objects + cost.objects, min_bytes + cost.min_bytes
                per_byte = max(per_byte, cost.per_byte)
            elif fixed:
                objects += 1 + ftype.array_size * cost.objects
                min_bytes += ftype.array_size * cost.min_bytes
                per_byte = max(per_byte, cost.per_byte)
            else:
                objects += 1
                min_bytes += 4
                each = cost.objects / cost.min_bytes if cost.min_bytes else math.inf
                per_byte = max(per_byte, each, cost.per_byte)
        self._costs[name] = _Cost(objects, min_bytes, per_byte)
        return self._costs[name]
