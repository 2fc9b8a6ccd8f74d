"""A folder's runs grouped by the varied parameters, on the terminal and in files: `rig runs DIR
--summary`, `rig report DIR` and the end of a campaign all print and write it this one way."""
from __future__ import annotations

import sys
from pathlib import Path

from rig.cli.common import EXIT_OK
from rig.cli.outputs import Output, check_outputs
from rig.core.files import replacing
from rig.offline.folder_summary import Summary, csv_text, summarize, table_rows


def folder_summary(folder: Path, where=None, since=None, until=None) -> Summary:
    """The folder's catalogue brought up to date, filtered, grouped."""
    from rig.offline.catalogue import Catalogue, select

    with Catalogue(folder) as catalogue:
        catalogue.refresh()
        return summarize(select(catalogue.entries(), where, since, until))


def summary_text(summary: Summary) -> str:
    """The groups as a text table (and the unreadable logs named)."""
    from rig.report.tables import format_table

    text = format_table(table_rows(summary), left=len(summary.varied))
    if summary.unreadable:
        text += "\nunreadable: " + ", ".join(r.path for r in summary.unreadable)
    return text


def write_files(summary: Summary, title: str, csv: Path | None, png: Path | None, overwrite: bool) -> None:
    """The CSV and the PNG of the summary, where asked (checked first: nothing half written)."""
    from rig.offline.summary_page import plot_png

    check_outputs([o for o in (Output("--csv", csv, (".csv",)) if csv else None,
                               Output("--plot", png, (".png",)) if png else None) if o], [], overwrite)
    if csv is not None:
        with replacing(csv, overwrite) as tmp:
            tmp.write_text(csv_text(summary), encoding="utf-8")
    image = plot_png(summary, title) if png is not None else None
    if png is not None and image is not None:
        with replacing(png, overwrite) as tmp:
            tmp.write_bytes(image)


def cmd_runs_summary(args) -> int:
    """`rig runs DIR --summary`: the grouped table, or --json; --csv and --plot files."""
    from rig.core.jsonable import dumps

    folder = Path(args.folder)
    summary = folder_summary(folder, args.where, args.since, args.until)
    write_files(summary, f"runs of {folder}", Path(args.csv) if args.csv else None,
                Path(args.plot) if args.plot else None, False)
    if args.json:
        print(dumps({"folder": str(folder), **summary.as_dict()}))
    else:
        print(summary_text(summary))
    return EXIT_OK


def campaign_end(folder: Path, quiet: bool) -> None:
    """After a campaign: its table printed, summary.csv and summary.png written in its folder."""
    summary = folder_summary(folder)
    write_files(summary, f"campaign {folder}", folder / "summary.csv", folder / "summary.png", True)
    print(summary_text(summary))
    if not quiet:
        print(f"summary: {folder / 'summary.csv'}, {folder / 'summary.png'}; one HTML page with every run's "
              f"report: rig report {folder}", file=sys.stderr)


def cmd_report_folder(args) -> int:
    """`rig report DIR`: every run's report (those missing; all with --overwrite) and one summary
    page linking them, DIR/summary.html or -o."""
    from rig.cli.analyze import options_and_overrides
    from rig.offline.report_page import build
    from rig.offline.summary_page import plot_png, render, report_of

    folder = Path(args.log)
    out = Path(args.out) if args.out else folder / "summary.html"
    check_outputs([Output("-o" if args.out else "-o (in the folder)", out, (".html", ".htm"))], [], args.overwrite)
    summary = folder_summary(folder)
    options, overrides = options_and_overrides(args)
    linked: set[str] = set()
    for group in summary.groups:
        for run in group.runs:
            page = folder / report_of(run.path)
            if args.overwrite or not page.exists():
                if not args.quiet:
                    print(f"report: {page}", file=sys.stderr)
                with replacing(page, True) as tmp:
                    tmp.write_text(build(folder / run.path, options, overrides)[0], encoding="utf-8")
            linked.add(run.path)
    html = render(summary, str(folder), plot_png(summary, f"runs of {folder}"), linked)
    with replacing(out, args.overwrite) as tmp:
        tmp.write_text(html, encoding="utf-8")
    if not args.quiet:
        print(summary_text(summary))
        print(f"report: {out}")
    return EXIT_OK
