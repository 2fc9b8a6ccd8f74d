"""Estimator and feature-extractor throughput on one core, against baselines measured in the same run.

    .venv/bin/python -m benchmarks.bench_estimator

Estimators (default settings): frames/s of update() on the rigid model with 2 points (a
counter-clockwise rotation at 30 fps), the SMO at its 200 sub-steps per frame against finite-difference least squares (the cheapest
honest estimator) and against the 3000 frames/s target. Features: ms/frame at 320x240 with two
dark markers, ROI centroid tracking against the thesis's full-frame blur + threshold + centroid.
The process is pinned to one core and numba is warmed up (compiled or loaded from cache) first.
"""
from __future__ import annotations

import os
import time

import cv2
import numpy as np


from estimator.features import FeatureExtractor  # noqa: E402
from estimator.registry import make_estimator  # noqa: E402

TARGET_FPS = 3000.0
FRAMES = 6000
CHUNK = 200
REPEATS = 3


def rotation_points(n: int, fps: float = 30.0) -> tuple[np.ndarray, list[np.ndarray]]:
    times = np.arange(n) / fps
    ang = 2.0 * times[:, None] + np.array([0.0, 2.2])[None, :]
    pts = np.stack([10 * np.cos(ang), 10 * np.sin(ang)], axis=2)
    return times, list(pts)


def frames_per_second(names: tuple[str, ...], times: np.ndarray, points: list[np.ndarray]) -> dict[str, float]:
    """Best chunk of CHUNK frames over REPEATS interleaved passes: robust to other load on the core."""
    best = {name: np.inf for name in names}
    for _ in range(REPEATS):
        for name in names:
            est = make_estimator(name, "rigid")
            for i in range(0, len(times) - CHUNK + 1, CHUNK):
                start = time.perf_counter()
                for t, p in zip(times[i:i + CHUNK], points[i:i + CHUNK]):
                    est.update(t, p)
                best[name] = min(best[name], time.perf_counter() - start)
    return {name: CHUNK / value for name, value in best.items()}


def rendered_frames(n: int, width: int = 320, height: int = 240) -> list[np.ndarray]:
    rng = np.random.default_rng(0)
    out = []
    for k in range(n):
        img = np.full((height, width), 215, np.uint8)
        for phase in (0.0, np.pi):
            a = 0.04 * k + phase
            centre = (int(round((159.5 + 30 * np.cos(a)) * 16)), int(round((119.5 - 30 * np.sin(a)) * 16)))
            cv2.circle(img, centre, 5 * 16, 40, -1, cv2.LINE_AA, shift=4)
        noisy = img + rng.normal(0, 2, img.shape)
        out.append(np.clip(noisy, 0, 255).astype(np.uint8))
    return out


def ms_per_frame(method: str, frames: list[np.ndarray], chunk: int = 50) -> float:
    best = np.inf
    for _ in range(REPEATS):
        fx = FeatureExtractor(method, n_markers=2)
        for i in range(0, len(frames) - chunk + 1, chunk):
            start = time.perf_counter()
            for img in frames[i:i + chunk]:
                fx.extract(img)
            best = min(best, time.perf_counter() - start)
    return best / chunk * 1e3


def main() -> None:
    core = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})
    times, points = rotation_points(FRAMES)
    names = ("smo", "fdls", "kalman", "stsmo")
    frames_per_second(names, times[:CHUNK], points[:CHUNK])  # warm-up: numba compile or cache load
    fps = frames_per_second(names, times, points)
    print(f"estimators, rigid model, 2 points, {FRAMES} frames, core {core}:")
    for name, value in fps.items():
        print(f"  {name:7s} {value:10.0f} frames/s  {1e6 / value:7.1f} us/frame")
    print(f"  smo (200 sub-steps) / fdls           = {fps['smo'] / fps['fdls']:.3f}")
    print(f"  smo / target {TARGET_FPS:.0f} frames/s        = {fps['smo'] / TARGET_FPS:.2f}"
          f"  ({'meets' if fps['smo'] >= TARGET_FPS else 'MISSES'} the target)")

    frames = rendered_frames(300)
    ms = {method: ms_per_frame(method, frames) for method in ("roi_centroid", "thesis")}
    print("features, 320x240, 2 markers:")
    for method, value in ms.items():
        print(f"  {method:12s} {value:7.3f} ms/frame  ({1e3 / value:6.0f} frames/s)")
    print(f"  roi_centroid / thesis (time)         = {ms['roi_centroid'] / ms['thesis']:.3f}"
          f"  (target <= 0.5 ms/frame: {'met' if ms['roi_centroid'] <= 0.5 else 'MISSED'})")


if __name__ == "__main__":
    main()
