"""`rig analyze --smooth fit` end to end on a case of the foreign corpus (simulators.foreign): a bright
tip moving at constant speed, whose causal estimate carries the tracker's sub-pixel ripple; the
chords fitted between the steps average it out."""
from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import numpy as np

from tests.helpers import unseen_scoring as us

from rig.cli.main import main  # noqa: E402
from simulators.foreign.cases import CASES  # noqa: E402
from simulators.foreign.corpus import log_for  # noqa: E402


def test_fit_averages_a_tips_ripple(tmp_path: Path):
    case = CASES["tip-right-bright"]
    path = log_for(case, Path(__file__).resolve().parents[2] / "logs")
    out_csv = tmp_path / "fit.csv"
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(us.rig_args(case, path, out_csv) + ["--smooth", "fit"])
    report = json.loads(out.getvalue())
    assert code == 0 and report["smoother"] == "fit"
    rows = list(csv.reader(open(out_csv)))
    cols = [rows[0].index(us.param_column(p)) for p in case.params]
    t = np.array([float(r[0]) for r in rows[1:]])
    est = np.array([[float(r[c]) for c in cols] for r in rows[1:]])
    assert us.worst(us.score(case, t - t[0], est)) < 1.5  # the causal estimate: above 4 %
