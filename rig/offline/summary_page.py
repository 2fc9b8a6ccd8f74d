"""The HTML page and the PNG of a folder's summary: the groups' table, error against each varied
parameter, and every run linked to its own report page."""
from __future__ import annotations

import io
from pathlib import Path

from rig.offline.folder_summary import Summary, by_value, table_rows
from rig.offline.report_html import CSS, esc, img, table, td


def report_of(log_path: str) -> str:
    """A run's report page beside its log (what `rig report LOG` writes by default)."""
    return str(Path(log_path).with_suffix(".html").as_posix())


def plot_png(summary: Summary, title: str) -> bytes | None:
    """RMSE against each varied parameter as PNG bytes; None with nothing varied or scored."""
    from rig.report.plots import plot_error_against

    if not summary.varied or not summary.params:
        return None
    axes_data = {name: [(value, {p: [r.rmse[p] for r in runs if p in r.rmse] for p in summary.params})
                        for value, runs in by_value(summary, name)] for name in summary.varied}
    buf = io.BytesIO()
    plot_error_against(buf, title, summary.params, axes_data)
    return buf.getvalue()


def render(summary: Summary, folder: str, png: bytes | None, linked: set[str]) -> str:
    """The one page; runs whose path is in `linked` link to their report beside the log."""
    rows = table_rows(summary)
    numeric = len(summary.varied)
    groups = table(rows[0], [[td(c, "num" if numeric <= i < len(r) - 1 else "") for i, c in enumerate(r)]
                              for r in rows[1:]])
    run_rows = []
    for g in summary.groups:
        for r in g.runs:
            name = (f'<a href="{esc(report_of(r.path))}">{esc(r.path)}</a>' if r.path in linked else esc(r.path))
            run_rows.append([f"<td>{name}</td>",
                             td(r.started.strftime("%Y-%m-%d %H:%M:%S") if r.started else "-"),
                             td(" ".join(f"{k}={v}" for k, v in g.values.items()) or "-"),
                             td(str(r.campaign.get("repeat", "-")), "num"),
                             td(" ".join(f"{p} {v:.4g}" for p, v in r.rmse.items()) or "-", "num"),
                             td(r.outcome or "-"), td(r.verdict or "-"), td(r.status)])
    runs = table(["log", "date", "values", "repeat", "RMSE", "outcome", "verdict", "status"], run_rows)
    varied = ", ".join(summary.varied) or "nothing (one group)"
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>runs of {esc(folder)}</title>", f"<style>{CSS}</style>", "</head><body>",
             f"<h1>Runs of {esc(folder)}</h1>",
             f'<p class="head">{sum(len(g.runs) for g in summary.groups)} runs in {len(summary.groups)} '
             f"groups; varied: {esc(varied)}; RMSE as mean +- spread (sample standard deviation) over "
             "the runs of a group</p>", "<h2>By varied parameter</h2>", groups]
    if png is not None:
        parts += ["<h2>Error against the varied parameters</h2>", img(png, "RMSE against each varied parameter"),
                  '<p class="caption">every run a grey dot; the mean over the runs at a value with the spread '
                  "as error bars (other varied parameters pooled)</p>"]
    parts += ["<h2>Runs</h2>", runs]
    if summary.unreadable:
        parts += ['<p class="missing">unreadable: ' + esc(", ".join(r.path for r in summary.unreadable)) + "</p>"]
    parts += ["</body></html>"]
    return "\n".join(parts) + "\n"
