"""Frame-interval stalls are found by the interval, with or without frame numbers missing."""
import numpy as np
import pytest

from drivers.frame_timing import Stall, StallDetector, find_stalls, summarize

DT = 1 / 30


def test_a_steady_stream_with_jitter_has_no_stall():
    rng = np.random.default_rng(1)
    t = np.arange(300) * DT + rng.uniform(-0.2, 0.2, 300) * DT  # intervals 0.6..1.4 nominal
    assert find_stalls(t, range(300), DT) == []
    assert summarize([]) == {"stalls": 0, "without_missing_frames": 0, "longest_s": 0.0, "longest": None}


def test_a_stall_with_every_frame_number_present_is_counted():
    t = list(np.arange(10) * DT)
    t += [t[-1] + 0.4 + i * DT for i in range(1, 6)]  # a 0.4 s pause, numbering goes on
    stalls = find_stalls(t, range(len(t)), DT)
    assert stalls == [Stall(t=pytest.approx(t[10]), interval=pytest.approx(0.4 + DT), missing=0)]
    assert summarize(stalls)["without_missing_frames"] == 1


def test_dropped_frames_are_a_stall_with_their_count():
    seqs = [0, 1, 2, 6, 7, 8]  # three lost: the interval is four nominal
    t = [s * DT for s in seqs]
    stalls = find_stalls(t, seqs, DT)
    assert [(s.missing, round(s.interval / DT)) for s in stalls] == [(3, 4)]
    summary = summarize(stalls)
    assert summary["stalls"] == 1 and summary["without_missing_frames"] == 0
    assert summary["longest_s"] == pytest.approx(4 * DT) and summary["longest"]["missing"] == 3


def test_the_threshold_is_one_and_a_half_nominal_intervals():
    detector = StallDetector(DT)
    assert detector.update(0.0, 0) is None
    assert detector.update(1.5 * DT, 1) is None  # at the threshold: not yet
    assert detector.update(1.5 * DT + 1.51 * DT, 2) is not None
    assert len(detector.stalls) == 1
    with pytest.raises(ValueError, match="must be > 0 s"):
        StallDetector(0.0)
