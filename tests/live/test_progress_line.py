"""`rig run`'s progress when stderr is not a terminal: plain lines now and then, not a bar."""
import io

from rig.cli.common import Progress


def test_plain_lines_when_not_a_terminal():
    out = io.StringIO()
    bar = Progress("run", stream=out, plain_every=3600.0)
    bar(0.1, 1.0, "b2 +3 (exp +3)  b1 +0 (exp +0)")
    bar(0.2, 2.0, "later")  # within plain_every of the first: not written
    assert out.getvalue() == "run  10.0%  t=1.00 s  b2 +3 (exp +3)  b1 +0 (exp +0)\n"
    quiet = io.StringIO()
    Progress("run", stream=quiet, enabled=False, plain_every=1.0)(0.5, 1.0, "x")
    assert quiet.getvalue() == ""


def test_the_eta_goes_by_the_rate_since_the_first_report(monkeypatch):
    """10 s of setup before the run reports 0 %, then 10 % a second: 9 s left at 10 %, not 18."""
    import rig.cli.common as common

    now = [100.0]
    monkeypatch.setattr(common.time, "monotonic", lambda: now[0])
    out = io.StringIO()
    bar = Progress("run", stream=out, enabled=True)
    now[0] = 110.0
    bar(0.0, None)
    now[0] = 111.0
    bar(0.1, None)
    assert out.getvalue().rsplit("\r", 1)[-1].strip().endswith("10.0%  ETA    9 s")
    bar(1.0, None)  # at the end: the whole time, setup included
    assert out.getvalue().rsplit("\r", 1)[-1].strip().endswith("100.0%   11.0 s")
