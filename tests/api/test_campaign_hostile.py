"""Campaigns attacked through their manifest and their folder: a resume runs the script named and
hashed, as the campaign started, writing only inside DIR; bad manifests, a second process on the
folder and huge plans are bad input (exit 2) before anything runs."""
from __future__ import annotations

import fcntl
import json
import os
import shutil

import pytest

import rig
from tests.helpers.api_logs import SPEED_PROTOCOL
from rig.cli.main import main
from rig.run.campaign import LOCK, MANIFEST, MAX_PLANNED_RUNS, build
from rig.run.campaign_manifest import load
from rig.run.protocol import load_script
from tests.helpers.tree_state import tree, without

SHORT = ["--vary", "leg_s=0.5", "--repeat", "2"]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A two-run campaign made once; tests copy it and change the copy."""
    out = tmp_path_factory.mktemp("made") / "c"
    assert main(["run", str(SPEED_PROTOCOL), *SHORT, "--out-dir", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def campaign(finished, tmp_path):
    """A copy of the finished campaign with its second run's log gone (so a resume has one to run)."""
    out = tmp_path / "c"
    shutil.copytree(finished, out)
    manifest = json.loads((out / MANIFEST).read_text())
    (out / manifest["runs"][1]["log"]).unlink()
    return out


def edit(folder, change) -> None:
    data = json.loads((folder / MANIFEST).read_text())
    change(data)
    (folder / MANIFEST).write_text(json.dumps(data))


def resume(folder, *extra) -> list[str]:
    return ["run", str(SPEED_PROTOCOL), "--out-dir", str(folder), "--resume", "--quiet", *extra]


def test_resume_runs_the_script_it_hashed_never_the_manifests(campaign, tmp_path, capsys):
    marker = tmp_path / "evil-ran"
    evil = tmp_path / "evil.py"
    evil.write_text(SPEED_PROTOCOL.read_text() + f"\nopen({str(marker)!r}, 'w').write('ran')\n")
    edit(campaign, lambda d: d.update(protocol=str(evil)))
    assert main(resume(campaign)) == 0
    assert not marker.exists()
    # the evil script on the command line is refused by its hash, before it runs a line
    assert main(["run", str(evil), "--out-dir", str(campaign), "--resume", "--quiet"]) == 2
    assert "sha256 differs" in capsys.readouterr().err and not marker.exists()


@pytest.mark.parametrize("log", ["../outside.mcap", "sub/../../outside.mcap", "ABSOLUTE", "", ".", "..",
                                 "sub/x.mcap", ".campaign.lock", "campaign.json"])
def test_manifest_log_names_never_leave_the_folder(campaign, tmp_path, capsys, log):
    outside = tmp_path / "outside.mcap"
    outside.write_bytes(b"precious")
    log = str(outside) if log == "ABSOLUTE" else log
    edit(campaign, lambda d: d["runs"][1].update(log=log))
    before = tree(tmp_path)
    assert main(resume(campaign)) == 2
    err = capsys.readouterr().err
    assert "not a file name inside" in err or "ends in .mcap" in err
    assert "Traceback" not in err
    assert without(tree(tmp_path), "c/.campaign.lock") == without(before, "c/.campaign.lock")


@pytest.mark.parametrize("change, says", [
    (lambda d: d.update(repeat="2"), "repeat: expected int"),
    (lambda d: d.update(seed=1.5), "seed: expected int"),
    (lambda d: d.update(runs={}), "runs must be a list"),
    (lambda d: d["runs"][0].update(index="0"), "runs[0].index: expected int"),
    (lambda d: d["runs"][0].update(params={"leg_s": 1}), "runs[0].params: expected an object of strings"),
    (lambda d: d["runs"][0].update(evil=1), "unknown field(s) 'evil'"),
    (lambda d: d["runs"][1].update(status="half"), "status 'half'"),
    (lambda d: d["runs"][1].update(log=d["runs"][0]["log"]), "two runs share one log"),
    (lambda d: d.pop("setup"), "missing field(s) setup"),
    (lambda d: d["setup"].update(realtime="yes"), "setup.realtime: expected bool"),
    (lambda d: d["setup"].update(calibration="../cal.json", calibration_sha256="0" * 64), "not a file name inside"),
    (lambda d: d.update(sha256=["x"]), "sha256: expected a sha256"),
    (lambda d: d.clear(), "missing field(s)"),
])
def test_wrong_manifest_fields_are_bad_input_naming_the_field(campaign, capsys, change, says):
    edit(campaign, change)
    before = tree(campaign)
    assert main(resume(campaign)) == 2
    err = capsys.readouterr().err
    assert says in err and "Traceback" not in err
    assert tree(campaign) == before


def test_a_manifest_that_is_a_link_or_not_json_is_refused(campaign, tmp_path, capsys):
    target = tmp_path / "elsewhere.json"
    (campaign / MANIFEST).rename(target)
    (campaign / MANIFEST).symlink_to(target)
    assert main(resume(campaign)) == 2
    assert "not a regular file" in capsys.readouterr().err
    (campaign / MANIFEST).unlink()
    (campaign / MANIFEST).write_text("[1, 2")
    assert main(resume(campaign)) == 2
    assert "unreadable campaign manifest" in capsys.readouterr().err


def test_a_second_process_on_the_folder_is_refused_at_once(campaign, capsys):
    fd = os.open(campaign / LOCK, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as a running `rig run --out-dir` holds it
    try:
        before = tree(campaign)
        assert main(resume(campaign)) == 2
        assert "another rig run is working on this campaign" in capsys.readouterr().err
        assert tree(campaign) == before
    finally:
        os.close(fd)
    assert main(resume(campaign)) == 0  # released: the resume goes ahead


def test_a_grid_over_the_cap_is_refused_before_anything_loads(tmp_path, capsys):
    out = tmp_path / "c"
    values = ",".join(str(v) for v in range(1, 1001))
    marker = tmp_path / "loaded"
    script = tmp_path / "p.py"
    script.write_text(SPEED_PROTOCOL.read_text() + f"\nopen({str(marker)!r}, 'w').write('x')\n")
    assert main(["run", str(script), "--vary", f"speed_um_s={values}", "--vary", f"leg_s={values}",
                 "--out-dir", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"1000000 runs planned (1000 x 1000 grid points x 1 repeats): a campaign has at most {MAX_PLANNED_RUNS}" \
        in err
    assert not marker.exists() and not out.exists()
    assert main(["run", str(script), "--repeat", str(MAX_PLANNED_RUNS + 1), "--out-dir", str(out), "--quiet"]) == 2
    assert "a campaign has at most" in capsys.readouterr().err and not marker.exists()


def test_a_manifest_of_too_many_runs_is_refused(campaign, capsys):
    def many(d):
        d["runs"] = [dict(d["runs"][0], index=i, log=f"r{i}.mcap") for i in range(200_000)]
    edit(campaign, many)
    assert main(resume(campaign)) == 2
    assert f"200000 runs planned, more than the {MAX_PLANNED_RUNS}" in capsys.readouterr().err


def test_the_protocol_is_executed_once_for_every_run(tmp_path, finished):
    script_file = tmp_path / "p.py"
    count = tmp_path / "count"
    script_file.write_text(SPEED_PROTOCOL.read_text() + f"\nopen({str(count)!r}, 'a').write('x')\n")
    plan = load(finished)
    runs = plan.runs * 50
    built = build(load_script(script_file), runs)
    assert len(built) == 100 and count.read_text() == "x"
    assert {b.params["leg_s"] for b in built} == {0.5}


def test_resume_refuses_another_setup_and_names_it(campaign, tmp_path, capsys):
    before = tree(campaign)
    for extra, says in ((["--stage", "pi:/dev/null"], "the campaign ran with stage 'sim'"),
                        (["--camera", "file:x"], "the campaign ran with camera 'sim'"),
                        (["--realtime"], "the campaign ran with realtime False"),
                        (["--seed", "3"], "the campaign ran with seed 0")):
        assert main(resume(campaign, *extra)) == 2
        assert says in capsys.readouterr().err
    cal = tmp_path / "cal.json"
    cal.write_text("{}")
    assert main(resume(campaign, "--calibration", str(cal))) == 2
    assert "the campaign ran with no calibration" in capsys.readouterr().err
    assert tree(campaign) == before
    assert main(resume(campaign, "--stage", "sim", "--seed", "0")) == 0  # naming the same is fine
    assert len(list(campaign.glob("*.mcap"))) == 2


@pytest.mark.slow
def test_a_realtime_campaign_over_the_pi_controller_resumes_on_it_in_real_time(tmp_path, capsys):
    from simulators.pty_link import SimulatorProcess

    out = tmp_path / "c"
    with SimulatorProcess("simulators.pi_gcs_sim") as sim:
        stage = f"pi:{sim.pty}"
        assert main(["run", str(SPEED_PROTOCOL), *SHORT, "--out-dir", str(out), "--stage", stage, "--realtime",
                     "--quiet"]) == 0
        manifest = json.loads((out / MANIFEST).read_text())
        assert manifest["setup"] == {"stage": stage, "camera": "sim", "realtime": True, "calibration": None,
                                     "calibration_sha256": None}
        second = out / manifest["runs"][1]["log"]
        second.unlink()
        assert main(resume(out, "--stage", "sim")) == 2  # another stage: refused, nothing run
        assert "the campaign ran with stage" in capsys.readouterr().err and not second.exists()
        assert main(resume(out)) == 0  # nothing named: the campaign's own setup
    run = rig.open(second)
    assert run.metadata["clock"]["virtual"] is False
    assert run.metadata["hardware"]["stage"]["driver"].startswith("pi")
