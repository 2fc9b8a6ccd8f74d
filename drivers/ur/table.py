"""A trajectory played on the controller's clock: rig's URScript table player and its register protocol.

Streaming speedl from the host every 2 ms cycle ties the arm to the host's timing: while the host
is descheduled the arm keeps the last velocity, and a busy PC (other programs on both cores)
leaves it 50 mrad behind a yaw ramp within a second. In table mode the whole trajectory goes to
the controller at start() as one URScript program, `rig_table`, sent to the script port (30003):
a table of setpoints every TABLE_STEP s, which the program interpolates on the controller's own
cycle and follows with speedl (the table's slope as feed-forward plus GAIN x the error against
get_actual_tcp_pose(), clamped), the law the streaming driver runs on the host. The host is no
longer in the loop; it holds a lease through RTDE registers (ur_rtde's RTDEIOInterface writes
inputs 18..22, RTDEReceiveInterface reads outputs 18..22):

    input_int_register_18   START: the program cycle at which the table's t = 0 (0: not yet)
    input_int_register_19   HORIZON: the last program cycle the host allows motion in; < 0: stop now
    output_int_register_18  the program's cycle counter (one per controller cycle from its start)
    output_int_register_19  the program's state (WAITING .. BEHIND below)

The host renews HORIZON to counter + LEASE every cycle it runs, so a host stall shorter than
LEASE costs the profile nothing, and a longer one (or the host's death) makes the program stop
the arm itself (stopl at STOP_DECEL) and report STARVED. The program also stops the arm when it
falls further behind than the following limits (BEHIND). Its end: DONE after the last row (stopl
at the trajectory's acceleration), STOPPED after a host stop. The program then ends and the
driver uploads ur_rtde's rtde_control again for move_to and the watchdog.

The table is part of the program text, so its size grows with the trajectory's duration
(MAX_ROWS rows: 64 s at 8 ms). The simulator (simulators.ur_sim.table_player) reads the program's
constants and table from this text and runs the same loop.
"""
from __future__ import annotations

import math

import numpy as np

from drivers.interfaces import StageError

PROGRAM = "rig_table"
SCRIPT_PORT = 30003  # the controller's real-time script port, which takes whole programs
TABLE_STEP = 0.008  # s between table rows; the program interpolates linearly in between
MAX_ROWS = 8000
LEASE = 0.5  # s of motion the host allows ahead of the program's counter
START_REGISTER, HORIZON_REGISTER = 18, 19  # input int registers (RTDEIOInterface's lower range)
COUNTER_REGISTER, STATE_REGISTER = 18, 19  # output int registers
WAITING, PLAYING, DONE, STOPPED, STARVED, BEHIND = 1, 2, 3, 4, 5, 6
FINISHED = frozenset({DONE, STOPPED, STARVED, BEHIND})
STATE_NAMES = {0: "not started", WAITING: "waiting for its start", PLAYING: "playing", DONE: "done",
               STOPPED: "stopped by the host", STARVED: "starved (the host stopped renewing its lease)",
               BEHIND: "stopped: the arm fell behind the table"}
RECEIVE_REGISTERS = [f"output_int_register_{COUNTER_REGISTER}", f"output_int_register_{STATE_REGISTER}"]


def sample_table(trajectory, origin: np.ndarray) -> np.ndarray:
    """Rows [x, y, z, yaw] every TABLE_STEP s over the trajectory, positions in the robot base frame."""
    duration = float(trajectory.duration)
    rows = int(math.ceil(duration / TABLE_STEP)) + 1
    if rows > MAX_ROWS:
        raise StageError(f"a {duration:g} s trajectory needs {rows} table rows, more than the {MAX_ROWS} the "
                         f"controller program holds; use mode=stream")
    t = np.minimum(np.arange(rows) * TABLE_STEP, duration)
    table = np.asarray(trajectory.position(t), dtype=float).copy()
    table[:, :3] += origin
    return table


def _number(value: float) -> str:
    return repr(float(value))


def program_text(table: np.ndarray, reference_rotvec, *, period: float, gain: float, correction: float,
                 yaw_correction: float, accel: float, max_speed: float, max_yaw_rate: float,
                 stop_decel: float, follow_limit: float, yaw_follow_limit: float) -> str:
    """The URScript program that plays `table` (rows [x, y, z, yaw]) on the controller's cycle."""
    rx, ry, rz = (_number(v) for v in reference_rotvec)
    rows = ",\n    ".join(f"p[{_number(x)}, {_number(y)}, {_number(z)}, {_number(yaw)}, 0.0, 0.0]"
                          for x, y, z, yaw in table)
    constants = {"DT": period, "STEP": TABLE_STEP, "GAIN": gain, "CORRECTION": correction,
                 "YAW_CORRECTION": yaw_correction, "ACCEL": accel, "MAX_SPEED": max_speed,
                 "MAX_YAW_RATE": max_yaw_rate, "STOP_DECEL": stop_decel, "FOLLOW_LIMIT": follow_limit,
                 "YAW_FOLLOW_LIMIT": yaw_follow_limit}
    lines = "\n".join(f"  {name} = {_number(value)}" for name, value in constants.items())
    return f"""def {PROGRAM}():
  # rig's table player (drivers/ur/table.py): plays the rows on the controller's cycle
{lines}
  ROWS = {len(table)}
  REFERENCE = p[0.0, 0.0, 0.0, {rx}, {ry}, {rz}]
  TABLE = [
    {rows}]
  def clamp(v, lim):
    if v > lim:
      return lim
    elif v < -lim:
      return -lim
    end
    return v
  end
  def finish(state, decel):
    write_output_integer_register({STATE_REGISTER}, state)
    stopl(decel)
  end
  k = 0
  write_output_integer_register({COUNTER_REGISTER}, k)
  write_output_integer_register({STATE_REGISTER}, {WAITING})
  start = read_input_integer_register({START_REGISTER})
  while start <= 0 or k < start:
    if read_input_integer_register({HORIZON_REGISTER}) < 0:
      write_output_integer_register({STATE_REGISTER}, {STOPPED})
      halt
    end
    sync()
    k = k + 1
    write_output_integer_register({COUNTER_REGISTER}, k)
    start = read_input_integer_register({START_REGISTER})
  end
  write_output_integer_register({STATE_REGISTER}, {PLAYING})
  while True:
    horizon = read_input_integer_register({HORIZON_REGISTER})
    if horizon < 0:
      finish({STOPPED}, STOP_DECEL)
      break
    end
    if k > horizon:
      finish({STARVED}, STOP_DECEL)
      break
    end
    x = (k - start) * DT / STEP
    i = floor(x)
    if i >= ROWS - 1:
      finish({DONE}, ACCEL)
      break
    end
    f = x - i
    a = TABLE[i]
    b = TABLE[i + 1]
    ref = p[a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f, a[2] + (b[2] - a[2]) * f, 0, 0, 0]
    yaw = a[3] + (b[3] - a[3]) * f
    here = get_actual_tcp_pose()
    want = pose_trans(p[0, 0, 0, 0, 0, yaw], REFERENCE)
    turn = pose_trans(p[0, 0, 0, here[3], here[4], here[5]], pose_inv(want))
    ex = ref[0] - here[0]
    ey = ref[1] - here[1]
    ez = ref[2] - here[2]
    eyaw = -turn[5]
    error = sqrt(ex * ex + ey * ey + ez * ez)
    if error > FOLLOW_LIMIT or norm(eyaw) > YAW_FOLLOW_LIMIT:
      finish({BEHIND}, STOP_DECEL)
      break
    end
    scale = 1.0
    if GAIN * error > CORRECTION:
      scale = CORRECTION / (GAIN * error)
    end
    vx = (b[0] - a[0]) / STEP + GAIN * ex * scale
    vy = (b[1] - a[1]) / STEP + GAIN * ey * scale
    vz = (b[2] - a[2]) / STEP + GAIN * ez * scale
    wz = clamp((b[3] - a[3]) / STEP + clamp(GAIN * eyaw, YAW_CORRECTION), MAX_YAW_RATE)
    speed = sqrt(vx * vx + vy * vy + vz * vz)
    if speed > MAX_SPEED:
      vx = vx * MAX_SPEED / speed
      vy = vy * MAX_SPEED / speed
      vz = vz * MAX_SPEED / speed
    end
    speedl([vx, vy, vz, 0, 0, wz], ACCEL, DT)
    k = k + 1
    write_output_integer_register({COUNTER_REGISTER}, k)
  end
end
"""
