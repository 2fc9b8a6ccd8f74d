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
