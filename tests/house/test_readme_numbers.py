"""The README's measured numbers are what rig measures today: each generated block is regenerated
from fresh runs (benchmarks/table_readme.py) and must match, so a change that moves a number
fails here until `python -m benchmarks.table_readme --write` is run and the change committed."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from benchmarks import table_readme

ROOT = Path(__file__).resolve().parents[2]

NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?!\w)")  # not the 1 of b1


def _unit(number: str) -> float:
    """One unit in the last digit printed: 0.09129 -> 1e-5, 133 -> 1, 1.5e-3 -> 1e-4."""
    mantissa, _, exponent = number.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _same(readme: str, fresh: str) -> bool:
    """Equal text, and each number equal to within one unit of its last printed digit (a rounding
    boundary crossed by another CPU's vectorised sums)."""
    if NUMBER.sub("#", readme) != NUMBER.sub("#", fresh):
        return False
    return all(abs(float(a) - float(b)) <= 1.01 * _unit(a)
               for a, b in zip(NUMBER.findall(readme), NUMBER.findall(fresh)))


@pytest.mark.slow
def test_every_generated_block_of_the_readme_is_what_rig_measures_now(tmp_path):
    readme = {name: body for name, body in table_readme.in_readme(table_readme.README.read_text()).items()
              if name not in table_readme.ELSEWHERE}
    fresh = table_readme.blocks(tmp_path)
    assert set(readme) == set(fresh), "README generated blocks and generators differ"
    stale = [name for name in fresh if not _same(readme[name], fresh[name])]
    assert not stale, (f"README blocks {stale} are stale: run `python -m benchmarks.table_readme --write`\n"
                       + "\n".join(f"--- README {n}:\n{readme[n]}--- now:\n{fresh[n]}" for n in stale))


def test_numbers_may_differ_by_one_unit_in_their_last_digit_only():
    assert _same("b1 0.09129 133", "b1 0.09130 133") and _same("x 1.5e-3", "x 1.6e-3")
    assert not _same("b1 0.09129 133", "b1 0.09131 133") and not _same("b1 0.09129 133", "b1 0.09129 135")
    assert not _same("b1 0.09129", "b2 0.09129")


def test_a_block_with_no_generator_is_refused():
    text = "x\n<!-- generated: nobody -->\nold\n<!-- end generated -->\n"
    with pytest.raises(SystemExit, match="nobody"):
        table_readme.with_blocks(text, {"demo": "new\n"})
    assert table_readme.with_blocks(text.replace("nobody", "demo"), {"demo": "new\n"}).count("new\n") == 1


def test_another_generators_block_is_left_to_it():
    text = "<!-- generated: demo -->\nold\n<!-- end generated -->\n<!-- generated: unseen-scenes -->\nmine\n" \
           "<!-- end generated -->\n"
    both = table_readme.with_blocks(text, {"demo": "new\n"})
    assert "new\n" in both and "mine\n" in both and "old\n" not in both
    only = table_readme.with_blocks(text, {"unseen-scenes": "table\n"}, only=True)
    assert "old\n" in only and "table\n" in only and "mine\n" not in only
    with pytest.raises(SystemExit, match="no generated block nobody"):
        table_readme.with_blocks(text, {"nobody": "x\n"}, only=True)


def test_the_unseen_scenes_block_lists_the_corpus_as_it_is():
    """Every case of the foreign corpus, in its order, with its class, model, size and writer (the
    figures take minutes: `python -m benchmarks.table_unseen_scenes --write`)."""
    from benchmarks import table_unseen_scenes as tu
    from simulators.foreign.cases import CASES

    body = table_readme.in_readme(table_readme.README.read_text())[tu.BLOCK]
    rows = [line.split(" | ") for line in body.splitlines()[2:] if line.startswith("| ")]
    listed = [(r[0].lstrip("| "), *r[1:5]) for r in rows]
    assert listed == [(c.name, c.group if c.recoverable else "unrecoverable", c.model, f"{c.size[0]}x{c.size[1]}",
                       c.writer) for c in CASES.values()]
    # the summary lines, for rig's defaults and for the variant (--smooth fit)
    assert sum(line.startswith("- ") for line in body.splitlines()) == 2 * len(tu.summary([]))
    assert f"With `{' '.join(tu.VARIANT)}` (offline only):" in body


def test_unseen_scenes_write_rewrites_its_block_alone(tmp_path):
    from benchmarks import table_unseen_scenes as tu
    from simulators.foreign.cases import CASES
    from tests.helpers import unseen_scoring as us

    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- generated: demo -->\nkept\n<!-- end generated -->\n"
                      "<!-- generated: unseen-scenes -->\nstale\n<!-- end generated -->\nb\n")
    wrong = us.Scored(CASES["astronaut-640-translation"], us.RigResult("dense", 7.5, 0, "trustworthy", None), {"ECC": 1.0})
    tu.write_readme([wrong], readme)
    text = readme.read_text()
    assert "kept\n" in text and "stale" not in text and text.endswith("<!-- end generated -->\nb\n")
    assert "| astronaut-640-translation | photo | translation | 640x480 | rosbags | dense | 7.5 | trustworthy | 0 | ECC " \
           "| 1.0 |" in text
    assert "- exit 0 with worst error above 5 %: 1 (target 0): astronaut-640-translation 7.5 %" in text
