"""docs/examples/*.py run as written (a notebook's cells top to bottom), each under 30 lines of code."""
from __future__ import annotations

import runpy

import pandas as pd
import pytest

from tests.helpers.api_logs import ROOT

EXAMPLES = sorted((ROOT / "docs" / "examples").glob("*.py"))


def code_lines(path) -> int:
    """Lines that are code: not blank, not comments or cell markers."""
    return sum(1 for line in path.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#"))


@pytest.mark.parametrize("example", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs_and_makes_its_table_and_plot(example, tmp_path, monkeypatch):
    monkeypatch.setenv("LOG_DIR", str(tmp_path))
    namespace = runpy.run_path(str(example), run_name="__main__")
    assert code_lines(example) < 30
    errors = namespace["errors"]
    assert isinstance(errors, pd.DataFrame) and len(errors) > 100
    assert list(errors.columns) == ["t_s", "b1_error_px_s", "b2_error_px_s"]
    assert errors["b1_error_px_s"].abs().median() < 0.5
    assert (tmp_path / "example_error.png").stat().st_size > 10_000
