"""Whether a motion explains the frames: photometric residuals that need no truth.

A motion estimate predicts a frame from an earlier one: warp the earlier frame by the motion
integrated between them. A tracker locked on the wrong thing (dirt on the optics, a static
background) or a noisy estimate still passes every lock and timing check, but its prediction
leaves the frames unexplained. explained() scores hypotheses (the estimate, no motion, the
tracker's own points, an independent direct alignment) by their residuals, block by block, in
units of the noise floor of a frame difference, so the verdict can compare them.

Pure numpy/OpenCV; warps are 2x3 matrices in the reduced frames' pixels (column, row), mapping a
reference pixel to where it is in the later frame, as cv2.warpAffine's M.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from estimator.models import MotionModel
from estimator.trackers import warps

CHANGE_FACTOR = 4.0  # a block changed when its no-motion residual is over this many noise floors
EXPLAIN_FACTOR = 0.25  # ... and a hypothesis explains it below this share of that residual (or below CHANGE_FACTOR)
DISTINCT_FACTOR = 4.0  # two hypotheses tell a block apart when their residuals differ by this factor
MIN_SHIFT_PX = 0.75  # reduced px: pairs whose estimated motion moves the frame less tell no layer apart
BETTER_FACTOR = 0.8  # the alignment counts against the estimate where its residual is below this share
_LAPLACE = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], dtype=np.float32)
_ECC_MOTION = {"translation": cv2.MOTION_TRANSLATION, "euclidean": cv2.MOTION_EUCLIDEAN,
               "affine": cv2.MOTION_AFFINE}


def reduce(image: np.ndarray, factor: int) -> np.ndarray:
    """A grey float32 frame averaged over factor x factor pixels (the check runs on these)."""
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    gray = gray.astype(np.float32)
    if factor <= 1:
        return gray
    h, w = gray.shape
    return cv2.resize(gray, (w // factor, h // factor), interpolation=cv2.INTER_AREA)


def noise_sigma(image: np.ndarray) -> float:
    """The frame's noise (grey levels): Immerkaer's Laplacian-difference estimate, median-based so
    texture inflates it little."""
    response = cv2.filter2D(image, cv2.CV_32F, _LAPLACE)[1:-1:2, 1:-1:2]  # every other pixel: plenty
    return float(1.4826 * np.median(np.abs(response)) / 6.0)


def reduced_frame(factor: int) -> np.ndarray:
    """3x3 map from full-resolution pixels to the reduced frame's pixels (INTER_AREA's centres)."""
    s = 1.0 / factor
    return np.array([[s, 0.0, 0.5 * s - 0.5], [0.0, s, 0.5 * s - 0.5], [0.0, 0.0, 1.0]])


def plane_to_pixels(principal_point: tuple[float, float]) -> np.ndarray:
    """3x3 map from the image plane (y up, origin at the principal point) to pixels (row down)."""
    cx, cy = principal_point
    return np.array([[1.0, 0.0, cx], [0.0, -1.0, cy], [0.0, 0.0, 1.0]])


def predict(model: MotionModel, t: np.ndarray, theta: np.ndarray, points: np.ndarray, start: int,
            stop: int) -> np.ndarray:
    """Where points (M, 2, image plane) at frame `start` are at frame `stop` if they move with the
    estimated velocity field theta (N, k), each interval's field the mean of the two frames' that
    bound it (the trapezoid rule: an estimate is of the velocity at its frame's time, and holding it
    over the interval after it would put the motion half a frame late, a turn's pi/60 at pi rad/s
    and 30 frames/s); a last frame's field is held. By the exponential of the field's generator
    where the field is affine in the position, as every built-in model's is; by RK4 steps otherwise."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    bounds = np.nan_to_num(np.asarray(theta, dtype=float)[start:stop + 1])
    if len(bounds) and len(bounds) < stop - start + 1:
        bounds = np.vstack((bounds, np.repeat(bounds[-1:], stop - start + 1 - len(bounds), axis=0)))
    fields = 0.5 * (bounds[:-1] + bounds[1:])
    coef = np.einsum("mrk,nk->nmr", model.basis, fields)
    dt = np.diff(np.asarray(t, dtype=float)[start:stop + 1])
    if not np.any(coef[:, 3:]):
        lin, off = np.eye(2), np.zeros(2)
        for c, h in zip(coef.tolist(), dt.tolist()):
            (a, b), (e, f), (u, v) = _affine_step(c[1][0] * h, c[2][0] * h, c[1][1] * h, c[2][1] * h,
                                                  c[0][0] * h, c[0][1] * h)
            lin, off = np.array([[a, b], [e, f]]) @ lin, np.array([[a, b], [e, f]]) @ off + (u, v)
        return p @ lin.T + off
    p = p.copy()
    for th, h in zip(fields, dt):
        k1 = model.velocities(p, th)
        k2 = model.velocities(p + 0.5 * h * k1, th)
        k3 = model.velocities(p + 0.5 * h * k2, th)
        k4 = model.velocities(p + h * k3, th)
        p += h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p


def _affine_step(a11: float, a12: float, a21: float, a22: float, b1: float, b2: float):
    """exp of one frame's small affine generator [[A, b], [0, 0]] as ((A'), (b')): e^A and
    (sum A^k / (k + 1)!) b by their series in plain floats (a frame turns or strains little: 6
    terms leave a relative error of (|A| h)^7 / 7!, 2e-11 at 0.1 rad a frame)."""
    e11, e12, e21, e22 = 1.0, 0.0, 0.0, 1.0  # the sum of A^k / k!
    p11, p12, p21, p22 = 1.0, 0.0, 0.0, 1.0  # the sum of A^k / (k + 1)!
    t11, t12, t21, t22 = 1.0, 0.0, 0.0, 1.0  # A^k / k!
    for k in range(1, 7):
        t11, t12, t21, t22 = ((t11 * a11 + t12 * a21) / k, (t11 * a12 + t12 * a22) / k,
                              (t21 * a11 + t22 * a21) / k, (t21 * a12 + t22 * a22) / k)
        e11, e12, e21, e22 = e11 + t11, e12 + t12, e21 + t21, e22 + t22
        p11, p12, p21, p22 = p11 + t11 / (k + 1), p12 + t12 / (k + 1), p21 + t21 / (k + 1), p22 + t22 / (k + 1)
    return (e11, e12), (e21, e22), (p11 * b1 + p12 * b2, p21 * b1 + p22 * b2)


def warp_kind(model: str, n_points: int) -> str:
    """The frame warp (estimator.trackers.warps kind) points can pin down under a model: what the
    model's field does to the whole image where the points are many, a translation for one
    point (a point on a circle moves the image along it, it does not turn it)."""
    if n_points < 2 or model == "translation":
        return "translation"
    if model == "affine" and n_points >= 3:
        return "affine"
    return "euclidean"


def points_warp(kind: str, ref: np.ndarray, cur: np.ndarray) -> np.ndarray | None:
    """The image-plane 3x3 warp of that kind taking points ref to cur (M, 2 each; NaN: not found)."""
    ok = np.all(np.isfinite(ref), axis=1) & np.all(np.isfinite(cur), axis=1)
    if not ok.any() or (kind == "affine" and ok.sum() < 3):
        return None
    return warps.least_squares(kind, ref[ok], cur[ok])


def to_reduced(plane_warp: np.ndarray, principal_point: tuple[float, float], factor: int) -> np.ndarray:
    """An image-plane 3x3 warp as the 2x3 warp of the reduced frames' pixels."""
    to_pix = reduced_frame(factor) @ plane_to_pixels(principal_point)
    return (to_pix @ plane_warp @ np.linalg.inv(to_pix))[:2]


def align(ref: np.ndarray, frame: np.ndarray, start: np.ndarray, kind: str,
          mask: np.ndarray | None = None) -> np.ndarray | None:
    """An independent direct alignment (OpenCV's ECC) of ref onto frame with a warp kind's freedom
    (warp_kind), started at `start` (2x3), over ref's pixels where mask (uint8) is set: the warp,
    or None when it does not converge."""
    motion = _ECC_MOTION.get(kind)
    if motion is None:
        return None
    warp = np.asarray(start, dtype=np.float32).copy()
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 1e-3)
    try:
        _, warp = cv2.findTransformECC(ref, frame, warp, motion, criteria, mask, 3)
    except cv2.error:
        return None
    return warp.astype(float)  # ECC's warp takes ref pixels to where the frame has them, as ours


def block_residuals(ref: np.ndarray, frame: np.ndarray, warp: np.ndarray, block: int,
                    noise: float) -> tuple[np.ndarray, np.ndarray]:
    """(mean squared residual per block in noise floors of a frame difference, blocks valid) of
    frame against ref warped, after one gain and offset (flicker, exposure) fitted over the frame."""
    h, w = frame.shape
    pred = cv2.warpAffine(ref, np.asarray(warp, dtype=np.float64), (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))
    inside = np.isfinite(pred)  # a pixel any of whose four sources lies outside ref is NaN
    pred = np.where(inside, pred, 0.0).astype(np.float32)
    valid = inside.astype(np.float32)
    n = valid.sum()
    if n < 16:
        rows, cols = h // block, w // block
        return np.zeros((rows, cols)), np.zeros((rows, cols), dtype=bool)
    p, f = pred[inside], frame[inside]
    mp, mf = float(p.mean()), float(f.mean())
    var = float(np.mean((p - mp) ** 2))
    gain = float(np.mean((p - mp) * (f - mf))) / var if var > 1e-9 else 1.0
    offset = mf - gain * mp
    squared = (frame - gain * pred - offset) ** 2 * valid
    rows, cols = h // block, w // block
    crop = (slice(0, rows * block), slice(0, cols * block))
    energy = squared[crop].reshape(rows, block, cols, block).sum(axis=(1, 3))
    count = valid[crop].reshape(rows, block, cols, block).sum(axis=(1, 3))
    floor = max(2.0 * noise ** 2, 1e-6)
    return energy / np.maximum(count, 1.0) / floor, count >= 0.5 * block * block


def displacement_px(warp_a: np.ndarray, warp_b: np.ndarray, shape: tuple[int, int]) -> float:
    """RMS distance (px) between where two warps put the pixels of a frame (corners and centre)."""
    h, w = shape
    pts = np.array([[0, 0, 1], [w - 1, 0, 1], [0, h - 1, 1], [w - 1, h - 1, 1], [(w - 1) / 2, (h - 1) / 2, 1]])
    return float(np.sqrt(np.mean(np.sum((pts @ (np.asarray(warp_a) - np.asarray(warp_b)).T) ** 2, axis=1))))


@dataclass
class Explanation:
    """How well each hypothesis explains the sampled frame pairs.

    explained_pct: per hypothesis, % of the changed blocks (over every pair) it explains;
    residual: per hypothesis, the median over pairs of the mean block residual (noise floors);
    changed_pct: % of valid blocks that changed; static_pct: % of the blocks that tell the
    estimate from no motion apart where no motion explains them better (a layer that stays put);
    static_blocks: blocks static on most of the pairs that tell them apart; disagreement_pct: how
    far the estimate's warps are from the alignment's where the alignment explains the frames
    better, % of the alignment's displacement (the median over the pairs it moves); shift_px: the alignment's median displacement."""

    pairs: int
    changed_pct: float
    explained_pct: dict[str, float]
    residual: dict[str, float]
    static_pct: float
    static_blocks: np.ndarray
    disagreement_pct: float
    shift_px: float
    block: int
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"pairs": self.pairs, "changed_pct": self.changed_pct, "explained_pct": dict(self.explained_pct),
                "residual": dict(self.residual), "static_pct": self.static_pct,
                "disagreement_pct": self.disagreement_pct, "shift_px": self.shift_px}

    def share_on_static(self, pixels: np.ndarray) -> float:
        """% of the given reduced-frame pixel positions (M, 2) that lie on static blocks."""
        pts = np.asarray(pixels, dtype=float).reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if not len(pts) or not self.static_blocks.size:
            return 0.0
        rows, cols = self.static_blocks.shape
        c = np.clip((pts[:, 0] // self.block).astype(int), 0, cols - 1)
        r = np.clip((pts[:, 1] // self.block).astype(int), 0, rows - 1)
        return 100.0 * float(self.static_blocks[r, c].mean())


def explained(refs: list[np.ndarray], frames: list[np.ndarray], warps: dict[str, list[np.ndarray | None]],
              kind: str | None = None, block: int = 8) -> Explanation:
    """Score hypotheses on frame pairs (refs[i] -> frames[i], reduced float32 frames).

    warps: hypothesis name -> one 2x3 warp (or None: no opinion) per pair; "estimate" must be one
    of them, "none" (identity) is added. With a warp `kind` (warp_kind) an "aligned" hypothesis is
    added: ECC started at the estimate's warp, on the blocks off the
    static layer, so dirt on the optics does not hold it back."""
    identity = np.eye(2, 3)
    hyps = {"none": [identity] * len(refs), **warps}
    tally = _Tally(hyps)
    pairs = []
    for i, (ref, frame) in enumerate(zip(refs, frames)):
        noise = max(noise_sigma(ref), noise_sigma(frame), 0.5)
        maps = {name: block_residuals(ref, frame, ws[i], block, noise) for name, ws in hyps.items() if ws[i] is not None}
        if "estimate" in maps:
            moved = displacement_px(hyps["estimate"][i], identity, frame.shape) >= MIN_SHIFT_PX
            pairs.append((i, noise, maps, tally.add(maps, moved)))
    static_blocks = tally.static_votes > tally.moving_votes
    ratios, shifts = [], []
    if kind is not None:
        tally.hits["aligned"], tally.residuals["aligned"] = 0, []
        mask = None
        for i, noise, maps, (valid, change) in pairs:
            if mask is None:
                mask = _pixel_mask(~static_blocks, block, frames[i].shape)
            aligned = align(refs[i], frames[i], hyps["estimate"][i], kind, mask)
            if aligned is None:
                continue
            e, v = block_residuals(refs[i], frames[i], aligned, block, noise)
            tally.score("aligned", e, v, maps["none"][0], valid, change)
            shift = displacement_px(aligned, identity, frames[i].shape)
            shifts.append(shift)
            moving = valid & v & ~static_blocks
            if shift >= MIN_SHIFT_PX and moving.any():
                better = float(np.mean(e[moving])) < BETTER_FACTOR * float(np.mean(maps["estimate"][0][moving]))
                ratios.append(displacement_px(aligned, hyps["estimate"][i], frames[i].shape) / shift if better else 0.0)
    return Explanation(
        pairs=len(refs), changed_pct=100.0 * tally.changed / tally.valid if tally.valid else 0.0,
        explained_pct={name: 100.0 * n / tally.changed if tally.changed else 100.0 for name, n in tally.hits.items()},
        residual={name: float(np.nanmedian(v)) for name, v in tally.residuals.items() if np.isfinite(v).any()},
        static_pct=100.0 * tally.static / tally.distinct if tally.distinct else 0.0, static_blocks=static_blocks,
        disagreement_pct=100.0 * float(np.median(ratios)) if ratios else 0.0,
        shift_px=float(np.median(shifts)) if shifts else 0.0, block=block)


class _Tally:
    """Block counts over the pairs: changed, explained per hypothesis, static against moving."""

    def __init__(self, hyps: dict):
        self.changed = self.valid = self.static = self.distinct = 0
        self.hits = {name: 0 for name in hyps}
        self.residuals: dict[str, list[float]] = {name: [] for name in hyps}
        self.static_votes = self.moving_votes = np.zeros((0, 0))

    def score(self, name: str, e: np.ndarray, v: np.ndarray, e0: np.ndarray, valid: np.ndarray,
              change: np.ndarray) -> None:
        self.residuals[name].append(float(np.mean(e[valid])) if valid.any() else np.nan)
        self.hits[name] += int((change & v & ((e < CHANGE_FACTOR) | (e < EXPLAIN_FACTOR * e0))).sum())

    def add(self, maps: dict, moved: bool) -> tuple[np.ndarray, np.ndarray]:
        (e0, valid0), (est, valid_e) = maps["none"], maps["estimate"]
        if not self.static_votes.size:
            self.static_votes, self.moving_votes = np.zeros(e0.shape), np.zeros(e0.shape)
        valid = valid0 & valid_e
        change = valid & (e0 > CHANGE_FACTOR)
        self.changed += int(change.sum())
        self.valid += int(valid.sum())
        for name, (e, v) in maps.items():
            self.score(name, e, v, e0, valid, change)
        if moved:  # blocks the estimate and no motion tell apart: which of the two explains them
            tell = valid & ((e0 > DISTINCT_FACTOR * est) | (est > DISTINCT_FACTOR * e0)) & \
                ((e0 > CHANGE_FACTOR) | (est > CHANGE_FACTOR))
            still = tell & (e0 < est)
            self.static += int(still.sum())
            self.distinct += int(tell.sum())
            self.static_votes += still
            self.moving_votes += tell & ~still
        return valid, change


def _pixel_mask(blocks: np.ndarray, block: int, shape: tuple[int, int]) -> np.ndarray:
    """uint8 (h, w) mask, 1 on the pixels of the given blocks (edge pixels past the last block: 1)."""
    mask = np.ones(shape, np.uint8)
    rows, cols = blocks.shape
    mask[:rows * block, :cols * block] = np.kron(blocks.astype(np.uint8), np.ones((block, block), np.uint8))
    return mask
