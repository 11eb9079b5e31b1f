#!/usr/bin/env python3
"""Foreign controllers that misbehave, for the acceptance tests (real processes on the wire):

  --mode silent      opens the services and never answers;
  --mode wrong-tick  answers every state with the tick before it (stale, never applied);
  --mode die         answers with a PD torque, then kills itself with SIGKILL at tick --at.
"""

import argparse
import ctypes
import os
import signal
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tsm_wire import STATE_LAST, TICK_NONE, Controller  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--name", required=True)
    p.add_argument("--dof", type=int, default=2)
    p.add_argument("--mode", choices=["silent", "wrong-tick", "die"], required=True)
    p.add_argument("--at", type=int, default=100)
    p.add_argument("--max-s", type=float, default=30.0, help="give up after this long")
    a = p.parse_args()
    c = Controller(a.name, dof=a.dof)
    end = time.monotonic() + a.max_s
    while time.monotonic() < end:
        sample = c.state_sub.receive()
        if sample is None:
            time.sleep(20e-6)
            continue
        s = c.State.from_buffer_copy(sample.payload().contents)
        sample.delete()
        if s.tick == TICK_NONE:
            break
        if a.mode == "die" and s.tick >= a.at:
            os.kill(os.getpid(), signal.SIGKILL)
        if a.mode != "silent":
            tick = s.tick - 1 if a.mode == "wrong-tick" and s.tick > 0 else s.tick
            if a.mode == "wrong-tick" and s.tick == 0:
                tick = 10**9
            u = [400.0 * (s.qr[i] - s.q[i]) + 40.0 * (s.qdr[i] - s.qd[i]) for i in range(a.dof)]
            c.torque_pub.send_copy(c.Torque(tick=tick, state_seq=s.seq, u=(ctypes.c_double * a.dof)(*u)))
        if s.flags & STATE_LAST:
            break
    c.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
