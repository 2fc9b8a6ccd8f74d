"""Scoring of the foreign corpus (simulators.foreign): each case through rig's public path
(`rig analyze LOG --json --csv` with the case's --scale, --center, --model and, where the case
asks, --features; everything else default) and through the three OpenCV methods of
simulators.foreign.peers, all scored one way by rig's own metrics (rig.core.metrics): worst
parameter RMSE % of its unit group's peak, outside TRANSIENT s after the start and each change.
Shared by tests/offline/test_unseen_scenes.py and benchmarks/table_unseen_scenes.py."""
from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rig.log.tables import param_column

from rig.cli.main import main
from rig.core.metrics import compare, transient_mask
from simulators.foreign.cases import TRANSIENT, Case
from simulators.foreign.corpus import log_for
from simulators.foreign.peers import PEERS
from simulators.foreign.writers import read_frames

SCALE = 1e6  # px per m the corpus's logs are analysed with (1 px = 1 um)
CLOSE = 2.0  # % worst RMSE a recoverable case must reach
WRONG = 5.0  # % above which an exit 0 is a confident wrong answer
PEER_MARGIN = 1.5  # rig within this factor of the best OpenCV method


@dataclass
class RigResult:
    tracker: str
    worst: float  # % (nan: no estimate)
    exit: int
    verdict: str  # "trustworthy" or the reason codes
    lag_s: float | None
    params_pct: dict[str, float] = field(default_factory=dict)
    error: str = ""  # what rig printed on stderr when it refused (exit 2)


@dataclass
class Scored:
    case: Case
    rig: RigResult
    peers: dict[str, float]  # method -> worst %
    variant: RigResult | None = None  # rig with other arguments (e.g. --smooth fit) on the same log

    @property
    def best_peer(self) -> tuple[str, float]:
        finite = {k: v for k, v in self.peers.items() if math.isfinite(v)}
        return min(finite.items(), key=lambda kv: kv[1]) if finite else ("-", math.nan)

    @property
    def confident_wrong(self) -> bool:
        """exit 0 with a worst error above WRONG % (or no estimate at all)."""
        return self.rig.exit == 0 and not self.rig.worst <= WRONG

    @property
    def false_alarm(self) -> bool:
        """exit 3 on a recoverable case whose answer was within CLOSE %: doubt where none was due."""
        return self.case.recoverable and self.rig.exit == 3 and self.close

    @property
    def close(self) -> bool:
        return self.rig.worst <= CLOSE

    @property
    def near_best_peer(self) -> bool:
        best = self.best_peer[1]
        return not math.isfinite(best) or self.rig.worst <= PEER_MARGIN * best


def score(case: Case, t: np.ndarray, estimated: np.ndarray) -> dict[str, float]:
    """param -> RMSE % of its group's peak (rig.core.metrics.compare) outside the transients;
    a parameter with no finite estimate counts as infinitely wrong."""
    truth = case.truth()
    keep = transient_mask(t, [0.0, *case.motion.changes], TRANSIENT)
    metrics = compare(t, truth, estimated, case.params, keep)
    out = {}
    for j, p in enumerate(case.params):
        pct = metrics[p]["rmse_pct"]
        out[p] = math.inf if not np.isfinite(estimated[keep, j]).any() else (0.0 if pct is None else pct)
    return out


def worst(pct: dict[str, float]) -> float:
    return max(pct.values()) if pct else math.nan


def lag(case: Case, t: np.ndarray, estimated: np.ndarray) -> float | None:
    """The largest lag (s) of the moving parameters (rig.core.metrics)."""
    truth = case.truth()
    keep = transient_mask(t, [0.0, *case.motion.changes], TRANSIENT)
    lags = [m["lag_s"] for m in compare(t, truth, estimated, case.params, keep).values() if m["lag_s"] is not None]
    return max(lags) if lags else None


def rig_args(case: Case, path: Path, csv_path: Path, extra: tuple[str, ...] = ()) -> list[str]:
    cx, cy = case.centre
    args = ["analyze", str(path), "--json", "--csv", str(csv_path), "--scale", f"{SCALE:g}", "--center",
            f"{cx},{cy}", "--model", case.model, "--jobs", "1", "--quiet"]
    return args + (["--features", case.features] if case.features else []) + list(extra)


def run_rig(case: Case, path: Path, workdir: Path, extra: tuple[str, ...] = ()) -> RigResult:
    """`rig analyze` on the case's log in this process (with extra arguments beside the case's),
    scored against the case's truth."""
    csv_path = workdir / f"{case.name}.csv"
    csv_path.unlink(missing_ok=True)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(rig_args(case, path, csv_path, extra))
    if code not in (0, 3) or not csv_path.exists():
        return RigResult(case.features or "-", math.nan, code, "refused", None, error=err.getvalue().strip())
    report = json.loads(out.getvalue())
    chosen = next((m.group(1) for note in report["notes"] for m in [re.search(r"tracker auto chose (\w+)", note)] if m),
                  case.features or "auto")
    reasons = report["verdict"]["reasons"] if report.get("verdict") else []
    verdict = "trustworthy" if report.get("verdict", {}).get("trustworthy") else ",".join(r["code"] for r in reasons)
    with open(csv_path) as f:
        rows = list(csv.reader(f))
    cols = [rows[0].index(param_column(p)) for p in case.params]
    t = np.array([float(r[0]) for r in rows[1:]])
    est = np.array([[float(r[c]) if r[c] else np.nan for c in cols] for r in rows[1:]])
    t = t - t[0]
    if len(t) != case.frames:
        raise AssertionError(f"{case.name}: rig analysed {len(t)} of {case.frames} frames")
    pct = score(case, t, est)
    return RigResult(chosen, worst(pct), code, verdict, lag(case, t, est), pct)


def run_peers(case: Case, path: Path) -> dict[str, float]:
    """Worst % of each OpenCV method on the frames as a third-party reader gets them from the log."""
    frames = read_frames(path)
    return {name: worst(score(case, case.times, method(frames, case.times, case.model)))
            for name, method in PEERS.items()}


def score_case(case: Case, cache: Path, workdir: Path, peers: bool = True, folder: Path | None = None,
               variant: tuple[str, ...] = ()) -> Scored:
    """folder: the cache folder itself (simulators.foreign.holdout's), instead of cache's named-case one;
    variant: rig's arguments for a second analysis of the same log, scored beside the defaults."""
    path = log_for(case, cache, folder)
    return Scored(case, run_rig(case, path, workdir), run_peers(case, path) if peers else {},
                  run_rig(case, path, workdir, variant) if variant else None)


