"""Fuzz: one malformed field in every JSON topic and every metadata record, the cases generated
from rig.log.topics' descriptions (each field deleted, or replaced by the wrong kind of value, a
non-finite number, an overflowing one, a deep nest). Each costs its own message or value, counted
in a note, never the log: nothing but LogError ever escapes LogReader."""
import json
import re

import pytest
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from tests.helpers import mcap_bytes as mb
from tests.helpers.log_frames import noisy_image
from rig.log import topics
from rig.log.reader import LogError, LogReader

T0 = 1_700_000_000_000_000_000
LITERAL = "@@literal@@"
# replacement -> JSON text; None: the field is deleted. Values whose kind a schema may allow are
# judged by allowed(); the literals are never strict JSON.
REPLACEMENTS = {
    "deleted": None, "list": [], "object": {}, "string": "1.5", "bool": True, "null": None,
    "NaN": "NaN", "Infinity": "-Infinity", "1e999": "1e999", "digits": "9" * 5000,
    "deep": "[" * 100 + "]" * 100, "very deep": "[" * 100_000 + "]" * 100_000,
}
LITERALS = {"NaN", "Infinity", "1e999", "digits", "deep", "very deep"}
KINDS = {"list": "array", "object": "object", "string": "string", "bool": "boolean", "null": "null"}


def instance(schema: dict):
    """A value that fits the schema."""
    kind = schema.get("type", "object")
    kind = kind if isinstance(kind, str) else kind[0]
    if kind == "object":
        value = {k: instance(v) for k, v in schema.get("properties", {}).items()}
        extra = schema.get("additionalProperties")
        if isinstance(extra, dict) and not value:
            value = {"b1": instance(extra)}
        return value
    if kind == "array":
        return [instance(schema.get("items", {})) for _ in range(max(schema.get("minItems", 1), 1))]
    return {"number": 1.5, "integer": max(schema.get("minimum", 3), 3), "string": "x", "boolean": True,
            "null": None}[kind]


def fields(schema: dict, path: tuple = ()):
    """(path, schema, required) of every field and array item below schema."""
    if isinstance(schema.get("properties"), dict) or isinstance(schema.get("additionalProperties"), dict):
        named = dict(schema.get("properties", {}))
        if not named:
            named = {"b1": schema["additionalProperties"]}
        for key, sub in named.items():
            yield (*path, key), sub, key in schema.get("required", ())
            yield from fields(sub, (*path, key))
    if isinstance(schema.get("items"), dict):
        yield (*path, 0), schema["items"], True
        yield from fields(schema["items"], (*path, 0))


def allowed(schema: dict, name: str, required: bool) -> bool:
    """Whether the value after this replacement still fits (independently of rig.log.schema_check)."""
    if name == "deleted":
        return not required
    if name in LITERALS:
        return False
    kinds = schema.get("type")
    if kinds is None:
        return True
    kinds = [kinds] if isinstance(kinds, str) else kinds
    if name == "list":
        return "array" in kinds and schema.get("minItems", 0) == 0
    if name == "object":
        return "object" in kinds and not schema.get("required")
    return KINDS[name] in kinds


def mutated(value, path: tuple, name: str) -> str:
    """value as JSON text with the field at path replaced (or deleted)."""
    value = json.loads(json.dumps(value))
    parent = value
    for step in path[:-1]:
        parent = parent[step]
    if name == "deleted":
        if isinstance(parent, list):
            parent.pop(path[-1])
        else:
            del parent[path[-1]]
        return json.dumps(value)
    if name not in LITERALS:
        parent[path[-1]] = REPLACEMENTS[name]
        return json.dumps(value)
    parent[path[-1]] = LITERAL
    return json.dumps(value).replace(json.dumps(LITERAL), REPLACEMENTS[name])


def replaced(value, path: tuple, name: str) -> str:
    """mutated(), where path may be empty (the value itself replaced)."""
    if path:
        return mutated(value, path, name)
    return REPLACEMENTS[name] if name in LITERALS else json.dumps(REPLACEMENTS[name])


def cases(schema: dict):
    """(label, text, fits) of every single-field mutation of a valid instance."""
    good = instance(schema)
    for path, sub, required in fields(schema):
        for name in REPLACEMENTS:
            if name == "deleted" and isinstance(path[-1], int):
                continue
            yield f"{'.'.join(map(str, path))} {name}", mutated(good, path, name), allowed(sub, name, required)


def counted(losses: list[str], topic: str) -> int:
    found = 0
    for line in losses:
        match = re.match(rf"(\d+) {re.escape(topic)} message\(s\) (malformed|undecodable)", line)
        if match:
            found += int(match.group(1))
    return found


@pytest.mark.parametrize("topic", topics.JSON_TOPICS, ids=lambda t: t.name)
def test_one_malformed_field_in_a_json_topic_costs_its_message(tmp_path, topic):
    good = json.dumps(instance(topic.json_schema))
    mutations = list(cases(topic.json_schema))
    payloads = []
    for _, text, _ in mutations:
        payloads += [good, text]
    inner = (mb.schema(1, topic.schema_name, "jsonschema", topic.schema_data) + mb.channel(1, 1, topic.name, "json")
             + b"".join(mb.message(1, k, T0 + k * 1_000_000, p.encode()) for k, p in enumerate(payloads)))
    log = mb.Log()
    log.add(mb.chunk(inner, T0, T0 + len(payloads) * 1_000_000))
    path = tmp_path / "fuzz.mcap"
    path.write_bytes(log.finish())
    with LogReader(path) as reader:
        got = {round((t - T0 / 1e9) * 1000) for t, _ in reader.messages(topic.name)}
        reader.summary(), reader.metadata(), reader.verify()
        losses = reader.losses
    expected = {2 * k for k in range(len(mutations))} | {2 * k + 1 for k, m in enumerate(mutations) if m[2]}
    wrong = [mutations[(k - 1) // 2][0] for k in sorted(got ^ expected)]
    assert not wrong, f"{topic.name}: kept or dropped wrongly: {wrong}"
    assert counted(losses, topic.name) == sum(not fits for _, _, fits in mutations), losses


def test_the_issues_cases_by_name(tmp_path):
    """/expected without seq, a list where params belongs, NaN and Infinity expected values,
    a string for a number: skipped and counted, the good messages kept."""
    bad = ['{"t": 0.1, "params": {"b1": 1.0}}', '{"t": 0.2, "seq": 2, "params": [1, 2]}',
           '{"t": 0.3, "seq": 3, "params": {"b1": NaN}}', '{"t": 0.4, "seq": 4, "params": {"b1": Infinity}}',
           '{"t": 0.5, "seq": 5, "params": {"b1": "1.5"}}']
    good = ['{"t": 0.0, "seq": 0, "params": {"b1": 1.0}}', '{"t": 0.6, "seq": 6, "params": {"b1": null}}']
    inner = (mb.schema(1, topics.EXPECTED.schema_name, "jsonschema", topics.EXPECTED.schema_data)
             + mb.channel(1, 1, "/expected", "json")
             + b"".join(mb.message(1, k, T0 + k, p.encode()) for k, p in enumerate([good[0], *bad, good[1]])))
    log = mb.Log()
    log.add(mb.chunk(inner, T0, T0 + 10))
    path = tmp_path / "expected.mcap"
    path.write_bytes(log.finish())
    with LogReader(path) as reader:
        assert [m["seq"] for _, m in reader.messages("/expected")] == [0, 6]
        assert sorted(line.split(" (first")[0] for line in reader.losses) == [
            "2 /expected message(s) undecodable", "3 /expected message(s) malformed"]


def metadata_cases():
    for record, schema in topics.METADATA.items():
        for path, sub, _ in fields(schema):
            for name in REPLACEMENTS:
                if name != "deleted":
                    yield record, path, name, allowed(sub, name, False)


def frame_chunk() -> bytes:
    image = RawImage(width=8, height=6, encoding="mono8", step=8, data=noisy_image(0, 8, 6).tobytes())
    inner = (mb.schema(1, topics.IMAGE.schema_name, "protobuf", topics.IMAGE.schema_data)
             + mb.channel(1, 1, topics.IMAGE.name, "protobuf") + mb.message(1, 0, T0, image.SerializeToString()))
    return mb.chunk(inner, T0, T0)


def metadata_record(name: str, values: dict) -> bytes:
    """As the recorder writes it: strings as they are, the rest JSON text listed under _json."""
    record, encoded = {}, []
    for key, text in values.items():
        try:
            value = json.loads(text)
        except (ValueError, RecursionError):  # the literals
            value = None
        if isinstance(value, str):
            record[key] = value
        else:
            record[key] = text
            encoded.append(key)
    record[topics.JSON_KEYS] = json.dumps(encoded)
    return mb.metadata(name, record)


@pytest.mark.parametrize("record", list(topics.METADATA))
def test_one_malformed_metadata_value_costs_that_value(tmp_path, record):
    schema = topics.METADATA[record]
    good = instance(schema)
    path = tmp_path / "meta.mcap"
    for _, field_path, name, fits in (c for c in metadata_cases() if c[0] == record):
        values = {key: json.dumps(value) for key, value in good.items()}
        key = field_path[0]
        values[key] = replaced(good[key], field_path[1:], name)
        log = mb.Log()
        log.add(metadata_record(record, values))
        log.add(frame_chunk())
        path.write_bytes(log.finish())
        label = f"{record}.{'.'.join(map(str, field_path))} {name}"
        try:
            with LogReader(path) as reader:
                meta = reader.metadata()
                reader.summary()
                frames = list(reader.frames())
                losses = reader.losses
        except LogError as error:  # allowed, but none is expected for a bad metadata value
            pytest.fail(f"{label}: {error}")
        assert len(frames) == 1, label
        others = {k: v for k, v in good.items() if k != key}
        assert {k: meta[record][k] for k in others} == others, label
        assert (key in meta[record]) == fits, f"{label}: {meta[record].get(key)!r} {losses}"
        assert fits or any(f"metadata {record!r}" in line for line in losses), f"{label}: {losses}"


@pytest.mark.parametrize("encoded", ["{bad", '"x"', '[1, [2], "missing"]'])
def test_a_damaged_list_of_json_values_costs_only_the_values(tmp_path, encoded):
    log = mb.Log()
    log.add(mb.metadata("protocol", {"duration_s": "64", "transient_s": "48", "name": "kept",
                                     topics.JSON_KEYS: encoded}))
    log.add(frame_chunk())
    path = tmp_path / "json_keys.mcap"
    path.write_bytes(log.finish())
    with LogReader(path) as reader:
        meta = reader.metadata()
        assert meta["protocol"]["name"] == "kept"
        assert "duration_s" not in meta["protocol"]  # left as text, so not the number it must be
        assert reader.losses
        assert len(list(reader.frames())) == 1
