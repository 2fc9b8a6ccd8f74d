"""The JSON schemas rig writes to its logs and live channels are ones Foxglove-compatible apps read.

Lichtblick's JSON Schema reader (packages/mcap-support, parseJsonSchema, from the open Foxglove
Studio) gives up on the whole channel at the first field whose "type" is not one string, and at
array items that are arrays: a nullable number ["number", "null"] cost rig's stage, features and
quality topics their panels. The rules below are that reader's; the payload checker keeps the
full schema, nulls and nested arrays included."""
import json

import pytest

from rig.live.quality import QUALITY
from rig.live.server import LIVE_TOPICS
from rig.log import schema_check, topics

SCALARS = {"boolean", "string", "number", "integer"}
JSON_TOPICS = [t for t in LIVE_TOPICS if t.message_encoding == "json"]


def unreadable(schema: dict, where: str) -> list[str]:
    """The fields Lichtblick's parseJsonSchema throws on (its switch over field and item types)."""
    found = []
    for name, field in schema.get("properties", {}).items():
        at = f"{where}.{name}"
        kind = field.get("type")
        if kind == "object":
            found += unreadable(field, at)
        elif kind == "array":
            item = field.get("items", {}).get("type")
            if item == "object":
                found += unreadable(field["items"], at + "[]")
            elif not isinstance(item, str) or item not in SCALARS:
                found.append(f"{at}[]: {item!r}")
        elif not isinstance(kind, str) or kind not in SCALARS:
            found.append(f"{at}: {kind!r}")
    return found


@pytest.mark.parametrize("topic", JSON_TOPICS, ids=lambda t: t.name)
def test_every_json_channel_parses_in_lichtblick(topic):
    written = json.loads(topic.schema_data)
    assert written["type"] == "object" and written["title"] == topic.schema_name
    assert unreadable(written, topic.name) == []


def test_the_full_schemas_are_what_the_apps_dropped():
    assert unreadable(topics.STAGE_ACTUAL.json_schema, "a") == ["a.position[]: ['number', 'null']",
                                                               "a.device_t: ['number', 'null']"]
    assert "a.points[]: 'array'" in unreadable(topics.FEATURES.json_schema, "a")
    assert "a.frame_rate: ['number', 'null']" in unreadable(QUALITY.json_schema, "a")


def test_the_payload_checker_still_takes_nulls_and_points():
    assert schema_check.problem(topics.STAGE_ACTUAL.json_schema, {"t": 1.0, "position": [0.0, None, 0.0, 0.0],
                                                           "device_t": None}) is None
    assert schema_check.problem(topics.FEATURES.json_schema, {"t": 1.0, "seq": 0, "points": [[1.0, None]]}) is None
    assert schema_check.problem(topics.FEATURES.json_schema, {"t": 1.0, "seq": 0, "points": [[1.0]]}) is not None
    assert schema_check.problem(QUALITY.json_schema, {**{k: 0 for k in QUALITY.json_schema["required"]},
                                              "frame_rate": None, "rmse": {}, "rmse_recent": {}, "error": {},
                                              "tracking": "ok", "flags": []}) is None


def test_the_viewers_schema_says_what_null_means_and_keeps_the_plotted_fields():
    stage = json.loads(topics.STAGE_COMMAND.schema_data)
    assert stage["properties"]["position"]["items"]["type"] == "number"
    assert "null" in stage["properties"]["position"]["items"]["description"]
    features = json.loads(topics.FEATURES.schema_data)
    assert "points" not in features["properties"] and "points" not in features["required"]
    assert set(features["properties"]) == set(topics.FEATURES.json_schema["properties"]) - {"points"}
