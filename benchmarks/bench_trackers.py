"""Tracker throughput at 640x480 on one core, against bare image decode measured in the same run.

    .venv/bin/python -m benchmarks.bench_trackers [--frames 120]

Frames are rendered first (the simulated camera's scenes, moving as in the thesis's x
translation), then each tracker runs over them (best of 3 passes, a fresh tracker each pass):
marks on the marks scene (and today's FeatureExtractor on the same frames, the baseline it must
not fall behind), tip on the tip scene, texture on the textured sample (translation and rigid
warps), auto on each. Baselines: decoding the same frames from JPEG (cv2.imdecode, what a foreign
log costs) and from raw mono8 bytes (rig's own logs). Targets: texture >= 200 frames/s, tip >= 600,
marks no slower than FeatureExtractor.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from drivers.sim.camera import SimCamera, SimCameraSettings  # noqa: E402
from drivers.sim.scenes import make_scene  # noqa: E402
from estimator.features import FeatureExtractor  # noqa: E402
from estimator.trackers.registry import make_tracker  # noqa: E402

W, H, FPS = 640, 480, 30.0
CAL = np.array([[2.0e6, 0.0, -100.0], [0.0, 2.0e6, -100.0]])
PP = ((W - 1) / 2, (H - 1) / 2)
TARGETS = {"texture": 200.0, "tip": 600.0}


def frames_of(scene: str, n: int) -> list[np.ndarray]:
    s = SimCameraSettings(width=W, height=H, scene=scene)
    markers = np.zeros((1, 2))
    cv2.setRNGSeed(1)
    poses = [np.array([50e-6 + 6e-6 * k / FPS, 50e-6, 0.0, 0.02 * k / FPS]) for k in range(n)]
    if scene == "marks":
        cam = SimCamera(None, None, CAL, PP, markers, s)
        return [cam.render(cam.marker_pixels(p)) for p in poses]
    sc = make_scene(scene, s, CAL, PP, markers)
    return [sc.render(p, k / FPS) for k, p in enumerate(poses)]


def rate(run, frames: list[np.ndarray], passes: int = 3) -> float:
    best = float("inf")
    for _ in range(passes):
        step = run()
        t0 = time.perf_counter()
        for img in frames:
            step(img)
        best = min(best, time.perf_counter() - t0)
    return len(frames) / best


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    cv2.setNumThreads(1)
    scenes = {name: frames_of(name, args.frames) for name in ("marks", "tip", "texture")}
    jpegs = [cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes() for f in scenes["texture"]]
    raws = [f.tobytes() for f in scenes["texture"]]
    jpeg_rate = rate(lambda: lambda b: cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_GRAYSCALE), jpegs)
    raw_rate = rate(lambda: lambda b: np.frombuffer(b, np.uint8).reshape(H, W).copy(), raws)
    print(f"{W}x{H}, one core, {args.frames} frames, best of 3")
    print(f"{'decode JPEG (baseline)':34s} {jpeg_rate:9.0f} frames/s")
    print(f"{'decode raw mono8':34s} {raw_rate:9.0f} frames/s")
    rows = [("FeatureExtractor (today)", "marks", lambda: FeatureExtractor().extract),
            ("marks", "marks", lambda: make_tracker("marks").extract),
            ("tip", "tip", lambda: make_tracker("tip", model="translation").extract),
            ("texture translation", "texture", lambda: make_tracker("texture", model="translation").extract),
            ("texture rigid", "texture", lambda: make_tracker("texture", model="rigid").extract),
            ("texture affine", "texture", lambda: make_tracker("texture", model="affine").extract),
            ("auto on marks", "marks", lambda: make_tracker("auto").extract),
            ("auto on tip", "tip", lambda: make_tracker("auto").extract),
            ("auto on texture", "texture", lambda: make_tracker("auto").extract)]
    got = {}
    print(f"{'tracker':34s} {'frames/s':>9s} {'x JPEG decode':>14s}  target")
    for label, scene, run in rows:
        r = got[label] = rate(run, scenes[scene])
        target = TARGETS.get(label.split()[0])
        verdict = "" if target is None else f">= {target:.0f}: {'ok' if r >= target else 'MISSED'} ({r / target:.2f}x)"
        if label == "marks":
            base = got["FeatureExtractor (today)"]
            verdict = f"FeatureExtractor {base:.0f}: {r / base:.2f}x"
        print(f"{label:34s} {r:9.0f} {r / jpeg_rate:14.2f}  {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
