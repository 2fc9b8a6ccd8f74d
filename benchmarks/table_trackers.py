"""Accuracy table of the trackers: scene x model x tracker -> worst-parameter RMSE % and lag.

Each row runs a tracker and the SMO (rig's settings: tau_p = 0.1 s, ramp, gain from the tracked
speed) over frames of known motion (tests/helpers/known_motion.py): public-domain images at
640x480 raw and 320x240 JPEG under translation, rotation, rigid and affine (zoom + rotation)
motion, the simulated micrometer tip (the thesis's x translation and circle) and dark marks.
`auto` rows say what auto chose. Run: python -m benchmarks.table_trackers [--quick]
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from tests.helpers import known_motion as km  # noqa: E402

from estimator.trackers.state import UnsupportedModel  # noqa: E402


def chain(*args, **kw):
    """run_chain, or the refusal of a model the tracker cannot support (a row of the table too)."""
    try:
        return km.run_chain(*args, **kw)
    except UnsupportedModel as exc:
        return exc

TEXTURE_CASES = [  # (image, model) at 640x480 raw, then the same motions at 320x240 JPEG
    ("camera", "translation"), ("immunohistochemistry", "rotation"), ("brick", "rigid"), ("gravel_rig", "affine"),
]
JPEG_CASES = [("immunohistochemistry", "translation"), ("camera", "rotation"), ("brick", "rigid"), ("gravel_rig", "affine"),
              ("gravel_rig", "rigid"), ("brick", "affine")]


def theta_for(model: str, width: int) -> dict[str, float]:
    th = dict(km.MOTIONS[model])
    for k in ("b1", "b2"):
        if k in th:
            th[k] *= width / 640.0
    return th


def rows(quick: bool):
    t = km.times()
    for (image, model), (w, h, q) in [(c, (640, 480, 0)) for c in TEXTURE_CASES] + [(c, (320, 240, 85)) for c in JPEG_CASES]:
        theta = theta_for(model, w)
        frames = km.texture_frames(image, theta, km.Look(width=w, height=h, jpeg=q), t)
        scene = f"{image} {w}x{h}" + (f" JPEG{q}" if q else "")
        for tracker in (["auto"] if quick else ["auto", "texture", "marks"]):
            yield scene, model, tracker, chain(frames, tracker, model, theta)
    for kind in ("x", "circle"):
        frames, model, theta = km.tip_frames(kind, t)
        exp = None if kind == "x" else np.pi * km.circle_multiple(t)[:, None]
        for tracker in (["auto"] if quick else ["auto", "tip", "marks"]):
            yield f"tip {kind} 320x240", model, tracker, chain(frames, tracker, model, theta, exp=exp)
    marks = {"translation": np.array([[20.0, 10.0]]), "rigid": np.array([[30.0, 0.0], [-20.0, 22.0]])}
    for model, pts in marks.items():
        theta = km.MARK_MOTIONS[model]
        frames = km.mark_frames(model, theta, pts, t)
        for tracker in (["auto"] if quick else ["auto", "marks"]):
            yield f"marks x{len(pts)} 320x240", model, tracker, chain(frames, tracker, model, theta, n_points=len(pts))


def main() -> int:
    cv2.setNumThreads(1)
    quick = "--quick" in sys.argv
    print(f"{'scene':34s} {'model':11s} {'tracker':8s} {'ran':8s} {'worst RMSE %':>12s} {'lag ms':>7s}  lost frames")
    t0 = time.perf_counter()
    for scene, model, tracker, out in rows(quick):
        if isinstance(out, Exception):
            print(f"{scene:34s} {model:11s} {tracker:8s} refused: {out}", flush=True)
            continue
        lost = sum(s not in ("locked", "reacquired") for s in out.statuses)
        lag = "-" if out.lag_s is None else f"{1e3 * out.lag_s:.0f}"
        print(f"{scene:34s} {model:11s} {tracker:8s} {out.tracker:8s} {out.worst:12.3f} {lag:>7s}  {lost}", flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
