"""`rig export` attacked through its output folder: existing files, symlinks to the input or
outside, two logs of one name; every refusal exit 2 with the input and the parent folder intact."""
from __future__ import annotations

import hashlib

import pytest

from rig.cli.main import main
from rig.log.tables import FAMILIES
from tests.helpers.tree_state import tree


def export(*args: str) -> list[str]:
    return ["export", *args, "--quiet"]


@pytest.fixture
def log(speed_run, tmp_path):
    """A copy of the API run in tmp_path/in/ (so an attack cannot harm the session's log)."""
    (tmp_path / "in").mkdir()
    path = tmp_path / "in" / "speed.mcap"
    path.write_bytes(speed_run[0].read_bytes())
    return path


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_an_existing_file_needs_overwrite(log, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "estimates.csv").write_text("mine\n")
    before = tree(tmp_path)
    assert main(export(str(log), "-o", str(out))) == 2
    err = capsys.readouterr().err
    assert "exists; give --overwrite" in err and "Traceback" not in err
    assert tree(tmp_path) == before  # nothing else written either: every file checked first
    assert main(export(str(log), "-o", str(out), "--overwrite")) == 0
    assert (out / "estimates.csv").read_text() != "mine\n"


@pytest.mark.parametrize("name", ["run.json", "events.csv"])
def test_never_through_a_symlink_to_the_input_or_outside(log, tmp_path, capsys, name):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me\n")
    (out / name).symlink_to(log if name == "run.json" else victim)
    before, log_hash = tree(tmp_path), digest(log)
    for extra in ([], ["--overwrite"]):
        assert main(export(str(log), "-o", str(out), *extra)) == 2
        err = capsys.readouterr().err
        assert ("the log itself" in err or "symbolic link" in err) and "Traceback" not in err
        assert tree(tmp_path) == before and digest(log) == log_hash
    assert victim.read_text() == "keep me\n"


def test_a_per_log_folder_that_is_a_link_is_refused(log, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "speed").symlink_to(elsewhere)
    before = tree(tmp_path)
    assert main(export(str(log), "-o", str(out), "--per-log", "--overwrite")) == 2
    assert "symbolic link" in capsys.readouterr().err
    assert tree(tmp_path) == before


def test_an_output_folder_that_is_the_inputs_folder_never_replaces_the_log(tmp_path, log, capsys):
    (log.parent / "run.json").symlink_to(log)  # as a hard link would be caught by inode
    hard = log.parent / "estimates.csv"
    hard.hardlink_to(log)
    before = digest(log)
    assert main(export(str(log), "-o", str(log.parent), "--overwrite")) == 2
    assert "the log itself" in capsys.readouterr().err and digest(log) == before


def test_logs_of_one_name_in_different_folders_never_collide(log, tmp_path):
    a, b = tmp_path / "a" / "x", tmp_path / "b" / "x"
    for folder in (a, b):
        folder.mkdir(parents=True)
        (folder / "r.mcap").write_bytes(log.read_bytes())
    tricky = tmp_path / "a_x"  # a_x/r.mcap would name the same folder as a/x/r.mcap
    tricky.mkdir()
    (tricky / "r.mcap").write_bytes(log.read_bytes())
    out = tmp_path / "out"
    assert main(export(str(a / "r.mcap"), str(b / "r.mcap"), str(tricky / "r.mcap"), "-o", str(out))) == 0
    folders = sorted(p.name for p in out.iterdir())
    assert len(folders) == 3, folders
    for folder in out.iterdir():
        assert {p.name for p in folder.iterdir()} == {f"{f}.csv" for f in FAMILIES} | {"run.json"}
