"""The runs of a folder grouped by the parameters varied: what a campaign was for, at a glance.

A group is the runs that share the varied parameters' values (the repeats of one grid point);
its RMSE and lag per estimated parameter are the mean over its runs with the spread (sample
standard deviation, none for a single run), and its verdicts are counted. The varied parameters
are the ones the runs' campaign named; a folder of runs from no campaign varies the parameters
whose values differ between its runs. Unreadable logs are counted, never grouped.
"""
from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

from rig.offline.catalogue import Entry


@dataclass
class Group:
    """The runs at one point of the grid."""

    values: dict[str, Any]  # varied parameter -> its value at this point
    runs: list[Entry] = field(default_factory=list)

    def rmse(self, param: str) -> tuple[float | None, float | None]:
        """Mean and spread of the runs' RMSE of `param` (spread None for fewer than two runs)."""
        return _mean_spread([r.rmse.get(param) for r in self.runs])

    def lag(self, param: str) -> tuple[float | None, float | None]:
        """Mean and spread of the runs' lag of `param` in s."""
        return _mean_spread([r.lag_s.get(param) for r in self.runs])

    @property
    def verdicts(self) -> Counter:
        """How many runs got each verdict ("-" for a run without one)."""
        return Counter(r.verdict or "-" for r in self.runs)


@dataclass
class Summary:
    """A folder's runs grouped: the varied parameters, the estimated parameters, the groups."""

    varied: list[str]
    params: list[str]
    groups: list[Group]
    unreadable: list[Entry]

    def as_dict(self) -> dict:
        """The summary as plain data for --json (runs named by their path in the folder)."""
        def stat(pair):
            return {"mean": pair[0], "spread": pair[1]}

        return {"varied": self.varied, "params": self.params,
                "groups": [{"values": g.values, "runs": [r.path for r in g.runs],
                            "rmse": {p: stat(g.rmse(p)) for p in self.params},
                            "lag_s": {p: stat(g.lag(p)) for p in self.params},
                            "verdicts": dict(g.verdicts)} for g in self.groups],
                "unreadable": [r.path for r in self.unreadable]}


def _mean_spread(values: Iterable[float | None]) -> tuple[float | None, float | None]:
    data = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not data:
        return None, None
    return float(np.mean(data)), (float(np.std(data, ddof=1)) if len(data) > 1 else None)


def _sort_key(value: Any) -> tuple:
    """Numbers in numeric order, before text."""
    try:
        return (0, float(value), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(value))


def varied_of(entries: list[Entry]) -> list[str]:
    """The campaign's varied parameters (in its order), else the parameters whose values differ."""
    named: list[str] = []
    for e in entries:
        named += [k for k in e.varied if k not in named]
    if named:
        return named
    keys = sorted({k for e in entries for k in e.params})
    return [k for k in keys if len({repr(e.params.get(k)) for e in entries}) > 1]


def summarize(entries: Iterable[Entry]) -> Summary:
    """Group the catalogue's entries by the varied parameters' values (groups in value order)."""
    entries = list(entries)
    readable = [e for e in entries if e.status != "unreadable"]
    varied = varied_of(readable)
    params: list[str] = []
    for e in readable:
        params += [p for p in e.rmse if p not in params]
    groups: dict[tuple, Group] = {}
    for e in readable:
        values = {k: e.params.get(k) for k in varied}
        key = tuple(repr(v) for v in values.values())
        groups.setdefault(key, Group(values)).runs.append(e)
    ordered = sorted(groups.values(), key=lambda g: [_sort_key(v) for v in g.values.values()])
    return Summary(varied, params, ordered, [e for e in entries if e.status == "unreadable"])


def by_value(summary: Summary, name: str) -> list[tuple[Any, list[Entry]]]:
    """The runs at each value of one varied parameter (the others pooled), in value order: the
    points of an error-against-parameter plot."""
    pooled: dict[str, tuple[Any, list[Entry]]] = {}
    for g in summary.groups:
        value = g.values[name]
        pooled.setdefault(repr(value), (value, []))[1].extend(g.runs)
    return sorted(pooled.values(), key=lambda item: _sort_key(item[0]))


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _verdicts(group: Group) -> str:
    return " ".join(f"{n} {word}" for word, n in sorted(group.verdicts.items()))


def table_rows(summary: Summary) -> list[list[str]]:
    """The summary as text cells, header first: one row per group, RMSE as mean +- spread in the
    parameter's unit, lag in ms. The text table, the HTML page and the campaign's end all show it."""
    from rig.report.tables import fmt, unit_of

    header = [*summary.varied, "runs"]
    for p in summary.params:
        header += [f"{p} RMSE ({unit_of(p)})" if unit_of(p) else f"{p} RMSE", f"{p} lag (ms)"]
    rows = [header + ["verdicts"]]
    for g in summary.groups:
        row = [_cell(v) for v in g.values.values()] + [str(len(g.runs))]
        for p in summary.params:
            mean, spread = g.rmse(p)
            lag, _ = g.lag(p)
            row += [fmt(mean) + ("" if spread is None else f" +- {fmt(spread, 2)}"),
                    "-" if lag is None else f"{1e3 * lag:.1f}"]
        rows.append(row + [_verdicts(g)])
    return rows


def csv_text(summary: Summary) -> str:
    """One CSV row per group, numbers in full, units in the column names (`b1_rmse_px_s_mean`)."""
    import csv
    import io

    from rig.log.tables import param_column

    header = [*summary.varied, "runs"]
    for p in summary.params:
        unit = param_column(p)[len(p):]
        header += [f"{p}_rmse{unit}_mean", f"{p}_rmse{unit}_spread", f"{p}_lag_s_mean", f"{p}_lag_s_spread"]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header + ["verdicts", "logs"])
    for g in summary.groups:
        row: list = [*g.values.values(), len(g.runs)]
        for p in summary.params:
            row += ["" if v is None else repr(v) for v in (*g.rmse(p), *g.lag(p))]
        writer.writerow(row + [_verdicts(g), " ".join(r.path for r in g.runs)])
    return buf.getvalue()
