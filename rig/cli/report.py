"""`rig report LOG -o report.html`: analyse one log and write its self-contained HTML page."""
from __future__ import annotations

from pathlib import Path

from rig.cli.analyze import options_and_overrides
from rig.cli.common import BadInput, Progress
from rig.offline.analysis import frame_count
from rig.offline.report_page import build


def cmd_report(args) -> int:
    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_suffix(".html")
    if out.resolve() == log.resolve():
        raise BadInput(f"-o {out}: that is the log itself; give another file")
    if out.suffix.lower() not in (".html", ".htm"):
        raise BadInput(f"-o {out}: expected an .html file")
    if not out.parent.is_dir():
        raise BadInput(f"-o {out}: no such folder {out.parent}")
    options, overrides = options_and_overrides(args)
    bar = Progress("report", enabled=False if args.quiet else None)
    total = frame_count(log, options.image_topic) if bar.enabled else 0
    progress = (lambda n: bar(min(n / total, 1.0), None, f"{n} frames")) if total else None
    try:
        page = build(log, options, overrides, progress)
    finally:
        bar.done()
    tmp = out.with_name(out.name + ".part")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    if not args.quiet:
        print(f"report: {out}")
    return 0
