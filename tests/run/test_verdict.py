"""Results a lab can trust: the wall clock of a run, its outcome, and the verdict on every result.

Each bad case (gain below the marks' speed, marks out of view, dropped frames, a stall, an
interrupted run, a diverging estimate) gives its reason and exit code 3 (130 interrupted); a
clean run stays 0 with `verdict: trustworthy`.
"""
import json
import signal
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader

import rig
from drivers.interfaces import Frame
from rig.cli.main import main
from rig.core.verdict import FrameData, VerdictSettings, judge
from rig.log import outcome as outcomes
from rig.log.reader import LogReader
from rig.log.writer import Recorder

ROOT = Path(__file__).resolve().parents[2]
CIRCLE = ROOT / "protocols" / "nanocube_circle.py"

SHORT = '''
from rig.profiles import constant, dwell, ramp
from rig.protocol import Capture, EstimatorSpec, Protocol
from rig.units import um, um_s

PROTOCOL = Protocol(name="short", start=um(20, 50, 50), profile=dwell(0.3) + ramp((0, 0, 0), um_s(6, 0, 0), accel=1e-3)
                    + constant(um_s(6, 0, 0), 1.0) + ramp(um_s(6, 0, 0), (0, 0, 0), accel=1e-3),
                    capture=Capture(width=160, height=120, fps=30.0, scale=2.0e6, look_at=um(23, 50)),
                    estimator=EstimatorSpec("smo", model="translation", settings={"tau_p": 0.1}))
'''


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def circle_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("verdict") / "circle.mcap"
    assert main(["run", str(CIRCLE), "--out", str(out), "--quiet"]) == 0
    return out


# ---- the verdict's rules, on made-up frames ------------------------------------------------

def _frames(n=300, fps=30.0, **kw) -> FrameData:
    t = np.arange(n) / fps
    base = dict(t=t, seq=np.arange(n), flags=[()] * n, params=("b1",), estimated=np.full((n, 1), 10.0),
                expected=np.full((n, 1), 10.0), fps=fps, size=(320, 240))
    return FrameData(**{**base, **kw})


def test_clean_frames_are_trustworthy_and_each_rule_names_its_numbers():
    assert judge(_frames()).trustworthy
    kept = np.delete(np.arange(300), np.arange(10, 300, 10))  # every 10th frame lost
    v = judge(_frames(n=len(kept), t=kept / 30.0, seq=kept))
    assert v.reasons[0].code == "dropped_frames" and "29 of 300 frames dropped (9.7 %" in v.reasons[0].text
    t = np.arange(300) / 30.0
    t[150:] += 0.5  # one 0.5 s pause, every number present
    v = judge(_frames(t=t))
    assert [r.code for r in v.reasons] == ["stall"] and "533 ms" in v.reasons[0].text
    flags = [("sliding_lost",)] * 100 + [()] * 200
    v = judge(_frames(flags=flags, settings={"M": 30}))
    assert v.reasons[0].code == "sliding_lost" and "100 of 300 moving frames (33 %)" in v.reasons[0].text
    assert judge(_frames(flags=[("sliding_lost",)] * 6 + [()] * 294)).trustworthy  # 2 % is the limit
    est = np.full((300, 1), 10.0)
    est[200:] = 1e85
    assert judge(_frames(estimated=est)).reasons[0].code == "diverged"
    strict = VerdictSettings(max_sliding_lost_pct=1.0)
    assert not judge(_frames(flags=[("sliding_lost",)] * 6 + [()] * 294), strict).trustworthy


def test_an_outcome_is_read_back_even_from_a_log_cut_short():
    assert outcomes.read({}, complete=False).status == outcomes.CUT_SHORT
    assert outcomes.read({}, complete=True).status == outcomes.NOT_RECORDED  # not rig's, or older: no reason
    back = outcomes.read({"outcome": {"status": "interrupted", "signal": "SIGTERM", "reason": "stage stopped",
                                      "profile_t_s": 4.0}}, complete=False)
    assert back.line() == "interrupted (SIGTERM) at profile t=4.00 s: stage stopped"
    assert back.verdict_reason()[0] == "interrupted"
    assert judge(_frames(outcome=back.verdict_reason())).reasons[0].code == "interrupted"


# ---- the wall clock ---------------------------------------------------------------------------

def test_a_realtime_run_is_stamped_on_the_wall_clock(tmp_path, circle_log, capsys):
    """(circle_log first: this process has imported and compiled everything, so the run starts at once.)"""
    protocol, out = tmp_path / "short.py", tmp_path / "short.mcap"
    protocol.write_text(SHORT)
    started = time.time()
    assert main(["run", str(protocol), "--realtime", "--out", str(out), "--quiet"]) in (0, 3)  # verdict: not here
    ended = time.time()
    printed = capsys.readouterr().out
    capture = rig.open(out).capture  # the capture counters, in the summary and in the log
    assert capture["decoupled"] and capture["frames"] >= 50 and capture["longest_interval_s"] > 0
    assert capture["after_end"] >= 1  # the frame that ended the loop (and any still buffered): logged
    line = (f"capture: {capture['frames']} frames delivered ({capture['after_end']} after the run's end, logged as "
            f"images only), dropped {capture['camera_dropped']} by the camera (frame numbers missing), "
            f"{capture['dropped']} by the capture buffer; {capture['stalls']} stalls")
    assert line in printed, printed
    assert main(["info", str(out), "--json"]) == 0
    assert _json(capsys)["capture"] == capture
    with open(out, "rb") as f:
        messages = list(make_reader(f).iter_messages())
    first = min(m.log_time for _, _, m in messages) / 1e9
    last = max(m.log_time for _, _, m in messages) / 1e9
    assert started <= first < started + 1.0 and last <= ended
    images = [m for _, c, m in messages if c.topic == "/camera/image"]
    assert images and all(m.publish_time == m.log_time for m in images)
    with LogReader(out) as r:
        clock = r.metadata()["clock"]
    assert clock["virtual"] is False and clock["wall_at_origin"] == clock["time_offset"]
    assert "origin_s" in clock and "mapping" in clock


def test_a_virtual_clock_run_is_dated_at_its_start(circle_log):
    with LogReader(circle_log) as r:
        clock = r.metadata()["clock"]
    assert clock["virtual"] is True and abs(clock["time_offset"] - time.time()) < 3600  # today, not 1970


# ---- each case: its reason and exit code --------------------------------------------------------

def test_a_clean_run_is_trustworthy(circle_log, capsys):
    assert main(["analyze", str(circle_log)]) == 0
    assert "verdict: trustworthy" in capsys.readouterr().out
    assert main(["info", str(circle_log)]) == 0
    out = capsys.readouterr().out
    assert "outcome: complete" in out and "verdict: trustworthy" in out


def test_gain_below_the_marks_speed(circle_log, capsys, tmp_path):
    capsys.readouterr()
    csv = tmp_path / "m30.csv"
    assert main(["analyze", str(circle_log), "--set", "M=30", "--csv", str(csv)]) == 3
    captured = capsys.readouterr()
    line = [x for x in captured.out.splitlines() if x.startswith("verdict:")][0]
    assert "sliding lost on" in line and "gain M=30" in line
    assert captured.err.strip().splitlines()[-1].startswith("rig: not trustworthy: sliding lost on")
    sidecar = json.loads(Path(f"{csv}.verdict.json").read_text())
    assert sidecar["verdict"]["trustworthy"] is False and sidecar["outcome"]["status"] == "complete"
    assert main(["analyze", str(circle_log), "--set", "M=30", "--json"]) == 3
    got = _json(capsys)
    assert got["verdict"]["reasons"][0]["code"] == "sliding_lost"
    assert main(["sweep", str(circle_log), "--set", "M=30,200"]) == 3
    rows = capsys.readouterr().out.splitlines()
    assert any(r.split()[3] == "30" and "sliding_lost" in r.split()[-1] for r in rows if r.startswith("circle"))
    assert any(r.split()[3] == "200" and r.endswith("trustworthy") for r in rows if r.startswith("circle"))


def test_marks_leaving_the_image(tmp_path, capsys):
    """A foreign log (no rig metadata) whose one mark runs out of the image a third of the way in."""
    log = tmp_path / "leaving.mcap"
    with Recorder(log, time_offset=1.7e9) as rec:
        for k in range(90):
            image = np.full((120, 160), 210, np.uint8)
            cv2.circle(image, (int(round(100 + 2 * k)), 60), 6, 40, -1)
            rec.image(Frame(image=image, t=k / 30.0, seq=k))
    assert main(["analyze", str(log), "--json"]) == 3
    reasons = _json(capsys)["verdict"]["reasons"]
    assert reasons[0]["code"] == "no_lock" and "no_features" in reasons[0]["text"]


def test_dropped_frames(tmp_path, capsys):
    out = tmp_path / "drop.mcap"
    assert main(["run", str(CIRCLE), "--camera", "sim?drop=0.1", "--out", str(out), "--quiet"]) == 3
    captured = capsys.readouterr()
    assert "verdict: NOT trustworthy:" in captured.out and "frames dropped" in captured.out
    dropped = int(captured.out.split(" dropped)")[0].rpartition("(")[2])  # "circle: N frames (D dropped), ..."
    assert dropped > 0 and (f"dropped {dropped} by the camera (frame numbers missing), none buffered (virtual "
                            "clock); ") in captured.out  # the gaps are stalls as well, each with numbers missing
    assert "(0 with no number missing)" in captured.out
    assert "rig: not trustworthy:" in captured.err and out.exists()
    assert main(["report", str(out), "-o", str(tmp_path / "drop.html"), "--quiet"]) == 3  # exits as analyze does
    page = (tmp_path / "drop.html").read_text()
    assert "verdict: NOT trustworthy" in page and "frame(s) dropped" in page
    assert "no frames lost" not in page


def test_a_half_second_stall(tmp_path, capsys):
    out = tmp_path / "stall.mcap"
    assert main(["run", str(CIRCLE), "--camera", "sim?stall=0.5&stall_at=3", "--out", str(out), "--quiet"]) == 3
    assert "frames stalled for 533 ms" in capsys.readouterr().out
    assert main(["analyze", str(out), "--json"]) == 3  # the log says the same
    assert [r["code"] for r in _json(capsys)["verdict"]["reasons"]] == ["stall"]


def test_a_diverging_estimate(circle_log, capsys):
    """The combined control's linear gain past what the observer's sub-steps integrate stably."""
    assert main(["analyze", str(circle_log), "--set", "D=2e4", "--json"]) == 3
    reason = _json(capsys)["verdict"]["reasons"][0]
    assert reason["code"] == "diverged" and "omega reached" in reason["text"]


def test_an_interrupted_run_says_so_everywhere(tmp_path, rig_process, capsys):
    out = tmp_path / "interrupted.mcap"
    run = rig_process("run", str(CIRCLE), "--realtime", "--out", str(out))
    run.wait_for_log(out, 400_000)
    run.proc.send_signal(signal.SIGINT)
    code, stderr = run.finish()
    assert code == 130 and "interrupted (SIGINT)" in stderr
    with LogReader(out) as r:
        meta = r.metadata()
        events = [m["message"] for _, m in r.messages("/events")]
    assert meta["outcome"]["status"] == "interrupted" and meta["outcome"]["signal"] == "SIGINT"
    assert any(e.startswith("outcome: interrupted (SIGINT)") for e in events)
    assert main(["info", str(out)]) == 0
    assert "outcome: interrupted (SIGINT)" in capsys.readouterr().out
    assert main(["analyze", str(out)]) == 3
    captured = capsys.readouterr()
    assert "outcome: interrupted (SIGINT)" in captured.out and "run interrupted" in captured.err
    assert main(["report", str(out), "-o", str(tmp_path / "i.html"), "--quiet"]) == 3  # as analyze
    assert "run interrupted (SIGINT)" in (tmp_path / "i.html").read_text()


def test_a_driver_fault_is_recorded_as_aborted(tmp_path, capsys, monkeypatch):
    """A stage that faults mid-run: exit 1, the log says aborted with the fault."""
    import drivers.registry
    from drivers.interfaces import StageError

    real = drivers.registry.open_stage

    def faulty(*a, **k):
        stage = real(*a, **k)
        polls = iter(range(10**9))
        poll = stage.poll

        def failing_poll():
            if next(polls) == 60:
                raise StageError("controller error 5 (motion error)")
            return poll()

        stage.poll = failing_poll
        return stage

    monkeypatch.setattr(drivers.registry, "open_stage", faulty)
    out = tmp_path / "fault.mcap"
    assert main(["run", str(CIRCLE), "--out", str(out), "--quiet"]) == 1
    with LogReader(out) as r:
        outcome = outcomes.read(r.metadata(), r.summary().get("complete", True))
    assert outcome.status == "aborted" and "StageError: controller error 5" in outcome.reason
    assert main(["info", str(out)]) == 0
    assert "outcome: aborted at profile t=" in capsys.readouterr().out
