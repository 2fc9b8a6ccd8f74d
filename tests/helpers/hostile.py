"""Probe a hostile log in a child process: read everything LogReader offers, then `rig info
--verify`, and measure the child's wall time and peak RSS (getrusage of a wrapper's children, so
each probe is measured alone)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

from tests.helpers import child_env
from tests.helpers.child_measure import measure

SECONDS, MEGABYTES = 10.0, 400.0  # generous bounds: a bounded read takes a fraction of these

PROBE = r"""
import contextlib, io, json, sys
from rig.log.reader import LogError, LogReader
from rig.log import image_codecs
from rig.cli.main import main

path = sys.argv[1]
result = {"errors": [], "frames": {}, "messages": {}}
try:
    with LogReader(path) as log:
        summary = log.summary()
        log.metadata()
        log.attachments()
        for topic in summary["topics"]:
            name = topic["topic"]
            try:
                if image_codecs.decoder_for(topic["schema"]) is not None:
                    result["frames"][name] = [[f.t, f.image.shape[1], f.image.shape[0]] for f in log.frames(name)]
                elif topic["encoding"] in ("json", "protobuf"):
                    result["messages"][name] = len(list(log.messages(name)))
            except LogError as error:
                result["errors"].append(str(error))
        result["losses"] = log.verify()
except LogError as error:
    result["error"] = str(error)
out = io.StringIO()
with contextlib.redirect_stdout(out):
    result["info"] = main(["info", path, "--verify"])
result["info_out"] = out.getvalue()
print(json.dumps(result))
"""


MEASURED: dict[str, tuple[float, float]] = {}  # case -> (s, MB), printed at the end of the session


def probe(path: Path, case: str) -> dict:
    """The probe's result for the log at path, after checking it ended cleanly (no traceback,
    exit 0, one line on stderr at most for `rig info`'s error) within the bounds."""
    measured = measure([sys.executable, "-c", PROBE, str(path)], env=child_env())
    MEASURED[case] = (measured["seconds"], measured["mb"])
    assert "Traceback" not in measured["err"], measured["err"]
    assert measured["rc"] == 0, measured["err"]
    assert len(measured["err"].splitlines()) <= 1, measured["err"]
    assert measured["seconds"] < SECONDS, f"{case}: {measured['seconds']:.1f} s"
    assert measured["mb"] < MEGABYTES, f"{case}: {measured['mb']:.0f} MB"
    result = json.loads(measured["out"].splitlines()[-1])
    result["stderr"] = measured["err"]
    return result
