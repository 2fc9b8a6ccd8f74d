"""The topics of a rig log: one description (name, schema, encoding) shared by recorder and reader.

Protobuf topics carry Foxglove schemas (their FileDescriptorSet is the MCAP schema); JSON topics
carry a jsonschema so Foxglove can browse and plot them (in the form the apps read: for_viewers).
The payload fields are the contract in docs/architecture.md ("The MCAP contract"), extended
compatibly: every JSON payload has its t (rig clock, s) and the per-frame ones their frame seq.
Numbers that are not finite are written as null.

The same descriptions are what the reader checks payloads and metadata values against
(rig.log.schema_check), so a malformed field costs its message or value, not the log. METADATA describes
the records a run writes, key by key: a record may hold keys not listed, and need not hold all.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap_protobuf.schema import build_file_descriptor_set

from rig.log import schema_check


@dataclass(frozen=True)
class Topic:
    """One channel of the log. proto is the message class of protobuf topics (None for JSON)."""

    name: str
    schema_name: str
    message_encoding: str  # "protobuf" | "json"
    schema_encoding: str  # "protobuf" | "jsonschema"
    schema_data: bytes
    proto: Any = None
    json_schema: dict | None = field(default=None, compare=False, hash=False)  # JSON topics


JSON_KEYS = "_json"
"""Metadata key listing (as a JSON array) the keys whose values were JSON-encoded."""


def _proto_topic(name: str, message_class: Any) -> Topic:
    fds = build_file_descriptor_set(message_class)
    return Topic(name, message_class.DESCRIPTOR.full_name, "protobuf", "protobuf",
                 fds.SerializeToString(), message_class)


def json_topic(name: str, schema_name: str, properties: dict, description: str,
               optional: tuple[str, ...] = ()) -> Topic:
    """A JSON topic whose payloads carry every property but the `optional` ones."""
    schema = {
        "title": schema_name,
        "description": description,
        "type": "object",
        "properties": properties,
        "required": [k for k in properties if k not in optional],
    }
    return Topic(name, schema_name, "json", "jsonschema", json.dumps(for_viewers(schema)).encode(),
                 json_schema=schema)


def for_viewers(schema: dict) -> dict:
    """The schema as written to the log and the live channel: what Foxglove-compatible apps read.

    Their JSON Schema reader (Lichtblick's, from the open Foxglove Studio) takes one type per field
    and no arrays of arrays, and drops the whole channel at the first field it cannot type. So a
    nullable type is written as its non-null type (the description says null stands for a number
    that was not finite), and a field of nested arrays is left undescribed: it is in every payload
    all the same, and message paths into it still resolve. The full schema (json_schema) is what
    rig's own reader checks payloads against."""
    out = {k: v for k, v in schema.items() if k not in ("properties", "required", "items", "type")}
    types = schema.get("type")
    if isinstance(types, list):
        kinds = [t for t in types if t != "null"]
        out["type"] = kinds[0] if len(kinds) == 1 else types
        if len(kinds) == 1 and "null" not in schema.get("description", ""):
            out["description"] = " ".join(filter(None, [schema.get("description"), "(null: not finite)"]))
    elif types is not None:
        out["type"] = types
    if isinstance(schema.get("items"), dict):
        out["items"] = for_viewers(schema["items"])
    if "properties" in schema:
        kept = {k: v for k, v in schema["properties"].items() if not _nested_array(v)}
        out["properties"] = {k: for_viewers(v) for k, v in kept.items()}
        if "required" in schema:
            out["required"] = [k for k in schema["required"] if k in kept]
    if isinstance(schema.get("additionalProperties"), dict):
        out["additionalProperties"] = for_viewers(schema["additionalProperties"])
    return out


def _nested_array(schema: dict) -> bool:
    items = schema.get("items")
    return schema.get("type") == "array" and isinstance(items, dict) and items.get("type") == "array"


NUMBER = {"type": ["number", "null"]}
_POSE = {"type": "array", "items": NUMBER, "minItems": 4, "maxItems": 4,
         "description": "[x, y, z] in m, yaw in rad"}
T_FIELD = {"type": "number", "description": "rig clock, s"}
_SEQ = {"type": "integer", "minimum": 0, "maximum": (1 << 32) - 1, "description": "frame sequence number"}
_PARAMS = {"type": "object", "additionalProperties": NUMBER,
           "description": "parameter name -> value in the model's units (rad/s, px/s)"}

CAMERA_FRAME = "camera"
"""frame_id of the images and of the camera calibration: the camera's optical frame."""
STAGE_FRAME = "stage"
"""The stage's fixed coordinate frame (m), the one the calibration maps from; the parent in /tf."""

IMAGE = _proto_topic("/camera/image", RawImage)
ANNOTATIONS = _proto_topic("/camera/annotations", ImageAnnotations)
EVENTS = _proto_topic("/events", Log)
CAMERA_CALIBRATION = _proto_topic("/camera/calibration", CameraCalibration)
"""The calibration as a pinhole camera exact on the sample plane (rig.core.pinhole), written at the
start and whenever the calibration changes."""
TF = _proto_topic("/tf", FrameTransforms)
"""stage -> camera: where that pinhole camera sits, written with each /camera/calibration."""
STAGE_COMMAND = json_topic(
    "/stage/command", "rig.StageCommand",
    {"t": T_FIELD,
     "position": _POSE,
     "velocity": {**_POSE, "description": "[vx, vy, vz] in m/s, yaw rate in rad/s"},
     "segment": {"type": "string"}},
    "Setpoint streamed to the stage",
)
STAGE_ACTUAL = json_topic(
    "/stage/actual", "rig.StageActual",
    {"t": T_FIELD,
     "position": _POSE,
     "device_t": {**NUMBER, "description": "the controller's own timestamp, s (null if none)"}},
    "Actual stage pose read back",
)
FEATURES = json_topic(
    "/features", "rig.Features",
    {"t": T_FIELD, "seq": _SEQ,
     "points": {"type": "array",
                "items": {"type": "array", "items": NUMBER, "minItems": 2, "maxItems": 2},
                "description": "[x, y] image-plane px (origin at centre, y up); null = lost"},
     "device_t": {**NUMBER, "description": "the camera's own stamp of the exposure (its clock, s), where it has one"},
     "tracking": {"type": "object",
                  "description": "the tracker's state: tracker, status (locked, reacquired, lost, "
                                 "too_few_points), points, wanted, found, inliers, outliers, score, reason, "
                                 "contested (auto: its runner-up explained the frame better)"}},
    "Feature points tracked on one frame",
    optional=("tracking", "device_t"),  # logs from before the trackers, and foreign tools, have none
)
ESTIMATE = json_topic(
    "/estimate", "rig.Estimate",
    {"t": T_FIELD, "seq": _SEQ,
     "model": {"type": "string"},
     "estimator": {"type": "string"},
     "params": _PARAMS,
     "flags": {"type": "array", "items": {"type": "string"}}},
    "Motion parameters estimated from one frame",
)
EXPECTED = json_topic(
    "/expected", "rig.Expected",
    {"t": T_FIELD, "seq": _SEQ, "params": _PARAMS},
    "Motion parameters implied by the commanded profile and the calibration",
)

JSON_TOPICS = (STAGE_COMMAND, STAGE_ACTUAL, FEATURES, ESTIMATE, EXPECTED)
"""Every JSON topic rig writes, by name in JSON_BY_NAME."""
JSON_BY_NAME = {topic.name: topic for topic in JSON_TOPICS}


def _record(other: dict | None = None, **properties: dict) -> dict:
    """A record's schema: its fields; `other` the shape of any field not listed (None: no other
    field belongs to it)."""
    return {"type": "object", "properties": properties, "additionalProperties": other if other else False}


_STRING = {"type": "string"}
_FINITE = {"type": "number"}
_PAIR = {"type": "array", "items": _FINITE, "minItems": 2, "maxItems": 2}
_ANY_OBJECT = {"type": "object"}
_INTEGER = {"type": "integer"}
_COUNT = {"type": "integer", "minimum": 0}
_BOOLEAN = {"type": "boolean"}
_ANY = {"type": ["string", "number", "integer", "boolean", "array", "object", "null"]}

METADATA = {
    # Recorder.record_clock(**details): the caller's details are fields too
    "clock": _record(other=_ANY, time_offset=_FINITE, time_offset_ns={"type": "integer"}, clock=_STRING,
                     virtual={"type": "boolean"}, origin_s=_FINITE, wall_at_origin=_FINITE, mapping=_STRING,
                     epoch=_STRING),
    "rig": _record(version=_STRING, git_revision=_STRING, python=_STRING, platform=_STRING),
    "protocol": _record(name=_STRING, file=_STRING, sha256=_STRING, description=_STRING,
                        duration_s=_FINITE, transient_s=_FINITE,
                        start_m={"type": "array", "items": _FINITE, "minItems": 4, "maxItems": 4},
                        segments={"type": "array", "items": {
                            "type": "array", "minItems": 3, "maxItems": 3,
                            "items": {"type": ["string", "number"]}}}),
    "calibration": _record(matrix={"type": "array", "minItems": 2, "maxItems": 2, "items": {
                               "type": "array", "items": _FINITE, "minItems": 3, "maxItems": 3}},
                           principal_point=_PAIR, units=_STRING),
    "capture": _record(width={"type": "integer", "minimum": 1}, height={"type": "integer", "minimum": 1},
                       fps=_FINITE, markers_m={"type": "array", "items": _PAIR}, working_distance_m=_FINITE),
    # written twice by a run: at the start, and with features_chosen once `auto` has chosen
    "estimator": _record(name=_STRING, model=_STRING, settings=_ANY_OBJECT, features=_ANY_OBJECT,
                         effective=_ANY_OBJECT, features_chosen=_ANY_OBJECT, source_log=_STRING),
    "hardware": _record(stage=_ANY_OBJECT, camera=_ANY_OBJECT, clock=_STRING),
    "run": _record(profile_start_s=_FINITE, lead_s=_FINITE, tail_s=_FINITE),
    "params": _record(other=_ANY),  # the protocol's parameter values, by the names it declares
    "user": _record(other=_STRING),  # --md KEY=VALUE
    "campaign": _record(id=_STRING, index=_COUNT, run=_COUNT, runs=_COUNT, repeat=_COUNT,
                        varied={"type": "array", "items": _STRING}, manifest=_STRING),
    "capture_path": _record(decoupled=_BOOLEAN, buffer_frames=_COUNT, frames=_COUNT, camera_dropped=_COUNT,
                            dropped=_COUNT, stalls=_COUNT, stalls_without_missing=_COUNT, longest_stall_s=_FINITE,
                            longest_interval_s=_FINITE, max_buffered=_COUNT, write_waits=_COUNT, after_end=_COUNT,
                            overruns=_ANY_OBJECT, priority=_ANY_OBJECT, collector=_ANY_OBJECT),
    "outcome": _record(status=_STRING, reason=_STRING, signal=_STRING, t_s=_FINITE,
                       profile_t_s=_FINITE, frames={"type": "integer"}, dropped={"type": "integer"}),
    "verdict": _record(trustworthy={"type": "boolean"}, reasons={"type": "array", "items": _ANY_OBJECT},
                       stats=_ANY_OBJECT, source_log=_STRING),
}
"""The metadata records of a run: name -> the shape of each of its fields' values (after the
JSON-encoded ones are decoded). The one merge rule: a record written more than once (`clock` at
open and with the run's clock; `estimator` at the start and when `auto` has chosen; a re-analysis's
`verdict`) is read as one, field by field in file order, the later value winning."""


def field_problem(record: str, key: str, value: Any) -> str | None:
    """What is wrong with one field of a rig metadata record (its shape, or a field the record does
    not have); None when it fits, or when `record` is not one of rig's (a foreign log's own)."""
    schema = METADATA.get(record)
    if schema is None:
        return None
    described, other = schema["properties"].get(key), schema["additionalProperties"]
    if described is None and not other:
        return f"{key!r} is not a field of the {record!r} record"
    return schema_check.problem(described or other, value, key)

