"""The metadata records are defined once (rig.log.topics.METADATA): the recorder writes through
that definition, the reader checks it, and a foreign log's own records pass untouched."""
from __future__ import annotations

import json

import numpy as np
import pytest
from mcap.writer import Writer

from rig.log import topics
from rig.log.reader import LogReader
from rig.log.writer import Recorder


def test_the_records_a_run_writes_are_all_defined():
    assert {"rig", "clock", "protocol", "calibration", "capture", "estimator", "hardware", "run", "params", "user",
            "campaign", "capture_path", "outcome", "verdict"} <= set(topics.METADATA)


@pytest.mark.parametrize("name, values, wrong", [
    ("capture", {"width": 640, "colour": "red"}, "'colour' is not a field of the 'capture' record"),
    ("capture", {"width": "640"}, "width is a string, not integer"),
    ("campaign", {"id": "c1", "index": -1}, "index -1 is out of range"),
    ("user", {"operator": 3}, "operator is a number, not string"),
])
def test_the_recorder_refuses_a_field_the_record_does_not_have(tmp_path, name, values, wrong):
    with Recorder(tmp_path / "a.mcap") as rec:
        with pytest.raises(ValueError, match=f"metadata '{name}': {wrong}"):
            rec.metadata(name, values)


def test_the_recorder_checks_values_as_they_read_back(tmp_path):
    """numpy numbers are written as JSON numbers, so they fit; a foreign record name is not rig's to check."""
    path = tmp_path / "a.mcap"
    with Recorder(path) as rec:
        rec.metadata("capture", {"width": np.int64(640), "height": 480, "fps": np.float32(30.0)})
        rec.metadata("params", {"speed_um_s": 20.0, "axis": "x", "repeat": [1, 2]})
        rec.metadata("vendor.notes", {"anything": {"nested": True}})
    with LogReader(path) as reader:
        meta = reader.metadata()
        assert reader.losses == []
    assert meta["capture"] == {"width": 640, "height": 480, "fps": 30.0}
    assert meta["params"] == {"speed_um_s": 20.0, "axis": "x", "repeat": [1, 2]}
    assert meta["vendor.notes"] == {"anything": {"nested": True}}


def test_the_reader_reports_an_unknown_or_ill_typed_field_and_keeps_the_rest(tmp_path):
    """A log another writer made (mcap's own): the bad fields are dropped and named, nothing crashes."""
    path = tmp_path / "foreign.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start()
        writer.add_metadata("capture", {"width": "640", "height": "\"tall\"", "colour": "\"red\"",
                                        topics.JSON_KEYS: json.dumps(["width", "height", "colour"])})
        writer.add_metadata("estimator", {"name": "smo"})
        writer.add_metadata("estimator", {"features_chosen": "{\"tracker\": \"marks\"}",
                                          topics.JSON_KEYS: json.dumps(["features_chosen"])})
        writer.add_metadata("vendor", {"colour": "red"})
        writer.finish()
    with LogReader(path) as reader:
        meta = reader.metadata()
        losses = " | ".join(reader.losses)
    assert meta["capture"] == {"width": 640}
    assert "'colour' is not a field of the 'capture' record" in losses and "height is a string, not integer" in losses
    assert meta["estimator"] == {"name": "smo", "features_chosen": {"tracker": "marks"}}  # the one merge rule
    assert meta["vendor"] == {"colour": "red"}
