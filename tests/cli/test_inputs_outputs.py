"""Inputs and outputs of every command: no output overwrites an input, another output or an existing
file (without --overwrite), a run's log is claimed exclusively, and hostile settings, protocols and
camera options are refused in one line (exit 2) before anything moves, within bounded time and
memory (the hostile cases run in a child process, measured)."""
import hashlib
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from tests.helpers.child_measure import measure
from rig.cli.main import main
from rig.core.files import LogFile, OutputError, replacing, safe_name
from rig.log.reader import LogReader
from rig.log.writer import Recorder

ROOT = Path(__file__).resolve().parents[2]
PROTOCOLS = ROOT / "protocols"
TRANSLATION = PROTOCOLS / "nanocube_translation_x.py"
SECONDS, MEGABYTES = 30.0, 600.0  # generous: a refusal takes a fraction of these (rig's imports included)

MEASURED: dict[str, tuple[float, float]] = {}


def measured(case: str, *args: str, cwd: Path = ROOT) -> dict:
    """`rig ARGS` in a child process: exit code, output, wall time and peak RSS, within the bounds."""
    result = measure([sys.executable, "-m", "rig.cli", *args], cwd=cwd)
    MEASURED[case] = (result["seconds"], result["mb"])
    print(f"{case}: {result['seconds']:.2f} s, {result['mb']:.0f} MB: {result['err'].strip()}")
    assert "Traceback" not in result["err"], result["err"]
    assert result["seconds"] < SECONDS and result["mb"] < MEGABYTES, (case, result["seconds"], result["mb"])
    return result


def one_line(result: dict, code: int, needle: str) -> None:
    lines = result["err"].strip().splitlines()
    assert result["rc"] == code and len(lines) == 1 and needle in lines[0], (result["rc"], lines)


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("io") / "translation.mcap"
    assert main(["run", str(TRANSLATION), "--out", str(out), "--quiet"]) == 0
    return out


def _refused(capsys, argv: list[str], needle: str, code: int = 2) -> None:
    capsys.readouterr()
    assert main(argv) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


# ---- outputs -------------------------------------------------------------------------------

def test_run_never_overwrites_an_input_another_output_or_an_existing_file(tmp_path, capsys):
    protocol = tmp_path / "copy.py"
    protocol.write_text(TRANSLATION.read_text())
    before = digest(protocol)
    _refused(capsys, ["run", str(protocol), "--out", str(protocol)], "that is the protocol itself")
    (tmp_path / "link.mcap").symlink_to(protocol)
    _refused(capsys, ["run", str(protocol), "--out", str(tmp_path / "link.mcap")], "that is the protocol itself")
    os.link(protocol, tmp_path / "hard.mcap")
    _refused(capsys, ["run", str(protocol), "--out", str(tmp_path / "hard.mcap")], "that is the protocol itself")
    _refused(capsys, ["run", str(protocol), "--out", str(tmp_path / "x.mcap"), "--plot", str(tmp_path / "x.mcap")],
             "the same file as --out")
    _refused(capsys, ["run", str(protocol), "--out", str(tmp_path / "run.png")], "that is the log itself")
    _refused(capsys, ["run", str(protocol), "--plot", str(tmp_path / "x.nosuchformat")], "expected a .png file")
    _refused(capsys, ["run", str(protocol), "--plot", str(tmp_path / "no" / "x.png")], "no such folder")
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"a log worth keeping")
    _refused(capsys, ["run", str(protocol), "--out", str(existing)], "exists; give --overwrite")
    assert existing.read_bytes() == b"a log worth keeping" and digest(protocol) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy.py", "hard.mcap", "link.mcap", "old.mcap"]
    assert main(["run", str(protocol), "--out", str(existing), "--overwrite", "--quiet"]) == 0
    with LogReader(existing) as reader:
        assert reader.summary()["messages"] > 100
    assert (tmp_path / "old.png").stat().st_size > 1000
    # the plot beside the log exists now: a new run onto the same log needs --overwrite for both
    _refused(capsys, ["run", str(protocol), "--out", str(existing)], "exists; give --overwrite")


def test_offline_outputs_never_overwrite_their_log(log, tmp_path, capsys):
    before = digest(log)
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    for argv in (["analyze", str(log), "--out", str(log)], ["analyze", str(log), "--csv", str(log)],
                 ["analyze", str(log), "--plot", str(link)], ["sweep", str(log), "--set", "tau_p=0.1", "--csv", str(log)],
                 ["compare", str(log), "--plot", str(link)], ["report", str(log), "-o", str(link)]):
        _refused(capsys, argv, "itself")
    _refused(capsys, ["analyze", str(log), "--csv", str(tmp_path / "a.png"), "--plot", str(tmp_path / "a.png")],
             "the same file as --csv")
    _refused(capsys, ["analyze", str(log), "--plot", str(tmp_path / "a.csv")], "expected a .png file")
    _refused(capsys, ["analyze", str(log), "--out", str(tmp_path / "a.mcap"), "--csv", str(tmp_path / "a.mcap")],
             "the same file as --out")
    _refused(capsys, ["compare", str(log), "--plot", str(tmp_path / "t.nosuchformat")], "expected a .png file (or .pdf, .svg")
    assert digest(log) == before
    csv = tmp_path / "t.csv"
    assert main(["analyze", str(log), "--csv", str(csv), "--quiet"]) == 0
    _refused(capsys, ["analyze", str(log), "--csv", str(csv)], "exists; give --overwrite")
    assert main(["analyze", str(log), "--csv", str(csv), "--overwrite", "--quiet"]) == 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left


def test_calibrate_refuses_to_write_over_its_protocol(tmp_path, capsys):
    protocol = tmp_path / "p.json"
    protocol.write_text(TRANSLATION.read_text())
    before = digest(protocol)
    _refused(capsys, ["calibrate", str(protocol), "--out", str(protocol)], "that is the protocol itself")
    _refused(capsys, ["calibrate", str(TRANSLATION), "--center", "nan,nan", "--out", str(tmp_path / "c.json")],
             "--center")
    assert digest(protocol) == before


def test_csv_to_stdout_with_several_logs(log, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["analyze", str(log), str(log), "--csv", "-", "--jobs", "1", "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out.splitlines()[0].startswith("log,estimator,model") and "translation.mcap" in err
    assert not (tmp_path / "-").exists()


def test_a_log_is_claimed_exclusively_and_locked(tmp_path):
    path = tmp_path / "a.mcap"
    first = LogFile(path)
    with pytest.raises(OutputError, match="exists"):
        LogFile(path)
    with pytest.raises(OutputError, match="being written by another run"):
        LogFile(path, overwrite=True)  # the lock: the running log cannot be pulled away
    first.abandon()  # nothing recorded: the empty claim goes
    assert not path.exists()
    a = LogFile.fresh(tmp_path, "../../..", "20240101-000000")
    b = LogFile.fresh(tmp_path, "../../..", "20240101-000000")
    assert a.path.parent == tmp_path == b.path.parent
    assert (a.path.name, b.path.name) == ("run_20240101-000000.mcap", "run_20240101-000000-2.mcap")
    assert safe_name("v1.2 \x1b]0;x\x07") == "v1.2_0_x" and safe_name("x" * 1000) == "x" * 100
    with pytest.raises(OutputError, match="exists"):
        with replacing(a.path) as tmp:  # a derived output never replaces a file without overwrite
            tmp.write_text("x")
    assert {p.name for p in tmp_path.iterdir()} == {a.path.name, b.path.name}


def test_two_runs_onto_one_log_the_second_is_refused(tmp_path):
    out = tmp_path / "same.mcap"
    args = ["-m", "rig.cli", "run", str(TRANSLATION), "--out", str(out), "--realtime", "--quiet"]
    first = subprocess.Popen([sys.executable, *args], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True)
    try:
        deadline = 60
        # recording frames (past its set-up, whose metadata a SIGTERM there would not have written yet)
        while not (out.exists() and out.stat().st_size > 200_000) and deadline > 0 and first.poll() is None:
            threading.Event().wait(0.1)
            deadline -= 0.1
        # held still while the second starts, so it is still writing however slowly a busy machine starts
        # the second (at a load of 8 the first's 12 s protocol ended first, and the second ran in full)
        first.send_signal(signal.SIGSTOP)
        second = subprocess.run([sys.executable, *args, "--overwrite"], cwd=ROOT, capture_output=True, text=True,
                                timeout=120)
        assert second.returncode == 2 and "being written by another run" in second.stderr, second.stderr
    finally:
        first.send_signal(signal.SIGCONT)
        first.terminate()
        first.communicate(timeout=60)
    with LogReader(out) as reader:  # the first run's log, stopped by SIGTERM, is whole and its own
        assert reader.metadata()["protocol"]["name"]


# ---- settings ------------------------------------------------------------------------------

@pytest.mark.parametrize("setting, needle", [
    ("substeps=1e30", "setting 'substeps' of smo must be below 1e+09"), ("substeps=20000", "in 1..10000"),
    ("tau_p=inf", "expected a finite float"), ("M=inf", "expected a finite float"),
    ("M=1e308", "setting 'M' of smo must be below"), ("wn=1e300", "setting 'wn' of smo must be below"),
    ("tau_c=11", "in 0..10"),
])
def test_hostile_settings_from_the_command_line(log, capsys, setting, needle):
    _refused(capsys, ["analyze", str(log), "--set", setting, "--quiet"], needle)


@pytest.mark.parametrize("option", [["--scale", "inf", "--center", "1,1"], ["--scale", "1e-300", "--center", "1,1"],
                                    ["--scale", "0", "--center", "1,1"], ["--scale", "-1", "--center", "1,1"],
                                    ["--center", "nan,nan"], ["--center", "inf,0"], ["--markers", "100000"]])
def test_hostile_reading_options(log, capsys, option):
    _refused(capsys, ["analyze", str(log), *option, "--quiet"], "--scale" if "--scale" in option else
             "--center" if "--center" in option else "1..64")  # marks or points: at most 64


def _with_metadata(source: Path, out: Path, change) -> Path:
    """A copy of a run's log (metadata and frames) with its metadata changed by change(meta)."""
    with LogReader(source) as reader:
        meta = reader.metadata()
        change(meta)
        with Recorder(out, time_offset=float(meta["clock"]["time_offset"])) as rec:
            for name, values in meta.items():
                rec.metadata(name, values)
            for frame in reader.frames():
                rec.image(frame)
    return out


@pytest.mark.parametrize("case, change, needle", [
    ("substeps 1e8", lambda m: m["estimator"]["settings"].update(substeps=100_000_000), "substeps"),
    ("blur 1e9", lambda m: m["estimator"]["features"].update(blur=1_000_000_001), "blur"),
    ("blur 99999", lambda m: m["estimator"]["features"].update(blur=99999), "blur"),
    ("100000 marks", lambda m: m["capture"].update(markers_m=[[0.0, 0.0]] * 100_000), "1..64"),
    ("unknown feature", lambda m: m["estimator"]["features"].update(bogus=1), "bogus"),
])
def test_hostile_settings_in_a_log_are_refused_at_once(log, tmp_path, case, change, needle):
    hostile = _with_metadata(log, tmp_path / "hostile.mcap", change)
    for command in ("analyze", "report"):
        result = measured(f"{command}: log with {case}", command, str(hostile), "--quiet")
        one_line(result, 2, needle)
    assert not (tmp_path / "hostile.html").exists()


# ---- protocols -----------------------------------------------------------------------------

HEADER = "from rig.profiles import *\nfrom rig.protocol import Protocol\nfrom rig.units import um, um_s\n"


@pytest.mark.parametrize("case, body, needle", [
    ("dwell 1e9 s", "PROTOCOL = Protocol('p', dwell(1e9), um(50, 50, 50))", "longer than the 86400 s"),
    ("dwell 1e5 s", "PROTOCOL = Protocol('p', dwell(1e5), um(50, 50, 50))", "longer than the 86400 s"),
    ("repeat 1e9", "PROTOCOL = Protocol('p', dwell(1) * 10**9, um(50, 50, 50))", "at most 10000 segments"),
    ("added 2e4 times", "p = dwell(1)\nfor _ in range(20000): p = p + dwell(1)\nPROTOCOL = Protocol('p', p, um(50, 50, 50))",
     "at most 10000 segments"),
    ("nan circle phase", "PROTOCOL = Protocol('p', circle(um(10), 3.14, revolutions=1, phase=float('nan')), um(50, 50, 50))",
     "phase must be a finite number"),
    ("nan sine phase", "PROTOCOL = Protocol('p', sine(um_s(5), 1.0, cycles=1, phase=float('nan')), um(50, 50, 50))",
     "phase must be a finite number"),
    ("inf radius", "PROTOCOL = Protocol('p', circle(float('inf'), 3.14, revolutions=1), um(50, 50, 50))",
     "radius must be a finite number"),
    ("sys.exit(0)", "import sys\nsys.exit(0)", "calls sys.exit(0)"),
    ("KeyboardInterrupt", "raise KeyboardInterrupt", "raises KeyboardInterrupt itself"),
    ("65 marks", "from rig.protocol import Capture\nPROTOCOL = Protocol('p', dwell(1), um(50, 50, 50), "
                 "capture=Capture(markers=((0.0, 0.0),) * 65))", "1..64"),
])
def test_hostile_protocols_are_refused_before_anything(tmp_path, case, body, needle):
    script = tmp_path / "p.py"
    script.write_text(HEADER + body + "\n")
    result = measured(f"protocol: {case}", "run", str(script), "--out", str(tmp_path / "x.mcap"), "--quiet")
    one_line(result, 2, needle)
    assert "interrupted" not in result["err"] and not (tmp_path / "x.mcap").exists()


def test_a_long_profile_is_checked_exactly_and_cheaply():
    import time
    import tracemalloc

    from drivers.interfaces import StageLimits
    from rig.run.profiles import MAX_SAMPLES, circle, circle_start, dwell
    from rig.run.stage_limits import check_profile

    limits = StageLimits((0, 0, 0), (100e-6,) * 3, (1e-3,) * 3, (0.5,) * 3)
    profile = dwell(80_000.0) + circle(10e-6, 1.0, duration=5000.0, spin_up=1.0, phase=0.3)
    start = circle_start((50e-6, 50e-6, 50e-6), 10e-6, 0.3)
    tracemalloc.start()
    began = time.monotonic()
    check_profile(profile, start, limits)
    lo, hi = profile.envelope(start)
    seconds, (_, peak) = time.monotonic() - began, tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(f"limit check of an 85000 s profile: {seconds:.2f} s, {peak / 1e6:.0f} MB")
    assert seconds < 10 and peak < 200e6
    assert len(profile.sample_times()) < MAX_SAMPLES + 100
    assert np.allclose([lo[0], hi[0], lo[1], hi[1]], [40e-6, 60e-6, 40e-6, 60e-6], atol=1e-15, rtol=0)


def test_a_bad_calibration_file_is_bad_input(tmp_path, capsys):
    bad = tmp_path / "cal.json"
    bad.write_text("{not json")
    _refused(capsys, ["run", str(TRANSLATION), "--calibration", str(bad), "--out", str(tmp_path / "x.mcap")],
             "not a rig calibration file")
    assert not (tmp_path / "x.mcap").exists()


# ---- camera --------------------------------------------------------------------------------

@pytest.mark.parametrize("case, spec, code, needle", [
    ("drop=1", "sim?drop=1", 2, "must be a probability in [0, 1)"),
    ("drop=-0.1", "sim?drop=-0.1", 2, "must be a probability in [0, 1)"),
    ("jitter=0.05", "sim?jitter=0.05", 2, "0.25 of the frame interval"),
    ("drop=0.999", "sim?drop=0.999", 1, "no frame within 2 s"),
])
def test_camera_options_that_would_hang_or_reorder(tmp_path, case, spec, code, needle):
    result = measured(f"camera {case}", "run", str(TRANSLATION), "--camera", spec, "--out",
                      str(tmp_path / "x.mcap"), "--quiet")
    one_line(result, code, needle)


def test_the_most_jitter_allowed_keeps_stamps_in_order(tmp_path):
    out = tmp_path / "j.mcap"
    # completes; stamps that wander by a quarter frame look like stalls, which the verdict says (exit 3)
    assert main(["run", str(TRANSLATION), "--camera", "sim?jitter=0.0083", "--out", str(out), "--quiet"]) == 3
    with LogReader(out) as reader:
        t = np.array([f.t for f in reader.frames()])
    assert np.all(np.diff(t) > 0)


# ---- terminal ------------------------------------------------------------------------------

def test_ctrl_c_outside_a_run_says_only_interrupted(log, capsys, monkeypatch):
    import rig.cli.analyze

    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(rig.cli.analyze, "cmd_analyze", interrupted)
    capsys.readouterr()
    assert main(["analyze", str(log)]) == 130
    assert capsys.readouterr().err.strip() == "rig: interrupted"


def test_library_warnings_stay_off_stderr(tmp_path):
    script = ("import sys, warnings, numpy as np\nfrom rig.cli.library_noise import quiet_warnings\nquiet_warnings()\n"
              "np.mean(np.array([]))\nwarnings.warn('x')\nimport cv2\nprint(cv2.utils.logging.getLogLevel())\n")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT,
                         env={k: v for k, v in os.environ.items() if k not in ("PYTHONWARNINGS", "OPENCV_LOG_LEVEL")})
    assert run.returncode == 0 and run.stderr == "", run.stderr
    assert int(run.stdout) <= 2  # cv2: 2 = errors only


def test_measured_bounds():
    """The time and memory each hostile case took (printed with -s)."""
    for case, (seconds, mb) in sorted(MEASURED.items()):
        print(f"{case:<40} {seconds:6.2f} s {mb:6.0f} MB")


PNG_PROBE = r"""
import os, struct, sys, zlib
import cv2, numpy as np
import rig.cli.info
from rig.cli import main as entry
ok, buf = cv2.imencode(".png", np.zeros((8, 8), np.uint8))
data = bytes(buf)
part = lambda kind, body: struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
bad = data[:33] + part(b"iCCP", b"x\x00\x00" + zlib.compress(b"garbage")) + data[33:]
def decode(args):
    cv2.imdecode(np.frombuffer(bad, np.uint8), cv2.IMREAD_UNCHANGED)  # libpng warns on fd 2
    os.write(2, b"a native line of substance\n")
    print("rig's own line", file=sys.stderr)
    return 0
rig.cli.info.cmd_info = decode  # `rig info` looks its function up when it runs
sys.argv = ["rig", "info", "x.mcap"]
sys.exit(entry.main())
"""


def test_libpng_warnings_are_filtered_from_stderr_the_rest_kept():
    run = subprocess.run([sys.executable, "-c", PNG_PROBE], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    assert "libpng" not in run.stderr
    assert sorted(run.stderr.splitlines()) == ["a native line of substance", "rig's own line"]
