"""The truth-free accuracy check on answers that are wrong while every lock and timing check
passes (issue 19's cases, rebuilt in tests/helpers/unseen_cases.py and written as ROS 2 bags by
the mcap libraries): each exits 3 naming its reason, and its error against the known motion shows
the verdict right. The correct answers beside them stay trustworthy with the check's numbers in
the verdict (test_foreign_real_scenes.py holds the broader set of correct ones)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from tests.helpers import foreign_scenes as real
from tests.helpers import unseen_cases as cases

pytestmark = pytest.mark.slow


def _analyze(frames, model, tmp_path, capsys, *extra, expect):
    path = tmp_path / "case.mcap"
    real.write_ros2(path, frames)
    h, w = frames[0].shape
    t, est, printed = real.analyze(path, tmp_path, capsys, model, (w, h), *extra, expect=expect)
    verdict = json.loads((tmp_path / "est.csv.verdict.json").read_text())["verdict"]
    return t, est, printed, verdict


@pytest.mark.parametrize("case,extra,code", [
    ("tip_over_background", (), "unexplained"),  # auto locks onto the static background: no motion
    ("tip_over_background", ("--features", "tip"), "unexplained"),
    # auto now takes dense on these two and gets them right (test_unseen_scenes scores it); the
    # texture tracker, asked for, still gets them wrong, and the verdict must say so
    ("dirt", ("--features", "texture"), "disagrees"),  # static dirt over 20 % of the field drags texture
    ("dim_noisy", ("--features", "texture"), "disagrees"),  # a dim, noisy rotation
])
def test_a_wrong_answer_is_not_trustworthy(case, extra, code, tmp_path, capsys):
    frames, model, theta = {"tip_over_background": cases.tip_over_background, "dirt": cases.dirt_frames,
                            "dim_noisy": cases.dim_noisy}[case]()
    t, est, printed, verdict = _analyze(frames, model, tmp_path, capsys, *extra, expect=3)
    assert real.worst(model, theta, t, est) > 5.0  # the answer is wrong: the verdict must say so
    codes = [r["code"] for r in verdict["reasons"]]
    assert code in codes, printed
    assert "verdict: NOT trustworthy" in printed


def test_a_right_answer_carries_the_checks_numbers(tmp_path, capsys):
    frames, model, theta = cases.good_texture("rigid")
    t, est, printed, verdict = _analyze(frames, model, tmp_path, capsys, expect=0)
    assert real.worst(model, theta, t, est) <= 2.0 and verdict["trustworthy"], printed
    stats = verdict["stats"]
    photometric = stats["photometric"]
    assert photometric["explained_pct"]["estimate"] > 60 and photometric["disagreement_pct"] <= 5.0
    assert photometric["warp"] == "euclidean" and photometric["points_on_static_pct"] <= 10.0
    assert stats["lag_source"] == "settings" and 0.05 < stats["lag_s"] < 0.3  # no truth: from tau_p = 0.1
    assert set(stats["uncertainty"]) == {"omega", "b1", "b2"} and stats["uncertainty_pct"] < 5.0
    assert "+-" in printed and np.isfinite(stats["uncertainty"]["b1"])
