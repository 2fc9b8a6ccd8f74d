"""First-day mistakes: each gets a message that points to the fix, and exit 2."""
from __future__ import annotations

import pytest

from rig.cli.main import main

PROTOCOL = "protocols/nanocube_translation_x.py"


@pytest.mark.parametrize("typo, fix", [("--real-time", "--realtime"), ("--over-write", "--overwrite")])
def test_a_mistyped_option_gets_the_close_match(typo, fix, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", PROTOCOL, typo])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert f"unrecognized arguments: {typo}" in err and f"did you mean {typo} -> {fix}?" in err


def test_an_option_far_from_any_gets_no_guess(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["run", PROTOCOL, "--zzzzqqq"])
    assert stop.value.code == 2 and "did you mean" not in capsys.readouterr().err
