"""CPU the simulated UR controller's arm spends per 2 ms cycle with the TCP moving (speedL), vs at rest.

Run: python -m benchmarks.bench_ur_sim_cycle [--cycles N]

The simulator must keep real time beside rig on a shared host, so the arm's per-cycle cost (the
motion step plus the inverse kinematics that keeps joints and TCP consistent) is printed as CPU
time per cycle, as a fraction of the 2 ms cycle, and as a ratio to the same arm at rest (no IK),
measured in the same run. Target: moving <= 0.25 of the cycle. CPU time, not wall time: other
processes' load shows up in neither, though a busy core's shared caches still slow both.
The inverse kinematics alone (`kinematics.track`, one call per moving cycle) is printed too.
Numba's compiled kernels load when kinematics is imported, so no figure includes their compilation.
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from simulators.ur_sim import kinematics  # noqa: E402
from simulators.ur_sim.robot import Arm, SpeedL  # noqa: E402

PERIOD = 0.002


def cpu_per_cycle(arm: Arm, cycles: int) -> float:
    """Mean process CPU seconds of one Arm.step."""
    start = time.process_time()
    for _ in range(cycles):
        arm.step(PERIOD)
    return (time.process_time() - start) / cycles


def cpu_per_track(calls: int) -> float:
    """Mean process CPU seconds of one kinematics.track to a target one moving cycle away."""
    q = kinematics.HOME_Q
    p, r, _ = kinematics.forward(q)
    p_target = p + [2e-5, -1e-5, 4e-6]
    r_target = kinematics.rotvec_to_matrix([0.0, 0.0, 4e-5]) @ r
    start = time.process_time()
    for _ in range(calls):
        kinematics.track(q, p_target, r_target)
    return (time.process_time() - start) / calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=2000)
    args = parser.parse_args()
    resting = cpu_per_cycle(Arm(), args.cycles)
    arm = Arm()
    arm.start(SpeedL([0.01, -0.005, 0.002, 0.0, 0.0, 0.02], accel=1.0))
    moving = cpu_per_cycle(arm, args.cycles)
    if arm.fault is not None:
        raise SystemExit(f"the arm faulted during the benchmark: {arm.fault}")
    track = cpu_per_track(args.cycles)
    print(f"load average {os.getloadavg()[0]:.1f}")
    print(f"at rest: {resting * 1e6:8.1f} us CPU per cycle ({resting / PERIOD:.3f} of the 2 ms cycle)")
    print(f"moving:  {moving * 1e6:8.1f} us CPU per cycle ({moving / PERIOD:.3f} of the 2 ms cycle, "
          f"{moving / resting:.1f}x at rest; target <= 0.25 of the cycle)")
    print(f"track:   {track * 1e6:8.1f} us CPU per call  ({track / PERIOD:.3f} of the 2 ms cycle)")


if __name__ == "__main__":
    main()
