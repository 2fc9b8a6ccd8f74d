"""`rig runs` on 1000 logs: the first indexing, then listing and a filtered query from the index.

    python -m benchmarks.bench_catalogue [N]

The logs are small synthetic rig logs written with rig's Recorder (metadata records as a run
writes them, 60 frames of /estimate and /expected, two tiny images), each with its own sample,
operator and speed. Targets: listing and a filtered query under 1 s once indexed, measured in
this process (Catalogue.refresh + select) and as the command a user types (`rig runs` in a fresh
process, start-up included). Baseline, measured in the same run: walking the folder and stat-ing
every log, the least any listing that notices changed files must do.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from drivers.interfaces import Frame  # noqa: E402
from rig.log.writer import Recorder  # noqa: E402
from rig.offline.catalogue import Catalogue, log_files, select  # noqa: E402

TARGET_S = 1.0
FRAMES = 60


def write_log(path: Path, i: int, rng: np.random.Generator) -> None:
    speed = (2.0, 4.0, 6.0)[i % 3]
    with Recorder(path, time_offset=1.8e9 + 3600.0 * i) as rec:
        rec.metadata("rig", {"version": "bench"})
        rec.metadata("protocol", {"name": "bench", "duration_s": FRAMES / 30.0, "transient_s": 0.1,
                                  "segments": [["move", 0.0, FRAMES / 30.0]]})
        rec.metadata("estimator", {"name": "smo", "model": "translation", "settings": {}, "features": {}})
        rec.metadata("run", {"profile_start_s": 0.2})
        rec.metadata("params", {"speed_um_s": speed})
        rec.metadata("user", {"sample": f"tip-{i % 10}", "operator": ("ada", "bob")[i % 2]})
        for k in range(FRAMES):
            t = 0.2 + k / 30.0
            if k < 2:
                rec.image(Frame(image=np.zeros((16, 16), np.uint8), t=t, seq=k))
            rec.estimate(t, k, "translation", "smo", {"b1": 2 * speed + 0.01 * rng.standard_normal(), "b2": 0.0})
            rec.expected(t, k, {"b1": 2 * speed, "b2": 0.0})


def timed(fn) -> tuple[float, object]:
    start = time.perf_counter()
    value = fn()
    return time.perf_counter() - start, value


def best_of(n: int, fn) -> tuple[float, object]:
    runs = [timed(fn) for _ in range(n)]
    return min(r[0] for r in runs), runs[-1][1]


def main() -> int:
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        write_s, _ = timed(lambda: [write_log(folder / f"run{i:04d}.mcap", i, rng) for i in range(n)])
        (folder / "damaged.mcap").write_bytes(b"not a log")
        print(f"wrote {n} logs + 1 damaged in {write_s:.1f} s ({write_s / n * 1e3:.1f} ms each)")

        walk_s, _ = best_of(5, lambda: [p.stat() for p in log_files(folder)])
        with Catalogue(folder) as catalogue:
            index_s, stats = timed(catalogue.refresh)
        print(f"first indexing: {index_s:.2f} s for {stats.read} logs ({index_s / stats.read * 1e3:.1f} ms per log)")

        def listing():
            with Catalogue(folder) as c:
                c.refresh()
                return select(c.entries())

        def query():
            with Catalogue(folder) as c:
                c.refresh()
                return select(c.entries(), ["sample=tip-3", "speed_um_s=4"], sort="-rmse.b1")

        list_s, listed = best_of(5, listing)
        query_s, found = best_of(5, query)
        assert len(listed) == n + 1 and sum(e.status == "unreadable" for e in listed) == 1
        assert found and all(e.user["sample"] == "tip-3" and e.params["speed_um_s"] == 4.0 for e in found)
        rig = [sys.executable, "-m", "rig.cli", "runs", str(folder), "--quiet"]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        cmd_s, _ = best_of(3, lambda: subprocess.run(rig, stdout=subprocess.DEVNULL, check=True, env=env))
        cmd_q, _ = best_of(3, lambda: subprocess.run(rig + ["--where", "sample=tip-3", "--where", "speed_um_s=4"],
                                                     stdout=subprocess.DEVNULL, check=True, env=env))
        print(f"baseline, walk + stat of {n + 1} logs: {walk_s * 1e3:.1f} ms")
        print(f"listing (in process):        {list_s * 1e3:7.1f} ms  = {list_s / walk_s:5.1f}x the walk, "
              f"{list_s / TARGET_S:.3f} of the {TARGET_S:g} s target")
        print(f"filtered query (in process): {query_s * 1e3:7.1f} ms  = {query_s / walk_s:5.1f}x the walk, "
              f"{query_s / TARGET_S:.3f} of the target ({len(found)} found)")
        print(f"`rig runs DIR` (a process):  {cmd_s * 1e3:7.1f} ms  = {cmd_s / TARGET_S:.3f} of the target")
        print(f"`rig runs DIR --where ...`:  {cmd_q * 1e3:7.1f} ms  = {cmd_q / TARGET_S:.3f} of the target")
        print(f"first indexing / listing: {index_s / list_s:.0f}x")
        ok = max(list_s, query_s, cmd_s, cmd_q) < TARGET_S
    print("PASS" if ok else "FAIL: over the 1 s target")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
