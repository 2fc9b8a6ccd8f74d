"""Stage-triggered frames, the pure parts: observed trigger schedules, the UR output pulse plan and
its edge timing, the simulated UR controller's output edges, and the pylon camera's frame-to-edge
matching (missed triggers and lost frames)."""
import threading

import pytest

from drivers.trigger import TriggerSchedule
from drivers.ur.trigger import OutputTrigger
from simulators.ur_sim.controller import Controller

CYCLE = 0.002


def test_an_observed_schedule_waits_for_each_edge_and_ends_with_its_reason():
    s = TriggerSchedule(30.0)
    s.begin_observed(0.034)
    assert s.wait(0.0)
    with pytest.raises(TimeoutError):
        s.edge(0, 0.01)
    threading.Timer(0.05, s.add, args=(10.0, 0.0)).start()
    assert s.edge(0, 2.0) == (10.0, 0.0)  # waited for it
    s.add(10.036, 0.036)
    s.end(10.05, "ur:h: protective stop")
    s.add(10.07, 0.07)  # after the end: not an edge of the run
    assert s.edge(1) == (10.036, 0.036) and s.edge(2) is None
    assert s.failure == "ur:h: protective stop"
    assert s.describe()["edges"] == 2 and s.describe()["edge_times"] == "observed"


def run_pulses(trigger: OutputTrigger, offset: float, cycles: int, skip=()):
    """Drive the plan as the controller would: a level set in cycle c shows from cycle c + 1.
    skip: cycles whose packet is never read. Returns the (host, device) edges and their cycles."""
    out, level, edges, rising = False, False, [], []
    for c in range(1, cycles):
        stamp = c * CYCLE
        if level and not out:
            rising.append(c)
        out = level  # what this cycle outputs
        if c not in skip:
            edge = trigger.observe(stamp, int(out) << trigger.output, offset)
            if edge is not None:
                edges.append(edge)
        command = trigger.command(stamp + offset + 0.0005)  # the host sees the packet 0.5 ms later
        if command is not None:
            level = command
    return edges, rising


def test_ur_pulses_land_on_whole_cycles_and_each_edge_is_timed_on_the_controller_clock():
    trigger = OutputTrigger(3, CYCLE, 30.0)
    assert (trigger.cycles_per_frame, trigger.period) == (17, pytest.approx(0.034))
    offset = 100.0
    trigger.reset(offset + 0.1)
    edges, rising = run_pulses(trigger, offset, 400)
    assert [round((h - offset) / CYCLE) for h, _ in edges] == rising  # host time = the edge's cycle
    assert [round(d / CYCLE) for _, d in edges] == [c - rising[0] for c in rising]
    assert all(b - a == 17 for a, b in zip(rising, rising[1:]))
    assert trigger.inexact == trigger.late == 0


def test_an_edge_between_unread_packets_is_put_at_the_earliest_cycle_and_counted():
    trigger = OutputTrigger(0, CYCLE, 30.0)
    trigger.reset(0.1)
    edges, rising = run_pulses(trigger, 0.0, 200, skip=set(range(50, 60)) | set(range(100, 104)))
    assert trigger.inexact >= 1
    for (host, _), cycle in zip(edges, rising):
        assert cycle * CYCLE - CYCLE <= host <= cycle * CYCLE + 1e-9  # within the cycle before


def test_the_simulated_ur_reports_each_rising_output_edge_at_its_cycles_due_time():
    ctl = Controller("127.0.0.1", log=lambda msg: None)
    seen = []
    ctl.on_output_edge = lambda output, stamp, due: seen.append((output, round(stamp / CYCLE), due))
    for c, (mask, value) in enumerate([(0, 0), (0b100, 0b100), (0, 0), (0b100, 0), (0b101, 0b101)]):
        ctl.write_inputs(["standard_digital_output_mask", "standard_digital_output"], [mask, value])
        ctl.tick(50.0 + c * CYCLE)
    assert seen == [(2, 2, 50.0 + CYCLE), (0, 5, 50.0 + 4 * CYCLE), (2, 5, 50.0 + 4 * CYCLE)]
    assert ctl.output_getter("actual_digital_output_bits")() == 0b101


def test_pylon_frames_are_matched_to_edges_by_block_id_and_moved_on_past_missed_triggers():
    pytest.importorskip("pypylon")
    from drivers.pylon_camera import EdgeMatcher

    s = TriggerSchedule(20.0)
    s.begin(5.0, 0.05)
    m = EdgeMatcher(s)
    cam = 1234.5  # the camera's clock: any offset from the host's
    assert m.match(1, cam) == (0, 5.0)
    assert m.match(2, cam + 0.0503) == (1, 5.05)  # a little trigger jitter
    assert m.match(4, cam + 0.15) == (3, pytest.approx(5.15))  # a frame lost on the way: BlockID 3
    assert m.match(5, cam + 0.2498) == (5, pytest.approx(5.25))  # edge 4 never exposed: the stamps say so
    assert m.missed == 1
    assert m.match(6, None) == (6, pytest.approx(5.30))  # no stamp: the block counter alone
    s.end(5.32)
    assert m.match(7, cam + 0.35) is None  # after the trigger ended
