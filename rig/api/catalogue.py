"""`rig.runs(folder)`: the catalogue of a folder of runs as a DataFrame (rig.offline.catalogue)."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from rig.offline.catalogue import Catalogue, Entry, select

if TYPE_CHECKING:
    import pandas


def entry_row(entry: Entry, folder: Path) -> dict:
    """One catalogue entry as a flat row: fields, then params., user. and rmse. columns."""
    row = {"path": str(folder / entry.path), "date": entry.started, "status": entry.status,
           "protocol": entry.protocol, "estimator": entry.estimator, "model": entry.model,
           "frames": entry.frames, "duration_s": entry.duration_s, "outcome": entry.outcome,
           "verdict": entry.verdict, "note": entry.note}
    row.update({f"params.{k}": v for k, v in entry.params.items()})
    row.update({f"user.{k}": v for k, v in entry.user.items()})
    row.update({f"rmse.{k}": v for k, v in entry.rmse.items()})
    return row


def runs(folder: str | Path, where: list[str] | dict | None = None, since: str | None = None,
         until: str | None = None, sort: str | None = None) -> "pandas.DataFrame":
    """The runs under `folder`, as `rig runs` lists them, one row each.

    Parameters: folder; where (KEY=VALUE strings or a dict, all must match: a field, a parameter,
    a user key); since/until (ISO dates or times, local); sort (a key, '-' for descending).
    Returns a DataFrame with path, date, status, protocol, ..., params.*, user.*, rmse.* columns.
    The folder's index is brought up to date first (only new or changed logs are read)."""
    import pandas as pd

    if isinstance(where, dict):
        where = [f"{k}={v}" for k, v in where.items()]
    folder = Path(folder)
    with Catalogue(folder) as catalogue:
        catalogue.refresh()
        chosen = select(catalogue.entries(), where, since, until, sort)
    return pd.DataFrame([entry_row(e, folder) for e in chosen])
