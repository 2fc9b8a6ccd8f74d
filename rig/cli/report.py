"""`rig report LOG -o report.html`: analyse one log and write its self-contained HTML page."""
from __future__ import annotations

from pathlib import Path

from rig.cli.analyze import options_and_overrides
from rig.cli.common import Progress, verdict_code
from rig.cli.outputs import Output, check_outputs
from rig.core.files import replacing
from rig.offline.analysis import frame_count
from rig.offline.report_page import build


def cmd_report(args) -> int:
    log = Path(args.log)
    if log.is_dir():
        from rig.cli.summary import cmd_report_folder

        return cmd_report_folder(args)
    out = Path(args.out) if args.out else log.with_suffix(".html")
    check_outputs([Output("-o" if args.out else "-o (beside the log)", out, (".html", ".htm"))], [("log", log)],
                  args.overwrite)
    options, overrides = options_and_overrides(args)
    bar = Progress("report", enabled=False if args.quiet else None)
    total = frame_count(log, options.image_topic) if bar.enabled else 0
    progress = (lambda n: bar(min(n / total, 1.0), None, f"{n} frames")) if total else None
    try:
        page, result = build(log, options, overrides, progress)
    finally:
        bar.done()
    with replacing(out, args.overwrite) as tmp:
        tmp.write_text(page, encoding="utf-8")
    if not args.quiet:
        print(f"report: {out}")
    return verdict_code([result.verdict])
