"""rig on scenes it has never seen: the foreign corpus (simulators.foreign) through `rig analyze`
and three standard OpenCV methods, scored against each case's exact truth (tests/offline/
unseen_scoring.py): per case the tracker rig chose, its worst-parameter RMSE %, verdict and exit
code, and the best OpenCV method with its RMSE; then the issue's summary lines (exit 0 with worst
above 5 %: target 0; recoverable within 2 %: target >= 90 %; within 1.5x of the best OpenCV
method; unrecoverable exiting 3: target all).

--holdout N draws N held-out cases of --seed S instead (simulators.foreign.holdout: random
combinations never used for tuning; logs under logs/foreign-holdout-v<VERSION>/) and describes
each case it got wrong. The logs are written once into logs/foreign-v<VERSION>/ (or --cache DIR) and reused. --write
puts the whole table (every case, rig and the peers, defaults) with its summary lines into the
README's `unseen-scenes` generated block (benchmarks.table_readme's block form).
Run: python -m benchmarks.table_unseen_scenes [--cases NAME|GROUP ...] [--markdown] [--no-peers] [--features T]
     python -m benchmarks.table_unseen_scenes --holdout 40 --seed 1 [--cases NAME ...] [--markdown] [--no-peers]
     python -m benchmarks.table_unseen_scenes --write
"""
from __future__ import annotations

import argparse
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core, as the targets are stated
ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402

from benchmarks import table_readme  # noqa: E402
from tests.helpers import unseen_scoring as us  # noqa: E402
from simulators.foreign import holdout  # noqa: E402
from simulators.foreign.cases import select  # noqa: E402


def pct(x: float) -> str:
    return "-" if not math.isfinite(x) else (f"{x:.1f}" if x < 100 else f"{x:.0f}")


def summary(rows: list[us.Scored]) -> list[str]:
    rec = [r for r in rows if r.case.recoverable]
    unrec = [r for r in rows if not r.case.recoverable]
    wrong = [r for r in rows if r.confident_wrong]
    alarms = [r for r in rows if r.false_alarm]
    close = [r for r in rec if r.close]
    near = [r for r in rec if r.near_best_peer]
    peer_close = [r for r in rec if r.best_peer[1] <= us.CLOSE]
    exit3 = [r for r in unrec if r.rig.exit == 3]
    frac = lambda a, b: f"{len(a)}/{len(b)}" + (f" ({100 * len(a) / len(b):.0f} %)" if b else "")  # noqa: E731
    return [
        f"exit 0 with worst error above {us.WRONG:g} %: {len(wrong)} (target 0)"
        + (": " + ", ".join(f"{r.case.name} {pct(r.rig.worst)} %" for r in wrong) if wrong else ""),
        f"recoverable within {us.CLOSE:g} %: {frac(close, rec)} (target >= 90 %); best OpenCV method within "
        f"{us.CLOSE:g} %: {frac(peer_close, rec)}",
        f"recoverable within {us.PEER_MARGIN:g}x of the best OpenCV method: {frac(near, rec)} (target all)",
        f"exit 3 on a recoverable answer within {us.CLOSE:g} % (a false alarm): {len(alarms)}"
        + (": " + ", ".join(f"{r.case.name} {pct(r.rig.worst)} %" for r in alarms) if alarms else ""),
        f"unrecoverable exiting 3: {frac(exit3, unrec)} (target all)"
        + ("; others: " + ", ".join(f"{r.case.name} exit {r.rig.exit}" for r in unrec if r.rig.exit != 3)
           if len(exit3) < len(unrec) else ""),
    ]


HEAD = ("case", "class", "model", "size", "writer", "rig tracker", "worst %", "verdict", "exit", "best OpenCV", "its %")
VARIANT = ("--smooth", "fit")  # the second rig column of --write: offline smoothing by the data, opt-in


def head(variant: tuple[str, ...]) -> tuple[str, ...]:
    named = " ".join(variant)
    return HEAD + ((f"{named}: worst %", "verdict", "exit") if variant else ())


def cells(r: us.Scored) -> tuple[str, ...]:
    c = r.case
    name, best = r.best_peer
    group = c.group if c.recoverable else f"unrecoverable"
    row = (c.name, group, c.model, f"{c.size[0]}x{c.size[1]}", c.writer, r.rig.tracker, pct(r.rig.worst),
           r.rig.verdict or "-", str(r.rig.exit), name, pct(best))
    v = r.variant
    return row + ((pct(v.worst), v.verdict or "-", str(v.exit)) if v is not None else ())


def variant_rows(rows: list[us.Scored]) -> list[us.Scored]:
    """The rows as scored with the variant's arguments (summary() reads rig's result)."""
    return [replace(r, rig=r.variant) for r in rows if r.variant is not None]


BLOCK = "unseen-scenes"  # the README's generated block (benchmarks.table_readme.ELSEWHERE)


def markdown_row(line: tuple[str, ...]) -> str:
    return "| " + " | ".join(line) + " |"


def block(rows: list[us.Scored], variant: tuple[str, ...] = ()) -> str:
    """The README block: the markdown table of every row, then the summary lines (and the variant's)."""
    names = head(variant)
    lines = [markdown_row(names), "|" + "|".join("---" for _ in names) + "|"]
    lines += [markdown_row(cells(r)) for r in rows] + [""] + ["- " + line for line in summary(rows)]
    if variant:
        lines += ["", f"With `{' '.join(variant)}` (offline only):", ""]
        lines += ["- " + line for line in summary(variant_rows(rows))]
    return "\n".join(lines) + "\n"


def write_readme(rows: list[us.Scored], readme: Path = table_readme.README, variant: tuple[str, ...] = ()) -> None:
    """Rewrite the README's unseen-scenes block with these rows, leaving its other blocks alone."""
    readme.write_text(table_readme.with_blocks(readme.read_text(), {BLOCK: block(rows, variant)}, only=True))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+", metavar="NAME", help="only cases whose name contains NAME (or of that class)")
    ap.add_argument("--markdown", action="store_true", help="the README's table form")
    ap.add_argument("--no-peers", action="store_true", help="rig only (faster)")
    ap.add_argument("--features", metavar="TRACKER", help="rig with this tracker forced on every case that names "
                    "none (to compare trackers; the table's own figures are rig's defaults)")
    ap.add_argument("--cache", type=Path, default=ROOT / "logs", help="folder of the cached logs (default: logs/)")
    ap.add_argument("--write", action="store_true", help=f"put the whole table into README.md's {BLOCK} block")
    ap.add_argument("--holdout", type=int, metavar="N", help="N held-out cases drawn at random (simulators.foreign."
                    "holdout) instead of the named ones")
    ap.add_argument("--seed", type=int, default=1, help="the held-out draw's seed (default 1)")
    ap.add_argument("--variant", metavar="ARGS", help="a second rig column, with these arguments, quoted "
                    f"(e.g. --variant='--smooth zero-lag'); --write takes {' '.join(VARIANT)}")
    args = ap.parse_args()
    if args.write and (args.cases or args.no_peers or args.features or args.holdout or args.variant):
        ap.error("--write takes the whole table as rig's defaults give it: no --cases, --no-peers, --features, "
                 "--holdout or --variant")
    variant = VARIANT if args.write else tuple(shlex.split(args.variant or ""))
    cv2.setNumThreads(1)
    folder = holdout.cache_folder(args.cache) if args.holdout else None
    cases = select(args.cases, holdout.draw(args.seed, args.holdout) if args.holdout else None)
    if args.features:
        cases = [replace(c, features=args.features) if not c.features else c for c in cases]
    widths = (38, 13, 11, 9, 8, 11, 7, 24, 4, 10, 6, 14, 24, 4)
    names = head(variant)
    if args.markdown:
        print(markdown_row(names))
        print("|" + "|".join("---" for _ in names) + "|")
    else:
        print(" ".join(f"{h:{w}s}" for h, w in zip(names, widths)))
    t0, rows = time.perf_counter(), []
    with tempfile.TemporaryDirectory() as work:
        for case in cases:
            r = us.score_case(case, args.cache, Path(work), peers=not args.no_peers, folder=folder, variant=variant)
            rows.append(r)
            line = cells(r)
            if args.markdown:
                print(markdown_row(line), flush=True)
            else:
                print(" ".join(f"{x:{w}s}" for x, w in zip(line, widths)), flush=True)
    print()
    for line in summary(rows):
        print(("- " if args.markdown else "") + line)
    if variant:
        print(f"\nwith {' '.join(variant)}:")
        for line in summary(variant_rows(rows)):
            print(("- " if args.markdown else "") + line)
    print(f"({len(rows)} cases, {time.perf_counter() - t0:.0f} s)")
    if args.holdout:
        for label, picked in (("confident wrong", [r for r in rows if r.confident_wrong]),
                              ("false alarm", [r for r in rows if r.false_alarm]),
                              ("unrecoverable not exiting 3", [r for r in rows if not r.case.recoverable and r.rig.exit != 3])):
            for r in picked:
                print(("- " if args.markdown else "") + f"{label}: {holdout.describe(r.case)} (worst {pct(r.rig.worst)} %, "
                      f"{r.rig.tracker}, {r.rig.verdict or '-'})")
    if args.write:
        write_readme(rows, variant=variant)
        print(f"wrote the {BLOCK} block into {table_readme.README.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
