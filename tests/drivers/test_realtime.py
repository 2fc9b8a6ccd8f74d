"""Counting the cycles a real-time loop missed, for the messages that name a starved host."""
from __future__ import annotations

from drivers.realtime import CycleOverruns


def test_late_cycles_are_counted_as_the_periods_that_passed():
    overruns = CycleOverruns(0.002)
    for gap in (0.002, 0.002, 0.0021, 0.010, 0.002):
        overruns.add(gap)
    assert (overruns.cycles, overruns.late, overruns.missed) == (5, 1, 4)
    assert overruns.line() == ("the host missed 4 of 9 2 ms cycles, longest gap 10 ms: other programs were "
                               "using the CPU")


def test_a_stall_inside_the_cycle_under_way_is_named_without_being_counted_twice():
    """A message raised inside a cycle the host stopped (SIGSTOP, a starved thread) must name that
    stall, though the loop only adds the gap when the next cycle starts."""
    overruns = CycleOverruns(0.002)
    overruns.add(0.002)
    assert overruns.line() == "" and overruns.line(running=0.001) == ""
    assert overruns.line(running=1.2).startswith("the host missed 599 of 601 2 ms cycles, longest gap 1200 ms")
    assert overruns.late == 0 and overruns.cycles == 1  # asking did not count it
