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


def _analyse(case_name: str, tmp_path: Path, *extra: str) -> tuple[int, dict]:
    case = CASES[case_name]
    path = log_for(case, Path(__file__).resolve().parents[2] / "logs")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(io.StringIO()):
        code = main(us.rig_args(case, path, tmp_path / f"{case_name}{'_'.join(extra)}.csv") + list(extra))
    return code, json.loads(out.getvalue())


def test_auto_fits_a_recording_only_where_nothing_else_is_asked(tmp_path: Path):
    """The default analysis of a recording rig did not make takes the fit, with a note saying so;
    a named estimator or --smooth causal gets the causal estimate, as sweep and compare do."""
    code, report = _analyse("tip-right-bright", tmp_path)
    assert code == 0 and report["smoother"] == "fit"
    assert any(n.startswith("smoother auto chose fit (offline only)") for n in report["notes"])
    for extra in (("--smooth", "causal"), ("--estimator", "smo")):
        code, report = _analyse("tip-right-bright", tmp_path, *extra)
        assert report["smoother"] == "causal" and code == 3, extra  # its causal estimate: excursions
        assert not any("auto chose fit" in n for n in report["notes"])


def test_auto_does_not_fit_where_the_causal_estimate_is_uncertain(tmp_path: Path):
    """At a noise floor that high a tracker's bias is as likely as its noise, which the fit would
    hide: the causal estimate and its `uncertain` stand."""
    code, report = _analyse("tip-over-static-background", tmp_path)
    assert code == 3 and report["smoother"] == "causal"
    assert [r["code"] for r in report["verdict"]["reasons"]] == ["uncertain"]
