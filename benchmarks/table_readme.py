"""The README's measured numbers, regenerated from runs made now rather than typed by hand.

Each block of the README between `<!-- generated: NAME -->` and `<!-- end generated -->` is the
output of one generator here, run on the simulated rig (virtual clock, so the same code gives the
same numbers): `demo` is what `rig run` prints for the translation demo, `compare` the table of
`rig compare` on both demo logs (every estimator's default, its RMSE, lag and verdict), with the
trade-off plots docs/compare_*.png drawn by the same runs. tests/house/test_readme_numbers.py
checks the README against these generators. Blocks in ELSEWHERE are written by their own
generator's --write (the foreign corpus's table takes minutes) and left alone here.

Run: python -m benchmarks.table_readme [--write]   (prints the blocks; --write puts them in README.md)
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from rig.cli.main import main  # noqa: E402

README = ROOT / "README.md"
BLOCK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- end generated -->)", re.S)
DEMOS = {"translation": "nanocube_translation_x", "circle": "nanocube_circle"}
SHOWN = {"translation": "b1", "circle": "omega"}  # the parameter each demo is about
# blocks another generator writes with its own --write (too slow to regenerate in a test)
ELSEWHERE = {"unseen-scenes": "benchmarks.table_unseen_scenes"}


def _rig(*argv: str) -> str:
    """`rig ARGV` in this process; its stdout (a failure is an error here, not a number)."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(list(argv))
    if code not in (0, 3):
        raise SystemExit(f"rig {' '.join(argv)} exited {code}")
    return out.getvalue()


def demo_logs(folder: Path) -> tuple[dict[str, Path], str]:
    """Both demo runs into folder; (their logs, what the translation run printed)."""
    logs, printed = {}, ""
    for key, name in DEMOS.items():
        logs[key] = folder / f"demo_{name}.mcap"
        text = _rig("run", str(ROOT / "protocols" / f"{name}.py"), "--out", str(logs[key]), "--quiet")
        printed = text if key == "translation" else printed
    return logs, printed


def demo_block(printed: str) -> str:
    """The translation demo's table, tracker note and verdict, as `rig run` printed them."""
    keep = [line for line in printed.splitlines()
            if re.match(r"(param |-----|[a-z]\w*\s+(px/s|rad/s|1/s)\s|note: |verdict: )", line)]
    return "```\n" + "\n".join(keep) + "\n```\n"


def compare_block(logs: dict[str, Path], plots: Path | None = None) -> str:
    """`rig compare` of both demo logs as one table: each estimator's default setting."""
    results = {}
    for key, log in logs.items():
        plot = ["--plot", str(plots / f"compare_{key}.png"), "--overwrite"] if plots is not None else []
        results[key] = json.loads(_rig("compare", str(log), "--json", *plot))
    rows = ["| estimator | translation b1 RMSE (px/s) | lag (ms) | verdict | circle omega RMSE (rad/s) | lag (ms) "
            "| verdict |", "|---|---|---|---|---|---|---|"]
    for name in results["translation"]["estimators"]:
        cells = [f"`{name}`"]
        for key, result in results.items():
            row, verdict = result["estimators"][name][SHOWN[key]], result["verdicts"][name]
            reasons = ", ".join(r["code"] for r in verdict["reasons"])
            cells += [f"{row['rmse']:.4g}", f"{1e3 * row['lag_s']:.0f}",
                      "trustworthy" if verdict["trustworthy"] else f"NOT ({reasons})"]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def blocks(folder: Path, plots: Path | None = None) -> dict[str, str]:
    """Every generated block's text, from runs made into folder."""
    logs, printed = demo_logs(folder)
    return {"demo": demo_block(printed), "compare": compare_block(logs, plots)}


def in_readme(text: str) -> dict[str, str]:
    """The README's generated blocks as they stand: name -> body."""
    return {m["name"]: m["body"] for m in BLOCK.finditer(text)}


def with_blocks(text: str, new: dict[str, str], only: bool = False) -> str:
    """The README text with each generated block's body replaced by new[name]. A block named
    neither in new nor in ELSEWHERE is refused; only=True rewrites the blocks in new and leaves
    the others as they are (another generator's --write)."""
    unknown = set(in_readme(text)) - set(new) - set(ELSEWHERE)
    if unknown and not only:
        raise SystemExit(f"README blocks with no generator: {', '.join(sorted(unknown))}")
    missing = set(new) - set(in_readme(text))
    if missing:
        raise SystemExit(f"README has no generated block {', '.join(sorted(missing))} to rewrite")
    return BLOCK.sub(lambda m: m.group(1) + new.get(m["name"], m["body"]) + m.group(4), text)


def run() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="rewrite the blocks in README.md and docs/compare_*.png")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        new = blocks(Path(tmp), ROOT / "docs" if args.write else None)
    if args.write:
        README.write_text(with_blocks(README.read_text(), new))
        print(f"wrote {len(new)} blocks into {README.name}")
    else:
        for name, body in new.items():
            print(f"<!-- generated: {name} -->\n{body}<!-- end generated -->\n")
    return 0


if __name__ == "__main__":
    sys.exit(run())
