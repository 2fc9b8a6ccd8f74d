"""Several logs' results as one summary: the text table, --json, --csv and the exit code, for
`rig analyze` of several logs and `rig sweep`."""
from __future__ import annotations

import sys
from pathlib import Path

from rig.cli.common import EXIT_OK, error_code, verdict_code
from rig.cli.outputs import STDOUT
from rig.core.files import relative_names, replacing
from rig.core.jsonable import dumps
from rig.log.text import printable
from rig.offline.analysis import PreparedLog, Result
from rig.report.tables import METRIC_COLUMNS, format_table, metric_cells, unit_of


def _failure_code(rows) -> int:
    """0 if every log was analysed; else the code of the worst failure (2 bad input, 1 other)."""
    codes = [error_code(p) for _, p, _ in rows if isinstance(p, Exception)]
    return max(codes, default=0)


def _summary_rows(rows, keys: list[str], full: bool = False) -> list[list[str]]:
    """One line per (log, run, parameter) for the text and CSV tables; the verdict column holds
    'trustworthy' or the reasons' codes (full: their whole text, for the CSV)."""
    unit = ["unit"] if full else []  # the CSV: the row's unit in a column, the metrics' names plain
    metrics = list(CSV_METRIC_COLUMNS if full else METRIC_COLUMNS)
    table = [["log", "estimator", "model", *keys, "frames", "param", *unit, *metrics, "verdict"]]
    names = relative_names([path for path, _, _ in rows])
    for path, prepared, results in rows:
        if isinstance(prepared, Exception):
            table.append([names[path], "-", "-", *["-"] * len(keys), "-", "-", *["-"] * len(unit), "failed",
                          *[""] * (len(metrics) - 1), "-"])
            continue
        for r in results:
            head = [names[path], r.estimator, r.model, *(str(r.overrides.get(k, "")) for k in keys), str(r.frames)]
            judged = verdict_cell(r, full)
            if not r.metrics:
                table.append([*head, "-", *["-"] * len(unit), "no expected values", *[""] * (len(metrics) - 1),
                              judged])
            for param, m in r.metrics.items():
                table.append([*head, param, *([unit_of(param)] if full else []), *metric_cells(m), judged])
    return table


CSV_METRIC_COLUMNS = ("rmse", "rmse_uncertainty", "rmse_pct", "bias", "lag_ms")  # METRIC_COLUMNS as CSV names, RMSE and bias in `unit`


def verdict_cell(r: Result, full: bool = False) -> str:
    v = r.verdict
    if v is None or v.trustworthy:
        return "trustworthy"
    return v.line() if full else ",".join(reason.code for reason in v.reasons)


def verdict_json(r: Result, prepared: PreparedLog) -> dict:
    """The verdict and the logged run's outcome, for --json."""
    return {"verdict": r.verdict.as_dict() if r.verdict is not None else None,
            "outcome": prepared.outcome.as_dict() if prepared.outcome is not None else None}


def _exit_code(rows) -> int:
    """A failed log's code first (2 bad input, 1 other), then 3 for a result not to be trusted."""
    failed = _failure_code(rows)
    if failed:
        return failed
    untrusted = [r for _, p, results in rows if not isinstance(p, Exception) for r in results
                 if r.verdict is not None and not r.verdict.trustworthy]
    if not untrusted:
        return EXIT_OK
    names = relative_names([path for path, _, _ in rows])
    return verdict_code([untrusted[0].verdict], _Prefixed(names.get(Path(untrusted[0].path), untrusted[0].path)))


class _Prefixed:
    """stderr with the log's name before the line, so a batch says which log was not trusted."""

    def __init__(self, name: str) -> None:
        self.name = name

    def write(self, text: str) -> None:
        sys.stderr.write(text.replace("rig: not trustworthy: ", f"rig: {self.name}: not trustworthy: ", 1))

    def flush(self) -> None:
        sys.stderr.flush()


def _result_json(r: Result, prepared: PreparedLog) -> dict:
    return {"path": r.path, "estimator": r.estimator, "model": r.model, "params": list(r.params),
            "frames": r.frames, "overrides": r.overrides, "settings": r.settings, "metrics": r.metrics,
            "notes": prepared.notes, **verdict_json(r, prepared)}


def print_summary(rows, keys: list[str], args) -> int:
    to_stdout = getattr(args, "csv", None) == STDOUT
    human = sys.stderr if to_stdout else sys.stdout  # keep stdout pure CSV when piping
    if args.json:
        out = []
        for path, prepared, results in rows:
            if isinstance(prepared, Exception):
                out.append({"path": str(path), "error": str(prepared)})
            out.extend(_result_json(r, prepared) for r in results)
        print(dumps({"runs": out}))
    else:
        table = _summary_rows(rows, keys)
        names = relative_names([path for path, _, _ in rows])
        print(format_table([[printable(c) for c in row] for row in table], left=3 + len(keys)), file=human)
        for path, prepared, _ in rows:
            if isinstance(prepared, Exception):
                print(f"{printable(path)}: failed: {printable(prepared)}", file=human)
            for note in prepared.notes if isinstance(prepared, PreparedLog) else []:
                print(f"{printable(names[path])}: {printable(note)}", file=human)
        for path, prepared, results in rows:
            for r in results if isinstance(prepared, PreparedLog) else []:
                if r.verdict is not None and not r.verdict.trustworthy:
                    label = " ".join(f"{k}={v}" for k, v in r.overrides.items())
                    print(f"{printable(names[path])}{' ' + label if label else ''}: verdict: {r.verdict.line()}",
                          file=human)
    if getattr(args, "csv", None):
        import csv

        if to_stdout:
            csv.writer(sys.stdout).writerows(_summary_rows(rows, keys, full=True))
        else:
            with replacing(args.csv, args.overwrite) as tmp, open(tmp, "w", newline="") as f:
                csv.writer(f).writerows(_summary_rows(rows, keys, full=True))
            if not args.quiet:
                print(f"csv: {args.csv}", file=sys.stderr)
    return _exit_code(rows)
