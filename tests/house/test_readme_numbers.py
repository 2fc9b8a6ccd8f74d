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
    readme = table_readme.in_readme(table_readme.README.read_text())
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
