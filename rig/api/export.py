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
from rig.core.files import OutputError, replacing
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


def export_files(directory: str | Path, format: str = "csv") -> list[Path]:
    """The files an export into `directory` writes, so a caller can check them before any is."""
    return [Path(directory) / f"{family}.{format}" for family in FAMILIES] + [Path(directory) / "run.json"]


def export_run(run: Run, directory: str | Path, format: str = "csv", overwrite: bool = False) -> list[Path]:
    """Write run's tables to directory/<family>.<format> and directory/run.json.

    Parameters: run (a rig.api.run.Run), directory (created if missing), format ("csv" or
    "parquet"), overwrite (replace files that exist). Each file is written to a temp name and
    renamed (rig.core.files.replacing): never through a symlink, an existing file only with
    overwrite. Returns the files written. Raises ExportError for an unknown format or a missing
    pyarrow, OutputError for a file that must not be replaced."""
    if format not in FORMATS:
        raise ExportError(f"--format {format!r}: expected one of {', '.join(FORMATS)}")
    if format == "parquet":
        _require_parquet()
    folder = Path(directory)
    if folder.is_symlink():
        raise OutputError(f"{folder}: a symbolic link; an export folder is never written through one")
    folder.mkdir(parents=True, exist_ok=True)
    *tables, info_path = export_files(folder, format)
    for family, path in zip(FAMILIES, tables):
        frame = run.to_pandas(family)
        with replacing(path, overwrite) as tmp:
            if format == "csv":
                frame.to_csv(tmp, index=False)
            else:
                frame.to_parquet(tmp, index=False)
    info = {"log": str(run.path), "time_base": time_base_note(run), "tables": list(FAMILIES),
            "metadata": run.metadata, "notes": run.notes}
    with replacing(info_path, overwrite) as tmp:
        tmp.write_text(dumps(info, indent=2) + "\n")
    return [*tables, info_path]
