"""rig export: CSV and Parquet read back with pandas to what rig.open(...).to_pandas() gives;
rig analyze --csv: expected, error and flags beside the estimates."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

import rig
from rig.cli.main import main
from rig.log.tables import FAMILIES


def _same(read: pd.DataFrame, want: pd.DataFrame) -> None:
    assert list(read.columns) == list(want.columns)
    assert len(read) == len(want)
    for column in want.columns:
        a, b = read[column].to_numpy(), want[column].to_numpy()
        if b.dtype.kind in "fiu":
            assert a.dtype.kind in "fiu", column
            assert np.array_equal(a, b, equal_nan=True), column  # exact, not approximately
        else:
            assert [("" if x is None or x != x else str(x)) for x in a] == [str(x) for x in b], column


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_export_reads_back_to_the_same_values(speed_run, tmp_path, fmt):
    path, _ = speed_run
    out = tmp_path / fmt
    assert main(["export", str(path), "--format", fmt, "-o", str(out), "--quiet"]) == 0
    run = rig.open(path)
    for family in FAMILIES:
        file = out / f"{family}.{fmt}"
        read = pd.read_csv(file) if fmt == "csv" else pd.read_parquet(file)
        _same(read, run.to_pandas(family))
    info = json.loads((out / "run.json").read_text())
    assert info["time_base"]["t_s"] == "seconds from the profile start"
    assert info["time_base"]["t_s_zero_wall_time_ns"] == run.time_base.start_ns
    assert info["metadata"]["user"] == {"sample": "tip-3", "operator": "ada"}


def test_export_of_several_logs_writes_a_folder_each(speed_run, tmp_path):
    path, _ = speed_run
    copy = tmp_path / "other.mcap"
    copy.write_bytes(path.read_bytes())
    assert main(["export", str(path), str(copy), "-o", str(tmp_path / "out"), "--quiet"]) == 0
    assert (tmp_path / "out" / "speed" / "estimates.csv").exists()
    assert (tmp_path / "out" / "other" / "commands.csv").exists()


def test_run_export_method_and_a_bad_format(speed_run, tmp_path):
    run = rig.open(speed_run[0])
    written = run.export(tmp_path / "e")
    assert {p.name for p in written} == {f"{f}.csv" for f in FAMILIES} | {"run.json"}
    with pytest.raises(ValueError, match="expected one of csv, parquet"):
        run.export(tmp_path / "x", "xlsx")


def test_analyze_csv_has_expected_error_and_flags(speed_run, tmp_path):
    path, _ = speed_run
    out = tmp_path / "a.csv"
    assert main(["analyze", str(path), "--csv", str(out), "--quiet", "--jobs", "1"]) == 0
    df = pd.read_csv(out)
    assert list(df.columns) == ["t_s", "seq", "b1_px_s", "b2_px_s", "b1_expected_px_s", "b2_expected_px_s",
                                "b1_error_px_s", "b2_error_px_s", "flags"]
    run = rig.open(path).to_pandas()
    assert np.array_equal(df["t_s"], run["t_s"]) and np.array_equal(df["seq"], run["seq"])
    assert np.array_equal(df["b1_expected_px_s"], run["b1_expected_px_s"])
    assert np.array_equal(df["b1_error_px_s"], run["b1_error_px_s"])
    assert df["flags"].fillna("").tolist() == run["flags"].tolist()
