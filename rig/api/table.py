"""One table of a run: named numpy columns on the run's time base, convertible to pandas."""
from __future__ import annotations

from typing import TYPE_CHECKING, Iterator

import numpy as np

if TYPE_CHECKING:
    import pandas


class Table:
    """Columns of equal length (numpy arrays), in order; `t_s` and `wall_time_ns` come first.

    Parameters: name (the family, e.g. "estimates"), columns (name -> array).
    """

    def __init__(self, name: str, columns: dict[str, np.ndarray]) -> None:
        self.name = name
        self._columns = dict(columns)

    @property
    def columns(self) -> list[str]:
        """Column names, units in them (`b1_px_s`, `x_m`)."""
        return list(self._columns)

    def __getitem__(self, column: str) -> np.ndarray:
        """One column as a numpy array; a KeyError names the columns there are."""
        try:
            return self._columns[column]
        except KeyError:
            raise KeyError(f"{self.name} has no column {column!r} (columns: {', '.join(self._columns)})") from None

    def __contains__(self, column: object) -> bool:
        return column in self._columns

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns)

    def __len__(self) -> int:
        """Number of rows."""
        return len(next(iter(self._columns.values()))) if self._columns else 0

    def __repr__(self) -> str:
        return f"<Table {self.name}: {len(self)} rows, columns {', '.join(self._columns)}>"

    def select(self, name: str, columns: list[str]) -> "Table":
        """A table of some of these columns (same arrays, not copies)."""
        return Table(name, {c: self[c] for c in columns})

    def to_numpy(self, *columns: str) -> np.ndarray:
        """The named numeric columns (default: all but t_s/wall_time_ns/seq and text) as an (N, k) float array."""
        names = columns or tuple(c for c, v in self._columns.items()
                                 if c not in ("t_s", "wall_time_ns", "seq") and v.dtype.kind == "f")
        return np.column_stack([np.asarray(self[c], dtype=float) for c in names]) if names else np.empty((len(self), 0))

    def to_pandas(self) -> "pandas.DataFrame":
        """The table as a pandas DataFrame (one column per column, a default index)."""
        import pandas as pd

        return pd.DataFrame({c: np.asarray(v) for c, v in self._columns.items()})
