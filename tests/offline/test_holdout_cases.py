"""The held-out cases (simulators.foreign.holdout): one seed draws the same cases every time,
another seed other ones, and every drawn case's truth fits its frames: the model can express the
motion, a photograph covers all the view reaches, a tip's apex and enough beads stay in view, and
an unrecoverable case is so by its construction (a sliding sample leaves the view, stripes run
along the motion, the lens cap covers a second or more)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simulators.foreign import holdout
from simulators.foreign import motions as mo
from simulators.foreign import scenes as sc
from simulators.foreign.conditions import pixel_warp

SEEDS = (1, 7)
COUNT = 30


@pytest.fixture(scope="module")
def drawn() -> dict[int, list]:
    return {seed: holdout.draw(seed, COUNT) for seed in SEEDS}


def test_a_seed_draws_the_same_cases_and_another_seed_others(drawn):
    again = holdout.draw(SEEDS[0], COUNT)
    assert [holdout.describe(c) for c in again] == [holdout.describe(c) for c in drawn[SEEDS[0]]]
    assert [c.conditions for c in again] == [c.conditions for c in drawn[SEEDS[0]]]
    assert np.array_equal(again[3].truth(), drawn[SEEDS[0]][3].truth())
    assert holdout.describe(holdout.draw_one(SEEDS[0], 5)) == holdout.describe(drawn[SEEDS[0]][5])  # case i is its own
    a, b = ({c.name.split("-", 2)[2] for c in drawn[s]} for s in SEEDS)
    assert len(a & b) < COUNT // 3
    every = [c for s in SEEDS for c in drawn[s]]
    assert len({c.name for c in every}) == len(every)
    assert {c.group for c in every} >= {"photo", "procedural", "tip", "unrecoverable"}


_FORM = {"translation": ("a1", "a2", "a3", "a4"), "rigid": ("a1", "a4"), "affine": ()}  # what each model has none of


def test_the_model_can_express_the_motion(drawn):
    for case in (c for s in SEEDS for c in drawn[s]):
        for t in case.times:
            f = dict(zip(mo.PARAMS, case.motion.field(float(t))))
            assert all(f[p] == 0 for p in _FORM[case.model]), case.name
            if case.model == "rigid":
                assert f["a2"] == pytest.approx(-f["a3"]), case.name
        assert case.truth().shape == (case.frames, len(case.params))


def _warps(case):
    return [pixel_warp(a, case.size) for a in mo.warps(case.motion, case.times)]


@pytest.mark.slow  # every case's warps and layers at full size (~11 s)
def test_every_frame_shows_what_the_truth_says(drawn):
    for case in (c for s in SEEDS for c in drawn[s]):
        w, h = case.size
        layer = case.layer(case.size, case.reach)
        warps = _warps(case)
        if isinstance(layer, sc.Warped) and case.recoverable:  # the photograph covers the reach, with no edge shown
            assert min(layer.sample.shape) * layer.zoom / 2 >= case.reach, case.name
        elif isinstance(layer, sc.Tip):
            apex = np.array([a[:, :2] @ layer.apex + a[:, 2] for a in warps])
            assert (apex >= 8).all() and (apex[:, 0] <= w - 9).all() and (apex[:, 1] <= h - 9).all(), case.name
        elif isinstance(layer, sc.Beads):
            inside = [int(((p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)).sum())
                      for a in warps for p in [layer.centres @ a[:, :2].T + a[:, 2]]]
            assert min(inside) >= (4 if case.recoverable else 1), case.name


@pytest.mark.slow  # 480 draws, the unrecoverable ones rendered at their worst moment (~7 s)
def test_unrecoverable_by_construction():
    seen = set()
    for seed in range(40):  # enough draws for every kind
        for case in holdout.draw(seed, 12):
            if case.recoverable:
                continue
            layer = case.layer(case.size, case.reach)
            if "slides" in case.name:  # the peak of the slide: not one sample pixel in view
                peak = _warps(case)[round((mo.REST + mo.ON) * 30)]
                assert np.allclose(layer.light(peak, case.size), layer.sample[0, 0], atol=1e-4), case.name
                seen.add("slides")
            elif "along-stripes" in case.name:
                b = case.motion.field(1.0)[4:]
                normal = (math.cos(layer.angle), -math.sin(layer.angle))  # the stripes' normal on the plane (y up)
                assert abs(b @ normal) < 1e-9 * np.hypot(*b) and np.hypot(*b) > 0, case.name
                seen.add("stripes")
            elif "lens-cap" in case.name:
                t0, t1 = case.conditions.lens_cap
                assert t1 - t0 >= 1.0 and t1 < case.times[-1]
                seen.add("lens-cap")
            elif isinstance(layer, sc.Beads):
                assert len(layer.centres) == 1 and case.model == "affine"
                seen.add("one-spot")
            else:
                assert isinstance(layer, sc.Blank), case.name
                seen.add("blank")
    assert seen == {"slides", "stripes", "lens-cap", "one-spot", "blank"}
