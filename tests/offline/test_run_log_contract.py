"""A run's log holds only records the contract defines, each field of the shape defined for it."""
from __future__ import annotations

from rig.log import topics
from rig.log.reader import LogReader


def test_every_record_a_run_writes_is_defined_and_fits(run_logs):
    for path in sorted(run_logs.glob("*.mcap")):
        with LogReader(path) as reader:
            meta = reader.metadata()
            assert reader.losses == []
        assert set(meta) <= set(topics.METADATA), path
        assert {"rig", "clock", "protocol", "calibration", "capture", "estimator", "hardware", "run", "outcome",
                "verdict"} <= set(meta)
        problems = [topics.field_problem(name, key, value) for name, values in meta.items()
                    for key, value in values.items()]
        assert [p for p in problems if p] == []
