"""`rig compare`: several estimators side by side on one log's frames, tracked once; with --plot
each one's smoothing knob swept into RMSE against lag."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from estimator.registry import knob as knob_of
from estimator.registry import list_settings
from rig.cli.analyze import _batch, analysis_options, chosen_logs
from rig.cli.common import verdict_code
from rig.cli.outputs import Output, check_outputs
from rig.core.assignments import parse_lineup
from rig.core.files import replacing
from rig.core.jsonable import dumps
from rig.log.text import printable
from rig.offline.analysis import AnalysisError
from rig.offline.batch import Variant
from rig.report.tables import METRIC_COLUMNS, fmt, format_table, matched_lag_table, metric_cells


def add_lineup_points(sweeps: dict[str, tuple[str | None, list]], labels: list[str], lineup_results) -> None:
    """Each estimator's own setting (its default, or what the line-up gave) as a point of its knob's
    sweep, in knob order: a lag budget then finds the setting the table above shows."""
    for label, result in zip(labels, lineup_results):
        knob, points = sweeps.get(label, (None, []))
        value = result.settings.get(knob) if knob else None
        if not isinstance(value, (int, float)) or any(math.isclose(value, v, rel_tol=1e-9) for v, _ in points):
            continue
        points.append((value, result.metrics))
        points.sort(key=lambda point: point[0])


def cmd_compare(args) -> int:
    labelled = parse_lineup(args.estimators)
    labels = [label for label, _, _ in labelled]
    lineup = [(name, settings) for _, name, settings in labelled]
    for name, _ in lineup:
        list_settings(name)
    variants: list[Variant] = list(lineup)
    sweep_of: list[tuple[int, Any]] = []  # (lineup index, knob value) of each extra variant
    if args.plot:
        for n, (name, settings) in enumerate(lineup):
            knob, values = knob_of(name) or (None, (None,))
            for value in values:
                # the trade-off of a causal filter: its lag is what the knob buys (auto would smooth some points)
                variants.append((name, {**settings, knob: value, "smoother": "causal"} if knob else dict(settings)))
                sweep_of.append((n, value))
    logs = chosen_logs(args, [args.log])
    if len(logs) != 1:
        raise AnalysisError(f"rig compare takes one log; {args.log} holds {len(logs)} (compare each, or use "
                            "rig sweep / rig analyze for several)")
    from rig.cli.outputs import PLOT_FORMATS

    check_outputs([Output("--plot", args.plot, PLOT_FORMATS)], [("log", logs[0])], args.overwrite)
    (path, prepared, results), = _batch(logs, analysis_options(args), variants, args, "compare")
    if isinstance(prepared, Exception):
        raise prepared
    model, frames = results[0].model, results[0].frames
    rows = {label: r.metrics for label, r in zip(labels, results)}
    if args.plot:
        if prepared.expected is None:
            raise AnalysisError(f"{args.log}: no expected values in this log, nothing to plot against")
        from rig.report.plots import plot_tradeoff

        sweeps: dict[str, tuple[str | None, list]] = {}
        for (n, value), r in zip(sweep_of, results[len(lineup):]):
            knob = (knob_of(lineup[n][0]) or (None,))[0]
            sweeps.setdefault(labels[n], (knob, []))[1].append((value, r.metrics))
        add_lineup_points(sweeps, labels, results[:len(lineup)])
        with replacing(args.plot, args.overwrite) as tmp:
            plot_tradeoff(tmp, f"{printable(Path(args.log).name)}: RMSE against lag ({model})", sweeps)
        matched = matched_lag_table(sweeps, results[0].params)
    shown = results[:len(lineup)]  # the line-up itself; the --plot sweep's variants are not rows
    if args.json:
        print(dumps({"model": model, "frames": frames, "estimators": rows,
                     "settings": {label: r.settings for label, r in zip(labels, results)},
                     "verdicts": {label: r.verdict.as_dict() if r.verdict else None
                                  for label, r in zip(labels, shown)}}))
        return compare_code(shown)
    table = [["estimator", "param", *METRIC_COLUMNS, "RMSE lag-aligned", "verdict"]]
    for (label, metrics), r in zip(rows.items(), shown):
        verdict = "" if r.verdict is None else "trustworthy" if r.verdict.trustworthy else r.verdict.reasons[0].code
        for param, m in metrics.items():
            table.append([label, param, *metric_cells(m), fmt(m.get("rmse_aligned")), verdict])
        if not metrics:
            table.append([label, "-", "no expected values", *[""] * len(METRIC_COLUMNS), verdict])
    print(f"{printable(path)}: {frames} frames, model {model}")
    print(format_table(table, left=2))
    if args.plot:
        print("\nbest RMSE within a lag budget (knob value), over the --plot sweep:")
        print(matched)
    for note in prepared.notes:
        print(f"note: {printable(note)}")
    for label, r in zip(labels, shown):
        if r.verdict is not None and not r.verdict.trustworthy:
            print(f"{label}: verdict: {r.verdict.line()}")
    if args.plot and not args.quiet:
        print(f"plot: {args.plot}")
    return compare_code(shown)


def compare_code(shown: list) -> int:
    """A comparison's exit status: the frames are shared, so it is untrusted (3) when no estimator's
    result is trustworthy; a row whose own estimate is doubtful (fdls's noise) says so in its verdict
    column and line, and the others stand."""
    verdicts = [r.verdict for r in shown if r.verdict is not None]
    if any(v.trustworthy for v in verdicts):
        return verdict_code([])
    return verdict_code(verdicts)



