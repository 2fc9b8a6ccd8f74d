"""Tables of runs to files: one file per topic family, CSV or Parquet, and a run.json beside them.

Column names carry units and the time base is in the columns (`t_s`: s from the profile start;
`wall_time_ns`: Unix ns), stated again in run.json with the run's metadata. CSV floats are
written shortest-exact, so pandas reads them back to the same values (pandas 3's default parser
does; pandas 2 needs float_precision="round_trip"); empty text cells (no flags) read back as NaN.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

from ground.errors import BadInput
from rig.core.jsonable import dumps
from rig.log.tables import FAMILIES


class Run(Protocol):
    """What an export reads of a run (rig.api.run.Run has it); named here so the two modules do
    not import each other."""

    path: Path
    metadata: dict
    notes: list
    time_base: Any
    wall_start: Any

    def to_pandas(self, family: str = ...) -> Any: ...

FORMATS = ("csv", "parquet")


class ExportError(BadInput):
    """An export that cannot be made as asked (format, missing library); names why."""


def _require_parquet() -> None:
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ExportError("Parquet needs pyarrow: pip install 'rig[parquet]'") from None


def time_base_note(run: Run) -> dict:
    """What run.json says about the time base."""
    base = run.time_base
    return {"t_s": f"seconds from the {base.source}", "wall_time_ns": "Unix time of the message, ns",
            "t_s_zero_wall_time_ns": base.start_ns, "t_s_zero_utc": run.wall_start.isoformat(),
            "t_s_zero_run_clock_s": base.origin}


def export_run(run: Run, directory: str | Path, format: str = "csv") -> list[Path]:
    """Write run's tables to directory/<family>.<format> and directory/run.json.

    Parameters: run (a rig.api.run.Run), directory (created if missing), format ("csv" or
    "parquet"). Returns the files written. Raises ExportError for an unknown format or a missing
    pyarrow."""
    if format not in FORMATS:
        raise ExportError(f"--format {format!r}: expected one of {', '.join(FORMATS)}")
    if format == "parquet":
        _require_parquet()
    folder = Path(directory)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for family in FAMILIES:
        frame = run.to_pandas(family)
        path = folder / f"{family}.{format}"
        if format == "csv":
            frame.to_csv(path, index=False)
        else:
            frame.to_parquet(path, index=False)
        written.append(path)
    info = {"log": str(run.path), "time_base": time_base_note(run), "tables": list(FAMILIES),
            "metadata": run.metadata, "notes": run.notes}
    (folder / "run.json").write_text(dumps(info, indent=2) + "\n")
    written.append(folder / "run.json")
    return written
