"""The named cases of the foreign corpus: scene x conditions x motion x size x writer, each with
its exact truth, whether the truth can be recovered from the frames, and the model to ask for.

Nothing here is rendered by rig's own scenes or used by its other tests: other photographs and
micrographs than camera, immunohistochemistry, brick, moon and gravel, procedural scenes, tips from
every border in both polarities, and logs from three third-party writers. Translations are given
at 640 px wide and scale with the frame (`motions.scaled`); a jump is 60 px at any size.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from estimator.models import get_model
from simulators.foreign import motions as mo
from simulators.foreign import scenes as sc
from simulators.foreign.conditions import Conditions, pixel_warp

FPS = 30.0
FRAMES = 150  # 5 s: at rest, +motion, -motion (motions.REST, ON, BACK)
TRANSIENT = 0.5  # s after each change left out of the score, as rig's own scoring does

Size = tuple[int, int]


@dataclass(frozen=True)
class Case:
    name: str
    group: str  # the class of the table: photo, procedural, condition, motion, tip, unrecoverable
    model: str
    size: Size
    layer: Callable[[Size, float], sc.Layer]  # (size, reach) -> the moving layer
    motion: mo.Motion  # at this size
    conditions: Conditions = field(default_factory=Conditions)
    writer: str = "rosbags"  # simulators.foreign.writers.WRITERS
    recoverable: bool = True
    features: str | None = None  # a tracker to ask for (None: rig's default, auto)
    why: str = ""  # unrecoverable: why the frames cannot give the truth
    frames: int = FRAMES

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.frames) / FPS

    @property
    def params(self) -> tuple[str, ...]:
        return get_model(self.model).params

    def truth(self) -> np.ndarray:
        """(frames, k) the true parameters of the case's model at each frame's time."""
        return mo.truth(self.params, self.motion, self.times)

    @property
    def reach(self) -> float:
        """Camera px from the frame's centre that the view reaches into the sample over the run
        (its corners taken back to t = 0), plus a margin: what a photograph must cover."""
        w, h = self.size
        corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float)
        far = 0.0
        for a in mo.warps(self.motion, self.times):
            back = np.linalg.inv(np.vstack([pixel_warp(a, self.size), [0, 0, 1]]))
            p = corners @ back[:2, :2].T + back[:2, 2]
            far = max(far, float(np.hypot(p[:, 0] - (w - 1) / 2, p[:, 1] - (h - 1) / 2).max()))
        return far + 8.0

    @property
    def centre(self) -> tuple[float, float]:
        """The image-plane origin in pixels (the frame's centre), for `--center`."""
        w, h = self.size
        return (w - 1) / 2, (h - 1) / 2


def _scale(motion: mo.Motion, size: Size) -> mo.Motion:
    return mo.scaled(motion, size[0] / 640.0)


def _photo(name: str, **kw) -> Callable[[Size, float], sc.Layer]:
    return lambda size, reach: sc.photo_layer(name, size, reach, **kw)


def _tip(border: str, bright: bool = False, background: str | None = None) -> Callable[[Size, float], sc.Layer]:
    def make(size: Size, reach: float) -> sc.Layer:
        w, h = size
        d = np.asarray(sc.BORDERS[border])
        apex = ((w - 1) / 2 - 0.12 * w * d[0], (h - 1) / 2 - 0.12 * h * d[1])  # a little off centre, away from its border
        bg = sc.static_background(background, size) if background else None
        return sc.Tip(apex, border, bright, bg)
    return make


TRANSLATION = mo.translation(12.0, -7.0)
RIGID_OFF = mo.rotation_about(0.12, (90.0, -50.0))
SHEAR = mo.affine((0.0, 0.06, 0.0, 0.0), (8.0, -5.0))
AFFINE = mo.affine((0.02, -0.07, 0.08, -0.015), (9.0, -7.0))
RIGID = mo.piecewise("rigid", (0, -0.1, 0.1, 0), (10.0, 6.0))
CIRCLE_PI = mo.circle(20.0, math.pi)  # the thesis's r = 10 um at 2 px/um, 640 px wide
CIRCLE_PI5 = mo.circle(20.0, math.pi / 5)
SINE = mo.sine_velocity(30.0, 0.5)
TIP_X = mo.translation(12.0, 0.0)  # the thesis's 6 um/s at 2 px/um
LOW_LIGHT = dict(level=0.12, electrons_per_level=3.0, read_noise=3.0)


def _case(name, group, model, size, layer, motion, conditions=Conditions(), **kw) -> Case:
    return Case(name, group, model, size, layer, _scale(motion, size), conditions, **kw)


def _cases() -> list[Case]:
    c = [
        # other photographs and micrographs, plain optics
        _case("astronaut-640-translation", "photo", "translation", (640, 480), _photo("astronaut"), TRANSLATION),
        _case("coins-320-rotation-off-centre", "photo", "rigid", (320, 240), _photo("coins"), RIGID_OFF, writer="foxglove"),
        _case("retina-640-affine", "photo", "affine", (640, 480), _photo("retina"), AFFINE, writer="protobuf"),
        _case("cell-160-translation", "photo", "translation", (160, 120), _photo("cell"), TRANSLATION),
        _case("chelsea-1280-rigid", "photo", "rigid", (1280, 1024), _photo("chelsea"), RIGID, writer="foxglove"),
        _case("hubble-640-translation", "photo", "translation", (640, 480), _photo("hubble_deep_field"), TRANSLATION,
              writer="protobuf"),
        _case("cell-320-circle-pi", "photo", "translation", (320, 240), _photo("cell"), CIRCLE_PI),
        _case("coffee-640-circle-pi", "motion", "translation", (640, 480), _photo("coffee"), CIRCLE_PI, writer="foxglove"),
        # motions
        _case("text-320-circle-pi5", "motion", "translation", (320, 240), _photo("text"), CIRCLE_PI5, writer="protobuf"),
        _case("grass-320-sine-focus-drift", "motion", "translation", (320, 240), _photo("grass"), SINE,
              Conditions(blur=0.8, blur_end=2.5)),
        _case("astronaut-320-jump-60px", "motion", "translation", (320, 240), _photo("astronaut"), TRANSLATION,
              writer="foxglove"),
        _case("coffee-320-shear", "motion", "affine", (320, 240), _photo("coffee"), SHEAR, writer="protobuf"),
        # conditions
        _case("coffee-640-static-dirt-rigid", "condition", "rigid", (640, 480), _photo("coffee"), RIGID,
              Conditions(dirt=0.15)),
        _case("chelsea-320-flicker", "condition", "translation", (320, 240), _photo("chelsea"), TRANSLATION,
              Conditions(flicker=0.08), writer="foxglove"),
        _case("coins-640-gain-steps", "condition", "translation", (640, 480), _photo("coins"), TRANSLATION,
              Conditions(gain_steps=((1.6, 1.5), (3.6, 0.6))), writer="protobuf"),
        _case("astronaut-320-motion-blur", "condition", "translation", (320, 240), _photo("astronaut"),
              mo.translation(60.0, -30.0), Conditions(motion_blur=6)),
        _case("grass-320-low-light-circle-pi5", "condition", "translation", (320, 240), _photo("grass"), CIRCLE_PI5,
              Conditions(**LOW_LIGHT), writer="foxglove"),
        _case("retina-640-vignetting-12bit", "condition", "rigid", (640, 480), _photo("retina"), RIGID,
              Conditions(vignetting=0.7, gradient=0.4, bits=12), writer="protobuf"),
        _case("cell-640-12bit-affine", "condition", "affine", (640, 480), _photo("cell"), AFFINE, Conditions(bits=12)),
        # procedural scenes
        _case("beads-640-translation", "procedural", "translation", (640, 480),
              lambda s, r: sc.Beads.scattered(s, 40, seed=3), TRANSLATION, Conditions(vignetting=0.05, gradient=0.05, dust=0),
              writer="foxglove"),
        _case("beads-320-rigid-12bit", "procedural", "rigid", (320, 240),
              lambda s, r: sc.Beads.scattered(s, 25, seed=4), RIGID_OFF, Conditions(dust=0, bits=12), writer="protobuf"),
        _case("low-contrast-noise-320-shear", "procedural", "affine", (320, 240),
              lambda s, r: sc.noise_layer(s, r, 0.03, 4.0, seed=5), SHEAR),
        _case("low-contrast-noise-640-translation", "procedural", "translation", (640, 480),
              lambda s, r: sc.noise_layer(s, r, 0.02, 3.0, seed=6), TRANSLATION, writer="foxglove"),
        _case("crossed-grating-320-rotation-off-centre", "procedural", "rigid", (320, 240),
              lambda s, r: sc.Grating(14.0, 0.4, crossed=True), RIGID_OFF, writer="protobuf"),
        # tips from every border, both polarities
        _case("tip-top-dark", "tip", "translation", (320, 240), _tip("top"), TIP_X),
        _case("tip-bottom-dark-circle", "tip", "translation", (320, 240), _tip("bottom"), CIRCLE_PI, writer="foxglove"),
        _case("tip-right-bright", "tip", "translation", (320, 240), _tip("right", bright=True), TIP_X, writer="protobuf"),
        _case("tip-left-bright-features-tip", "tip", "translation", (320, 240), _tip("left", bright=True), TIP_X,
              features="tip"),
        _case("tip-upper-right-vignetted", "tip", "translation", (640, 480), _tip("upper-right"), TIP_X,
              Conditions(vignetting=0.6, gradient=0.45), writer="foxglove"),
        _case("tip-bottom-bright-640", "tip", "translation", (640, 480), _tip("bottom", bright=True), TIP_X,
              writer="protobuf"),
        _case("tip-over-static-background", "tip", "translation", (320, 240), _tip("left", background="grass"), TIP_X),
        # what the frames cannot tell
        _case("lens-cap-part-of-run", "unrecoverable", "translation", (320, 240), _photo("chelsea"), TRANSLATION,
              Conditions(lens_cap=(2.0, 3.2)), recoverable=False, why="the view is dark for 1.2 s"),
        _case("blank-field", "unrecoverable", "translation", (320, 240), lambda s, r: sc.Blank(), TRANSLATION,
              writer="foxglove", recoverable=False, why="nothing in view moves"),
        _case("grating-along-stripes", "unrecoverable", "translation", (320, 240), lambda s, r: sc.Grating(12.0, 0.0),
              mo.translation(0.0, 14.0), writer="protobuf", recoverable=False,
              why="the stripes run along the motion (the aperture problem)"),
        _case("slides-out-of-view", "unrecoverable", "translation", (320, 240), _photo("coins", pad=900),
              mo.translation(330.0, 0.0), recoverable=False, why="the sample leaves the field for most of the run"),
        _case("affine-of-one-spot", "unrecoverable", "affine", (320, 240),
              lambda s, r: sc.Beads(np.array([[170.0, 110.0]]), np.array([0.8]), sigma=2.5), AFFINE,
              Conditions(dust=0), writer="foxglove", recoverable=False, why="one point cannot give six parameters"),
    ]
    jump = next(i for i, x in enumerate(c) if x.name == "astronaut-320-jump-60px")
    c[jump] = replace(c[jump], motion=mo.with_jump(c[jump].motion, 2.0, 60.0, 0.0))
    return c


CASES: dict[str, Case] = {case.name: case for case in _cases()}


def select(patterns: list[str] | None, pool: list[Case] | None = None) -> list[Case]:
    """The cases of pool (default: the named cases) whose names contain any of the patterns (all without)."""
    pool = list(CASES.values()) if pool is None else pool
    if not patterns:
        return pool
    picked = [c for c in pool if any(p in c.name or p == c.group for p in patterns)]
    if not picked:
        raise ValueError(f"no case matches {patterns} (known: {', '.join(c.name for c in pool)})")
    return picked
