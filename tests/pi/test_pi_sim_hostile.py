"""The simulated E-727 answers every malformed command with a GCS error code, never an internal
error; its time trigger has a floor; its trigger log never replaces an existing file."""
from __future__ import annotations

import hashlib

import pytest

from simulators.pi_gcs_sim import _COMMANDS, ERR_INTERNAL, NanoCubeController, main
from simulators.pi_trigger import MIN_STEP

BAD_ARGUMENTS = ["A", "A 1", "1 A", "A A", "NAN", "1 NAN", "INF 1", "1 1 A", "A 1 1", "1 A 1", "-1", "99999999999999999999",
                 "1e400", "1 2 3 4 5", "0x10", "Z 1", "1 -INF", "."]


def test_every_bad_command_answers_a_gcs_error_code():
    ctl = NanoCubeController()
    ctl.handle("SVO 1 1 2 1 3 1")
    internal = []
    for name in _COMMANDS:
        for args in BAD_ARGUMENTS:
            ctl.handle(f"{name} {args}")  # no exception escapes: the controller answers
            code = int(ctl.handle("ERR?"))
            if code == ERR_INTERNAL:
                internal.append(f"{name} {args}")
            ctl.handle("STP")
            ctl.handle("ERR?")
            ctl.handle("SVO 1 1 2 1 3 1")
    assert internal == []


def test_tro_with_a_letter_for_a_line_is_a_syntax_error():
    ctl = NanoCubeController()
    ctl.handle("TRO A 1")
    assert ctl.handle("ERR?") == "1\n"


@pytest.mark.parametrize("step, code", [("50e-6", 17), ("0.0009", 17), ("0", 17), (str(MIN_STEP), 0), ("0.0333", 0)])
def test_a_time_trigger_step_under_the_floor_is_refused(step, code):
    ctl = NanoCubeController()
    ctl.handle(f"CTO 1 3 1 1 1 {step}")
    assert ctl.handle("ERR?") == f"{code}\n"
    assert ctl.handle("CTO? 1 3") == ("1 3=1\n" if code == 0 else "1 3=0\n")  # a refused command applies nothing


def test_an_existing_trigger_log_is_never_truncated(tmp_path, capsys):
    existing = tmp_path / "edges.txt"
    existing.write_text("somebody's data\n")
    before = hashlib.sha256(existing.read_bytes()).hexdigest()
    assert main(["--trigger-log", str(existing)]) == 2
    err = capsys.readouterr().err
    assert "--trigger-log" in err and "give a new file" in err and "Traceback" not in err
    assert hashlib.sha256(existing.read_bytes()).hexdigest() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["edges.txt"]


def test_a_closed_stage_can_be_connected_again_in_the_same_process(stage_factory, sim):
    """A campaign connects for its preflight, closes, and connects for each run: no descriptor of
    the port (and its exclusive lock) may outlive close()."""
    first = stage_factory(sim.pty)
    first.close()
    second = stage_factory(sim.pty)
    assert second.limits() is not None
