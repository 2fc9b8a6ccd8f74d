"""Tips rig's own scene never shows (known_motion.border_tip_frames): entering from each border and
corner, dark on a bright field or bright on a dark one (dark-field), under strong vignetting, over a
static out-of-focus textured background. `auto` must choose tip and say on what evidence, the apex
track must stay within a fraction of a pixel of the truth, and where auto's choice follows a static
background while the tip moves the frames must say so (choice_contested, in the verdict)."""
import numpy as np
import pytest
from tests.helpers.known_motion import (SIDES, TIP_MOTION, TipLook, border_tip_frames, run_chain, times, track,
                          true_apex)

from estimator.trackers.state import CHOICE_CONTESTED
from rig.core.verdict import FrameData, judge

T = times()
SHORT = T[:36]  # 0.5 s at rest, then 0.7 s moving: enough for the lock and a track of ~6 px


def _apex_errors(look: TipLook, frames, tracker: str = "auto", **settings):
    """(the tracker that ran, why, per-frame apex error px) over the frames."""
    _, name, why, pts, states = track(frames, tracker, "translation", **settings)
    p = np.array(pts)[:, 0, :]
    px = np.c_[p[:, 0] + (look.width - 1) / 2, (look.height - 1) / 2 - p[:, 1]]
    return name, why, np.hypot(*(px - true_apex(look, T[:len(frames)])).T), states


@pytest.mark.parametrize("bright", [False, True], ids=["dark", "bright"])
@pytest.mark.parametrize("side", list(SIDES))
def test_auto_chooses_tip_from_every_side_in_either_polarity(side, bright):
    look = TipLook(side=side, bright=bright)
    name, why, err, states = _apex_errors(look, border_tip_frames(look, SHORT))
    assert name == "tip", why
    assert f"{'bright' if bright else 'dark'} object entering from the {side} border" in why
    assert {s.status for s in states} == {"locked"}
    assert np.median(err) < 0.1 and err.max() < 0.3, err


@pytest.mark.parametrize("look", [
    TipLook(side="top-right", vignetting=0.5, unevenness=0.15),  # the corner of a vignetted, uneven field
    TipLook(side="left", background="camera"),  # over a static, out-of-focus photograph
    TipLook(side="bottom", bright=True, background="camera"),
], ids=["vignetted-corner", "static-background", "bright-static-background"])
def test_auto_chooses_tip_over_what_lies_behind_it(look):
    name, why, err, states = _apex_errors(look, border_tip_frames(look, SHORT))
    assert name == "tip", why
    assert "fits the tip model (misfit" in why  # the evidence that won over the texture behind
    assert not any(CHOICE_CONTESTED in s.flags for s in states)  # texture, beside it, did not win
    assert np.median(err) < 0.2 and err.max() < 0.4, err


def test_tip_on_a_bright_tip_follows_it_and_a_dark_only_tip_refuses():
    look = TipLook(side="right", bright=True)
    frames = border_tip_frames(look, SHORT)
    name, _, err, _ = _apex_errors(look, frames, "tip")
    assert name == "tip" and err.max() < 0.3, err
    _, _, _, states = _apex_errors(look, frames[:3], "tip", polarity="dark")
    assert {s.status for s in states} == {"lost"}  # honestly nothing to follow, not a wrong lock
    assert "no elongated object darker than the field" in states[0].reason


def test_a_choice_on_the_static_background_is_contested_in_the_verdict():
    """A tip over brick that fits the tip model too poorly to win: auto chooses texture or dense
    (neither explains the moving tip: both follow the static wall); the tip tracked beside the
    choice explains the moving frames better."""
    look = TipLook(side="right", background="brick")
    frames = border_tip_frames(look, T[:60])
    name, why, _, states = _apex_errors(look, frames)
    assert name in ("texture", "dense") and "tip is tracked beside it" in why, why
    flags = [s.flags for s in states]
    moving = T[:60] >= 0.5
    contested = sum(CHOICE_CONTESTED in f for f, m in zip(flags, moving) if m)
    assert contested >= 5, contested
    assert not any(CHOICE_CONTESTED in f for f, m in zip(flags, moving) if not m)  # at rest nothing can tell
    v = judge(FrameData(t=T[:60], seq=np.arange(60), flags=flags, params=("b1", "b2"),
                        estimated=np.zeros((60, 2)), profile_t=T[:60] - 0.5, duration=10.0, fps=30.0))
    assert "choice_contested" in [r.code for r in v.reasons], v.reasons


@pytest.mark.slow
@pytest.mark.parametrize("look", [TipLook(side="top"), TipLook(side="top", bright=True),
                                  TipLook(side="top-right", vignetting=0.5, unevenness=0.15),
                                  TipLook(side="left", background="camera")],
                         ids=["top", "top-bright", "vignetted-corner", "static-background"])
def test_tips_the_issue_found_wrong_are_within_5_percent(look):
    out = run_chain(border_tip_frames(look, T), "auto", "translation", TIP_MOTION)
    assert out.tracker == "tip", out.why
    assert out.worst <= 5.0, out.rmse_pct


def _bright_apex_errors(side: str) -> np.ndarray:
    """(frames, 2) px error of the tip tracker's apex on a bright tip entering from `side`, 3 s."""
    look = TipLook(side=side, bright=True)
    _, _, _, pts, states = track(border_tip_frames(look, T[:90]), "tip", "translation")
    assert {s.status for s in states} == {"locked"}
    p = np.array(pts)[:, 0, :]
    return np.c_[p[:, 0] + (look.width - 1) / 2, (look.height - 1) / 2 - p[:, 1]] - true_apex(look, T[:90])


def test_a_bright_tip_scatters_less_along_its_axis_by_the_wide_fit():
    """A glowing tip's apex along its axis is told by its flanks' taper; the wide fit (tip.py,
    BRIGHT_FIT) follows more of them, so frame-to-frame the apex scatters less along the axis,
    which is what a speed along the tip sees (0.029 px with the template alone, 0.023 with it)."""
    along = _bright_apex_errors("left") @ np.array(SIDES["left"])
    assert np.std(np.diff(along)) < 0.027, np.std(np.diff(along))


def test_dust_on_a_bright_tip_does_not_pull_the_wide_fit():
    """The specks of dust on the optics darken the glow where they are, and stay there while the
    tip moves: the wide fit's robust weights let them go (a plain fit is pulled 0.16 px off here,
    the template alone 0.08, the wide fit 0.09)."""
    assert np.abs(_bright_apex_errors("right")).max() < 0.12


def test_the_wide_fit_once_out_of_the_frame_stays_dropped():
    """A bright tip driven towards its border until the wide box leaves the frame, then back: the
    template alone follows it from then on, rather than the track switching back to the wide fit
    (each fit has its own small bias: switching between them is a step in the track)."""
    from estimator.trackers.tip import TipTracker
    look = TipLook(side="right", bright=True, width=280)
    tracker = TipTracker()
    fit = tracker._wide_fit
    used = []
    tracker._wide_fit = lambda *a: used.append(fit(*a)) or used[-1]
    for frame in border_tip_frames(look, T):
        tracker.extract(frame)
    wide = np.array([u is not None for u in used])
    assert wide[:20].all() and not wide[-20:].any()  # it was used, then it left the frame
    assert np.sum(wide[1:] != wide[:-1]) == 1  # and it did not come back
