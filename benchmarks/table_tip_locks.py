"""How far the tip tracker's lock lands from the simulated tip's true apex, over randomized scenes.

    .venv/bin/python -m benchmarks.table_tip_locks [--locks 300] [--seed 1]

Each lock is one frame of the simulated camera's tip scene (drivers.sim.scenes.TipScene) with its
own dust layout and illumination (scene seed), size (320x240 or 640x480), blur, noise, tip pose
(position, and any yaw) and illumination drift phase. Two sets: `scene` (the scene's own dust)
and `speck` (plus one dust speck of the optics' kind, radius 1-4 px, 15-60 % dark, centred 0-6 px
from the apex: dust on the apex at the moment of lock). Printed per set, in px from the true
apex: the pixel-level apex (find_apex), the half-level crossing (half_level_apex, the blur pulls
it inside a rounded apex) and the lock's answer (subpixel_apex, the fitted model), as median,
90th and 99th percentile, max and counts over 0.5 and 2 px; then the worst locks, to look at.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from drivers.sim.camera import SimCameraSettings  # noqa: E402
from drivers.sim.scenes import TipScene  # noqa: E402
from estimator.trackers.apex import find_apex, half_level_apex, subpixel_apex  # noqa: E402

CALIBRATION = np.array([[2.0e6, 0.0, -100.0], [0.0, 2.0e6, -100.0]])  # 2 px/um, looking at (50, 50) um


def draw(rng: np.random.Generator) -> dict:
    """One randomized lock: camera settings, scene seed, pose, time and a speck near the apex."""
    w, h = (640, 480) if rng.random() < 0.3 else (320, 240)
    case = dict(w=w, h=h, blur=float(rng.choice([0.8, 1.2, 1.2, 1.6])), noise=float(rng.choice([1.0, 2.0, 2.0, 4.0])),
                seed=int(rng.integers(0, 10000)))
    x, y = rng.uniform(-0.3, 0.3) * w / 2e6, rng.uniform(-0.3, 0.3) * h / 2e6
    yaw = rng.uniform(-math.pi, math.pi) if rng.random() < 0.5 else rng.uniform(-0.4, 0.4)
    case["pose"] = (50e-6 + x, 50e-6 + y, 0.0, yaw)
    case["speck"] = (rng.uniform(0, 2 * math.pi), rng.uniform(0, 6), rng.uniform(1, 4), rng.uniform(0.15, 0.6))
    case["t"] = float(rng.uniform(0, 17))
    return case


def render(case: dict, speck: bool) -> tuple[np.ndarray, np.ndarray]:
    """The frame and the true apex (col, row)."""
    w, h = case["w"], case["h"]
    settings = SimCameraSettings(width=w, height=h, scene="tip", blur_sigma=case["blur"], noise_sigma=case["noise"])
    scene = TipScene(settings, CALIBRATION, ((w - 1) / 2, (h - 1) / 2), np.zeros((1, 2)), case["seed"])
    pose = np.array(case["pose"])
    truth = scene.truth_pixels(pose)[0]
    if speck:
        angle, dist, radius, depth = case["speck"]
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        cover = np.clip(radius + 0.5 - np.hypot(xx - (truth[0] + dist * math.cos(angle)),
                                                yy - (truth[1] + dist * math.sin(angle))), 0.0, 1.0)
        scene.field *= 1.0 - depth * cover
    cv2.setRNGSeed(case["seed"] + 3)
    return scene.render(pose, case["t"]), truth


def errors(img: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Distances (px) of the pixel-level apex, the half-level crossing and the lock's answer."""
    apex = find_apex(img)
    if apex is None:
        return math.inf, math.inf, math.inf
    half = half_level_apex(img.astype(float), apex)
    lock = subpixel_apex(img, apex)
    return (float(np.hypot(apex.col - truth[0], apex.row - truth[1])),
            math.inf if half is None else float(np.hypot(*(half[0] - truth))),
            float(np.hypot(*(np.array(lock) - truth))))


def summary(e: np.ndarray) -> str:
    fin = e[np.isfinite(e)]
    return (f"{np.median(fin):7.3f} {np.percentile(fin, 90):7.3f} {np.percentile(fin, 99):7.3f} {fin.max():7.3f} "
            f"{int(np.sum(e > 0.5)):6d} {int(np.sum(e > 2)):5d} {int(np.sum(~np.isfinite(e))):5d}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--locks", type=int, default=300, help="randomized locks per set")
    ap.add_argument("--seed", type=int, default=1, help="seed of the randomization")
    ap.add_argument("--worst", type=int, default=3, help="worst locks of each set to print")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    cases = [draw(rng) for _ in range(args.locks)]
    print(f"tip lock error, px from the true apex, {args.locks} randomized locks a set (seed {args.seed})")
    print(f"{'set':6s} {'answer':11s} {'median':>7s} {'p90':>7s} {'p99':>7s} {'max':>7s} {'>0.5px':>6s} {'>2px':>5s} {'none':>5s}")
    for name, speck in (("scene", False), ("speck", True)):
        table = np.array([errors(*render(c, speck)) for c in cases])
        for col, answer in enumerate(("pixel", "half-level", "lock")):
            print(f"{name:6s} {answer:11s} {summary(table[:, col])}")
        for i in np.argsort(-np.where(np.isfinite(table[:, 2]), table[:, 2], 1e9))[:args.worst]:
            c = cases[i]
            print(f"       worst: {table[i, 2]:.2f} px  {c['w']}x{c['h']} blur {c['blur']} noise {c['noise']} "
                  f"seed {c['seed']} pose {tuple(float(v) for v in c['pose'])} t {c['t']:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
