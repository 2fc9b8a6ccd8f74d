"""The foreign corpus (simulators.foreign) as regression tests on the verdict's honesty: on scenes
rig has never seen, a wrong answer must not come with exit 0, and what the frames cannot tell must
exit 3. Also: the corpus's truth is exact and its third-party writers' files read back (rosbags,
foxglove-sdk, mcap protobuf) bit for bit, through their own readers and rig's."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm as scipy_expm

from tests.helpers import unseen_scoring as us

from rig.log.reader import LogReader  # noqa: E402
from simulators.foreign import motions as mo  # noqa: E402
from simulators.foreign import scenes as sc  # noqa: E402
from simulators.foreign.conditions import Conditions, pixel_warp, render  # noqa: E402
from simulators.foreign.cases import CASES, FPS  # noqa: E402
from simulators.foreign.writers import WRITERS, read_frames  # noqa: E402


@pytest.fixture(scope="module")
def cache() -> Path:
    """The benchmark's cache of the corpus's logs (logs/, keyed by simulators.foreign.corpus.VERSION)."""
    return Path(__file__).resolve().parents[2] / "logs"


def scored(name: str, cache: Path, tmp_path: Path) -> us.Scored:
    return us.score_case(CASES[name], cache, tmp_path, peers=False)


# ---- the corpus itself ---------------------------------------------------------------------

def test_warps_follow_the_truth_exactly():
    """The integrated warps agree with closed forms: a circle's centre goes round its circle, a
    rotation about an off-centre point keeps that point fixed, and the series exponential is scipy's."""
    t = np.arange(150) / FPS
    circle = mo.circle(20.0, math.pi)
    ph = math.pi * np.maximum(t - mo.REST, 0)
    for a, p in zip(mo.warps(circle, t), ph):
        assert np.allclose(a[:2, 2], [20 * (math.cos(p) - 1), 20 * math.sin(p)], atol=1e-9)
    about = mo.rotation_about(0.12, (90.0, -50.0))
    for a in mo.warps(about, t):
        assert np.allclose(a @ [90.0, -50.0, 1.0], [90.0, -50.0, 1.0], atol=1e-9)
    g = np.array([[0.02, -0.07, 9.0], [0.08, -0.015, -7.0], [0, 0, 0]])
    assert np.allclose(mo.expm(g * 0.7), scipy_expm(g * 0.7), rtol=0, atol=1e-12)
    jump = mo.with_jump(mo.translation(12.0, 0.0), 2.0, 60.0, 0.0)
    x = [a[0, 2] for a in mo.warps(jump, t)]
    assert x[60] - x[59] == pytest.approx(60.0 + 12.0 / FPS)  # the jump on top of the motion
    assert mo.truth(("b1", "b2"), jump, t[[59, 60]]).tolist() == [[12.0, 0.0], [12.0, 0.0]]  # no velocity in it


def test_rendered_frames_move_as_the_truth_says():
    """Beads rendered under an affine motion with no noise, blur or shading sit where the truth's
    warps put them, to quantisation (12-bit frames): the render, the pixel/plane convention and
    the integration agree."""
    size = (320, 240)
    centres = np.array([[60.0, 50.0], [250.0, 60.0], [160.0, 120.0], [80.0, 190.0], [260.0, 200.0]])
    layer = sc.Beads(centres, np.full(5, 0.8), sigma=2.0, background=0.0)
    clean = Conditions(vignetting=0, gradient=0, dust=0, read_noise=0, electrons_per_level=0, blur=0, bits=12)
    motion = mo.scaled(CASES["retina-640-affine"].motion, 0.5)
    t = np.arange(150) / FPS
    frames = list(render(layer, motion, clean, size, t))
    warps = mo.warps(motion, t)
    for i in (0, 40, 80, 120, 149):
        w = pixel_warp(warps[i], size)
        for col, row in centres @ w[:, :2].T + w[:, 2]:
            c0, r0 = int(round(col)), int(round(row))
            win = frames[i][r0 - 8:r0 + 9, c0 - 8:c0 + 9].astype(float)
            rows, cols = np.mgrid[r0 - 8:r0 + 9, c0 - 8:c0 + 9]
            found = ((win * cols).sum() / win.sum(), (win * rows).sum() / win.sum())
            assert np.hypot(found[0] - col, found[1] - row) < 0.01


@pytest.mark.parametrize("writer", list(WRITERS))
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_third_party_writers_files_read_back(writer, dtype, tmp_path):
    rng = np.random.default_rng(1)
    top = 255 if dtype == np.uint8 else 4095
    frames = [rng.integers(0, top + 1, (24, 32)).astype(dtype) for _ in range(5)]
    t = np.arange(5) / FPS
    path = WRITERS[writer](tmp_path / "x.mcap", frames, t)
    assert all(np.array_equal(a, b) for a, b in zip(read_frames(path), frames))  # the mcap library's decoders
    if writer == "rosbags":
        from rosbags.rosbag2 import Reader
        from rosbags.typesys import Stores, get_typestore
        store = get_typestore(Stores.ROS2_HUMBLE)
        with Reader(path.parent) as bag:
            msgs = [store.deserialize_cdr(raw, conn.msgtype) for conn, _, raw in bag.messages()]
        assert [m.encoding for m in msgs] == ["mono8" if dtype == np.uint8 else "mono16"] * 5
    with LogReader(path) as log:
        got = list(log.frames())
    assert [round(f.t - got[0].t, 6) for f in got] == [round(x, 6) for x in t]
    if dtype == np.uint8:
        assert all(np.array_equal(f.image, a) for f, a in zip(got, frames))


# ---- the verdict on scenes rig has never seen -----------------------------------------------

def assert_not_confidently_wrong(r: us.Scored) -> None:
    assert not r.confident_wrong, f"{r.case.name}: exit {r.rig.exit}, verdict {r.rig.verdict}, worst {r.rig.worst:.1f} %"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["astronaut-640-translation", "hubble-640-translation"])
def test_a_plain_foreign_scene_is_within_two_percent(name, cache, tmp_path):
    r = scored(name, cache, tmp_path)
    assert r.rig.exit == 0 and r.rig.worst <= us.CLOSE, r


@pytest.mark.slow
@pytest.mark.parametrize("name", ["beads-320-rigid-12bit", "crossed-grating-320-rotation-off-centre",
                                  "coffee-320-shear"])
def test_dense_on_sparse_or_repetitive_scenes_is_within_two_percent(name, cache, tmp_path):
    """Sparse beads, a crossed grating and a shear: dense aligns enough of the frame's strong
    gradients (its `pixels`) that their noise stays under the bar, with exit 0."""
    r = scored(name, cache, tmp_path)
    assert r.rig.tracker == "dense" and r.rig.exit == 0 and r.rig.worst <= us.CLOSE, r


@pytest.mark.slow
@pytest.mark.parametrize("name,bar", [("tip-upper-right-vignetted", us.CLOSE), ("tip-top-dark", us.WRONG)])
def test_a_tip_is_placed_along_its_axis_by_its_flanks(name, bar, cache, tmp_path):
    """Tips whose apex is worst placed along their axis (the motion along it, or across a border
    on top): the template sits behind the apex, over the flanks."""
    r = scored(name, cache, tmp_path)
    assert r.rig.tracker == "tip" and r.rig.worst <= bar, r
    assert r.rig.exit == 0 or bar > us.CLOSE, r


@pytest.mark.slow
def test_a_sudden_jump_is_tracked_through_and_the_estimate_restarts(cache, tmp_path):
    """A 60 px jump of the sample mid-run: dense follows it, withholds that one frame's points, and
    the estimator starts afresh at the new place instead of unwinding 60 px of 'motion' for
    seconds (it was 267 % off, sliding lost)."""
    r = scored("astronaut-320-jump-60px", cache, tmp_path)
    assert r.rig.tracker == "dense" and r.rig.exit == 0 and r.rig.worst <= us.CLOSE, r


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    "coffee-640-static-dirt-rigid",
    "coins-320-rotation-off-centre",  # 6.2 % off: excursions (4.7 %) of b1, b2
    "coins-640-gain-steps",  # 9.6 % off: excursions (7.9 %) at the exposure steps
    "text-320-circle-pi5",  # 7.3 % off: excursions (5.9 %)
    "retina-640-affine",
    "tip-over-static-background",
    "tip-left-bright-features-tip",
])
def test_no_confident_wrong_answer(name, cache, tmp_path):
    assert_not_confidently_wrong(scored(name, cache, tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("name", [n for n, c in CASES.items() if not c.recoverable])
def test_what_the_frames_cannot_tell_exits_3(name, cache, tmp_path):
    r = scored(name, cache, tmp_path)
    assert r.rig.exit == 3 and r.rig.verdict != "trustworthy", r
