"""Held-out cases of the foreign corpus: drawn at random from a seed, never used for tuning.

The named cases (simulators.foreign.cases) are what rig is tuned on, so a verdict right on them
proves little. These are fresh combinations of the same parts: a scene (the photographs of the
named cases and others none of them uses, beads, noise, a crossed grating, a tip from any border
in either polarity over a background or none), a frame size, a motion with random speeds,
directions and centres, one or two conditions of random strength, a writer and a model (the
motion's own or a richer one). A case is unrecoverable only by construction, as the named ones
are (a lens cap, a blank field, stripes along the motion, a sample sliding out of view, an affine
of one spot). Case i of seed s is drawn from its own generator, (s, i): the first cases of a
longer draw are a shorter draw's. Logs are cached under foreign-holdout-v<VERSION>/.
"""
from __future__ import annotations

import math
from dataclasses import fields, replace
from pathlib import Path
from typing import Callable

import numpy as np

from simulators.foreign import motions as mo
from simulators.foreign import scenes as sc
from simulators.foreign.cases import Case, _case, _photo, _tip
from simulators.foreign.conditions import Conditions
from simulators.foreign.writers import WRITERS

VERSION = 1  # bump whenever a draw changes for the same seed (the cache is keyed by it)

# the named cases' photographs and five that no named case uses (rig's own camera, moon, brick,
# gravel and immunohistochemistry are left out, as in the named cases)
PHOTOS = ("astronaut", "coins", "retina", "cell", "chelsea", "hubble_deep_field", "coffee", "text", "grass",
          "rocket", "page", "clock", "microaneurysms", "shepp_logan_phantom")
SIZES = ((160, 120), (320, 240), (480, 360), (640, 480), (800, 600), (1280, 1024))
SIZE_WEIGHTS = (0.15, 0.35, 0.15, 0.2, 0.1, 0.05)  # small frames oftener: a draw of 40 stays under an hour
UNRECOVERABLE = 0.15  # of the cases
RICHER = 0.3  # of the cases whose scene takes more than a translation: a richer model than the motion's
SLIDE_PAD = 2.0  # a sliding sample's margin of floor, in its own largest sides: no reflected copy shows


def cache_folder(root: Path) -> Path:
    return Path(root) / f"foreign-holdout-v{VERSION}"


def _direction(rng: np.random.Generator) -> np.ndarray:
    a = rng.uniform(0.0, 2 * math.pi)
    return np.array([math.cos(a), math.sin(a)])


def _sign(rng: np.random.Generator) -> float:
    return float(rng.choice((-1.0, 1.0)))


def _named(motion: mo.Motion, name: str) -> mo.Motion:
    return replace(motion, name=name)


# ---- motions at 640 px wide (their translations scale with the frame, as the named cases') ------

def _translation(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    b = rng.uniform(4.0, 40.0) * _direction(rng)
    return _named(mo.translation(*b), f"translation ({b[0]:.1f}, {b[1]:.1f}) px/s at 640 px"), "translation"


def _circle(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    r, w = rng.uniform(8.0, 30.0), rng.uniform(math.pi / 5, math.pi)
    return _named(mo.circle(r, w), f"circle r {r:.1f} px at 640 px, {w / math.pi:.2f} pi rad/s"), "translation"


def _sine(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    amp, hz = rng.uniform(10.0, 40.0), rng.uniform(0.3, 1.0)
    return _named(mo.sine_velocity(amp, hz), f"sine velocity {amp:.1f} px/s at 640 px, {hz:.2f} Hz"), "translation"


def _rotation_off_centre(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    w, c = _sign(rng) * rng.uniform(0.04, 0.2), (rng.uniform(-300.0, 300.0), rng.uniform(-220.0, 220.0))
    return (_named(mo.rotation_about(w, c), f"rotation {w:.3f} rad/s about ({c[0]:.0f}, {c[1]:.0f}) px at 640 px"),
            "rigid")


def _rigid(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    w, b = _sign(rng) * rng.uniform(0.03, 0.15), rng.uniform(4.0, 20.0) * _direction(rng)
    return (_named(mo.piecewise("rigid", (0, -w, w, 0), tuple(b)), f"rigid {w:.3f} rad/s + ({b[0]:.1f}, {b[1]:.1f}) px/s"),
            "rigid")


def _shear(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    s, b = _sign(rng) * rng.uniform(0.02, 0.08), rng.uniform(4.0, 15.0) * _direction(rng)
    a = (0.0, s, 0.0, 0.0) if rng.random() < 0.5 else (0.0, 0.0, s, 0.0)
    return (_named(mo.affine(a, tuple(b)), f"shear ({', '.join(f'{x:.3f}' for x in a)}) /s + ({b[0]:.1f}, {b[1]:.1f}) px/s"),
            "affine")


def _affine(rng: np.random.Generator) -> tuple[mo.Motion, str]:
    a, b = tuple(rng.uniform(-0.08, 0.08, 4)), rng.uniform(4.0, 15.0) * _direction(rng)
    return (_named(mo.affine(a, tuple(b)), f"affine ({', '.join(f'{x:.3f}' for x in a)}) /s + "
                   f"({b[0]:.1f}, {b[1]:.1f}) px/s"), "affine")


MOTIONS: dict[str, Callable[[np.random.Generator], tuple[mo.Motion, str]]] = {
    "translation": _translation, "circle": _circle, "sine": _sine, "rotation-off-centre": _rotation_off_centre,
    "rigid": _rigid, "shear": _shear, "affine": _affine, "jump": _translation,  # jump: a translation, then a jump
}
STEADY = ("translation", "circle", "sine")  # what a tip (whose tracker is a translation's) and a lens cap are given
RICHER_THAN = {"translation": ("rigid", "affine"), "rigid": ("affine",), "affine": ()}


def _jump(rng: np.random.Generator, motion: mo.Motion) -> mo.Motion:
    """An instantaneous plane translation of 20-60 px (at any size, as the named jump) mid-run."""
    at, d = rng.uniform(1.0, 2.8), rng.uniform(20.0, 60.0) * _direction(rng)
    return replace(mo.with_jump(motion, at, *d), name=f"{motion.name} + jump ({d[0]:.0f}, {d[1]:.0f}) px at {at:.2f} s")


# ---- conditions ------------------------------------------------------------------------------

def _gain_steps(rng: np.random.Generator) -> dict:
    times = np.sort(rng.uniform(1.0, 4.5, int(rng.integers(1, 3))))
    return dict(gain_steps=tuple((float(t), float(rng.uniform(0.5, 1.7))) for t in times))


CONDITIONS: dict[str, Callable[[np.random.Generator], dict]] = {
    "flicker": lambda rng: dict(flicker=rng.uniform(0.02, 0.10)),
    "gain-steps": _gain_steps,
    "focus-drift": lambda rng: dict(blur=rng.uniform(0.6, 1.2), blur_end=rng.uniform(1.5, 3.0)),
    "motion-blur": lambda rng: dict(motion_blur=int(rng.integers(3, 9)), exposure=rng.uniform(0.5, 1.0)),
    "low-light": lambda rng: dict(level=rng.uniform(0.1, 0.25), electrons_per_level=rng.uniform(2.0, 6.0),
                                  read_noise=rng.uniform(2.0, 4.0)),
    "vignetting": lambda rng: dict(vignetting=rng.uniform(0.3, 0.7), gradient=rng.uniform(0.2, 0.45)),
    "static-dirt": lambda rng: dict(dirt=rng.uniform(0.05, 0.2)),
    "12bit": lambda rng: dict(bits=12),
}


def _conditions(rng: np.random.Generator, base: dict) -> tuple[Conditions, list[str]]:
    names = list(rng.choice(sorted(CONDITIONS), size=int(rng.integers(1, 3)), replace=False))
    kw = dict(base, seed=int(rng.integers(0, 2**31)))
    for n in names:
        kw.update({k: (float(v) if isinstance(v, np.floating) else v) for k, v in CONDITIONS[n](rng).items()})
    return Conditions(**kw), names


def describe(case: Case) -> str:
    """One line of what was drawn: the motion with its figures and the conditions off their defaults."""
    default = Conditions()
    off = [f"{f.name}={_short(getattr(case.conditions, f.name))}" for f in fields(Conditions)
           if getattr(case.conditions, f.name) != getattr(default, f.name) and f.name != "seed"]
    return (f"{case.name}: {case.size[0]}x{case.size[1]}, {case.motion.name}, model {case.model}, {case.writer}; "
            + (", ".join(off) or "default optics") + (f"; unrecoverable: {case.why}" if not case.recoverable else ""))


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, tuple):
        return "(" + ", ".join(_short(x) for x in v) + ")"
    return str(v)


# ---- the draw --------------------------------------------------------------------------------

def _size(rng: np.random.Generator) -> tuple[int, int]:
    return SIZES[int(rng.choice(len(SIZES), p=SIZE_WEIGHTS))]


def _recoverable(rng: np.random.Generator, prefix: str, size: tuple[int, int], writer: str) -> Case:
    kind = str(rng.choice(("photo", "photo", "photo", "beads", "noise", "grating", "tip")))
    base: dict = {}
    if kind == "tip":
        border, bright = str(rng.choice(sorted(sc.BORDERS))), bool(rng.random() < 0.5)
        background = None if bright or rng.random() < 0.5 else str(rng.choice(PHOTOS))
        layer = _tip(border, bright, background)
        scene = f"tip-{border}-{'bright' if bright else 'dark'}" + (f"-over-{background}" if background else "")
        motion_kind = str(rng.choice(STEADY))
    else:
        motion_kind = str(rng.choice(sorted(MOTIONS)))
        if kind == "photo":
            scene = str(rng.choice(PHOTOS))
            layer = _photo(scene)
        elif kind == "beads":
            count, seed, sigma = int(rng.integers(15, 61)), int(rng.integers(0, 2**31)), float(rng.uniform(1.2, 2.5))
            layer = lambda s, r: sc.Beads.scattered(s, count, seed=seed, sigma=sigma)  # noqa: E731
            scene, base = f"beads{count}", dict(dust=0)
        elif kind == "noise":
            contrast, smooth, seed = float(rng.uniform(0.02, 0.08)), float(rng.uniform(2.0, 6.0)), int(rng.integers(0, 2**31))
            layer = lambda s, r: sc.noise_layer(s, r, contrast, smooth, seed=seed)  # noqa: E731
            scene = f"noise-{contrast:.2f}"
        else:
            period, angle = float(rng.uniform(10.0, 24.0)), float(rng.uniform(0.0, math.pi))
            layer = lambda s, r: sc.Grating(period, angle, crossed=True)  # noqa: E731
            scene = f"crossed-grating-{period:.0f}px"
            if motion_kind == "jump":  # a jump across a periodic pattern is aliased: not recoverable by construction
                motion_kind = "translation"
    motion, model = MOTIONS[motion_kind](rng)
    if kind != "tip" and RICHER_THAN[model] and rng.random() < RICHER:
        model = str(rng.choice(RICHER_THAN[model]))
    conditions, cond_names = _conditions(rng, base)
    name = f"{prefix}-{scene}-{size[0]}-{motion_kind}-{'+'.join(cond_names)}"
    case = _case(name, "tip" if kind == "tip" else ("photo" if kind == "photo" else "procedural"), model, size, layer,
                 motion, conditions, writer=writer)
    if motion_kind == "jump":
        case = replace(case, motion=_jump(rng, case.motion))
    return case


def _slide(rng: np.random.Generator, size: tuple[int, int]) -> tuple[Callable, mo.Motion, str]:
    """A photograph on a wide margin of floor moving far enough that the view leaves it: the
    speed (at this size) takes the frame 1.3-1.6x the distance at which no sample pixel is left in view."""
    w, h = size
    name = str(rng.choice(PHOTOS))
    pad = int(SLIDE_PAD * max(sc.photo(name).shape))
    layer = _photo(name, pad=pad)
    warped = layer(size, 0.0)
    sh, sw = (n - 2 * pad for n in warped.sample.shape)
    d = _direction(rng)
    leave = min(((warped.zoom * sw + w) / 2) / abs(d[0]) if abs(d[0]) > 1e-9 else math.inf,
                ((warped.zoom * sh + h) / 2) / abs(d[1]) if abs(d[1]) > 1e-9 else math.inf)
    speed = rng.uniform(1.3, 1.6) * leave / mo.ON
    b = speed * d
    motion = _named(mo.translation(*b), f"translation ({b[0]:.0f}, {b[1]:.0f}) px/s at {w} px")
    return layer, motion, f"{name}-slides-out"


def _unrecoverable(rng: np.random.Generator, prefix: str, size: tuple[int, int], writer: str) -> Case:
    kind = str(rng.choice(("lens-cap", "blank", "along-stripes", "slides-out", "one-spot")))
    conditions, model = Conditions(seed=int(rng.integers(0, 2**31))), "translation"
    if kind == "lens-cap":
        scene = str(rng.choice(PHOTOS))
        layer, (motion, model) = _photo(scene), MOTIONS[str(rng.choice(STEADY))](rng)
        t0, dark = rng.uniform(1.0, 3.3), rng.uniform(1.0, 1.5)
        conditions, why = replace(conditions, lens_cap=(float(t0), float(t0 + dark))), f"the view is dark for {dark:.1f} s"
    elif kind == "blank":
        level = float(rng.uniform(0.3, 0.8))
        layer, (motion, _), scene, why = (lambda s, r: sc.Blank(level)), _translation(rng), "blank", "nothing in view moves"
    elif kind == "along-stripes":
        period, angle = float(rng.uniform(8.0, 20.0)), float(rng.uniform(0.0, math.pi))
        layer = lambda s, r: sc.Grating(period, angle)  # noqa: E731
        b = rng.uniform(8.0, 30.0) * np.array([math.sin(angle), math.cos(angle)])  # plane (y up) along the stripes
        motion = _named(mo.translation(*b), f"translation ({b[0]:.1f}, {b[1]:.1f}) px/s at 640 px along the stripes")
        scene, why = f"grating-{period:.0f}px-along-stripes", "the stripes run along the motion (the aperture problem)"
    elif kind == "slides-out":
        layer, motion, scene = _slide(rng, size)
        why = "the sample leaves the field for part of the run"
        motion = mo.scaled(motion, 640.0 / size[0])  # _case scales it back to this size
    else:
        w, h = size
        spot = np.array([[rng.uniform(0.35, 0.65) * w, rng.uniform(0.35, 0.65) * h]])
        peak, sigma = float(rng.uniform(0.5, 0.9)), float(rng.uniform(2.0, 3.5))
        layer = lambda s, r: sc.Beads(spot, np.array([peak]), sigma=sigma)  # noqa: E731
        motion, model = _affine(rng) if rng.random() < 0.5 else _rotation_off_centre(rng)
        model = "affine"
        conditions = replace(conditions, dust=0)
        scene, why = "one-spot", "one point cannot give six parameters"
    name = f"{prefix}-{scene}-{size[0]}" + ("" if kind in scene else f"-{kind}")
    return _case(name, "unrecoverable", model, size, layer, motion, conditions,
                 writer=writer, recoverable=False, why=why)


def draw_one(seed: int, index: int) -> Case:
    """Case `index` of seed `seed`: the same case whatever else is drawn."""
    rng = np.random.default_rng([VERSION, seed, index])
    size, writer = _size(rng), str(rng.choice(sorted(WRITERS)))
    prefix = f"h{seed}-{index:02d}"
    if rng.random() < UNRECOVERABLE:
        return _unrecoverable(rng, prefix, size, writer)
    return _recoverable(rng, prefix, size, writer)


def draw(seed: int, count: int) -> list[Case]:
    """`count` held-out cases of seed `seed`."""
    return [draw_one(seed, i) for i in range(count)]
