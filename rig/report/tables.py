"""Human and machine summaries of expected vs estimated: the table `rig run` prints, CSV and JSON."""
from __future__ import annotations

import csv
from rig.core.jsonable import dumps
import math
from pathlib import Path
from typing import IO, Any

import numpy as np

from rig.core.metrics import best_within_lag, effective_lag

UNITS = {"omega": "rad/s", "b": "px/s", "a": "1/s"}


def unit_of(param: str) -> str:
    return UNITS.get(param.rstrip("0123456789"), "")


def fmt(value: float | None, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}"


def metrics_table(metrics: dict[str, dict], *, um_per_px: float | None = None) -> str:
    """Fixed-width table, one row per parameter."""
    header = ["param", "unit", *METRIC_COLUMNS, "RMSE lag-aligned", "converged s", "samples"]
    rows = [header]
    for p, m in metrics.items():
        rows.append([p, unit_of(p), *metric_cells(m), fmt(m["rmse_aligned"]), fmt(m["converged_s"], 3), str(m["samples"])])
    lines = format_table(rows, left=2).splitlines()
    lines.append("RMSE and bias over the samples counted (transients after segment changes left out); RMSE % of "
                 "the peak expected value; +-: the estimate's own scatter frame to frame (its uncertainty, "
                 "from the estimate alone); lag: delay of the estimate (RMSE lag-aligned: after taking it out); converged: from motion onset until "
                 "within 5 % for 1 s")
    if um_per_px:
        extra = [f"{p}: RMSE {m['rmse'] * um_per_px:.3g} um/s, bias {m['bias'] * um_per_px:.3g} um/s"
                 for p, m in metrics.items() if p.startswith("b") and math.isfinite(m["rmse"])]
        if extra:
            lines.append("in stage units: " + "; ".join(extra))
    return "\n".join(lines)


def estimates_line(params: tuple[str, ...], t: np.ndarray, values: np.ndarray) -> str:
    """A log without expectations: each parameter's median estimate and its scatter (b1 ... +- ...)."""
    from rig.core.metrics import scatter

    values = np.asarray(values, dtype=float).reshape(len(t), len(params))
    cells = []
    for j, p in enumerate(params):
        col = values[:, j]
        mid = float(np.nanmedian(col)) if np.isfinite(col).any() else math.nan
        cells.append(f"{p} {fmt(mid)} +- {fmt(scatter(t, col), 2)} {unit_of(p)}".rstrip())
    return "estimates (median over the frames, +- the scatter frame to frame): " + "; ".join(cells)


def format_table(rows: list[list[str]], left: int = 1) -> str:
    """Fixed-width text table: rows[0] is the header, underlined; the first `left` columns are
    left-aligned (names), the rest right-aligned (numbers)."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) if i < left else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))).rstrip()
             for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


METRIC_COLUMNS = ("RMSE", "+-", "RMSE %", "bias", "lag ms")


def metric_cells(m: dict) -> list[str]:
    """The METRIC_COLUMNS of one parameter's metrics, formatted."""
    lag = None if m.get("lag_s") is None else 1e3 * m["lag_s"]
    return [fmt(m.get("rmse")), fmt(m.get("uncertainty"), 2), fmt(m.get("rmse_pct"), 3), fmt(m.get("bias")), fmt(lag, 3)]


def write_csv(path: Path | str | IO, columns: dict[str, Any]) -> None:
    """rig.log.tables.frame_columns() as CSV, one row per frame; a missing number is an empty cell (the expected
    and error cells of a log without expectations)."""
    own = isinstance(path, (str, Path))
    f = open(path, "w", newline="") if own else path

    def cell(v) -> str:
        if isinstance(v, str):
            return v
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        return repr(float(v)) if math.isfinite(v) else ""

    try:
        w = csv.writer(f)
        w.writerow(list(columns))
        for row in zip(*columns.values()):
            w.writerow([cell(v) for v in row])
    finally:
        if own:
            f.close()


def summary_json(model: str, estimator: str, params: tuple[str, ...], frames: int, metrics: dict, **extra) -> str:
    """JSON contract: {"model", "estimator", "params", "frames", "metrics": {PARAM: {...}}} + extras."""
    return dumps({"model": model, "estimator": estimator, "params": list(params), "frames": frames,
                              "metrics": metrics, **extra})


def matched_lag_table(sweeps: dict[str, tuple[str | None, list]], params: tuple[str, ...]) -> str:
    """Each estimator at the lags the others reach: the lowest RMSE of each parameter among its
    knob values that lag no more than the budget (the lags of the first estimator's sweep)."""
    first = next(iter(sweeps.values()))[1]
    table = [["param", "lag <= ms", *sweeps]]
    for param in params:
        budgets = sorted({round(effective_lag(m, param), 4) for _, m in first if param in m} - {0.0})
        for budget in budgets:
            row = [param, fmt(1e3 * budget, 3)]
            for knob, sweep in sweeps.values():
                best = best_within_lag(sweep, param, budget)
                row.append("-" if best is None else fmt(best[1]["rmse"]) + (f" ({knob}={best[0]:g})" if knob else ""))
            table.append(row)
    return format_table(table, left=2)
