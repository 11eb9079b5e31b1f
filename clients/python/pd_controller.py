#!/usr/bin/env python3
"""A PD controller with reference feed-forward for tsm-rt's arm, as a foreign process:

    u = Kp (q_r − q) + Kd (q̇_r − q̇)

Start it beside `supervisor run --external controller --name NAME ...`:

    python3 clients/python/pd_controller.py --name NAME [--dof 2] [--wait spin|sleep|hybrid]
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tsm_wire import Controller, WireError  # noqa: E402


def main():
    p = argparse.ArgumentParser(description="PD controller for tsm-rt over iceoryx2")
    p.add_argument("--name", required=True, help="stack NAME (services tsm-rt/NAME/*)")
    p.add_argument("--dof", type=int, default=2, help="joints of the arm (default 2)")
    p.add_argument("--kp", type=float, default=400.0, help="proportional gain, N·m/rad")
    p.add_argument("--kd", type=float, default=40.0, help="derivative gain, N·m·s/rad")
    p.add_argument("--wait", choices=["spin", "sleep", "hybrid"], default="spin")
    p.add_argument("--open-timeout", type=float, default=30.0, help="s to wait for the stack")
    p.add_argument("--core", type=int, default=None, help="pin to this core (default: 1 on 2+ cores, like controller-proc; -1: none)")
    a = p.parse_args()
    core = a.core if a.core is not None else (1 if (os.cpu_count() or 1) >= 2 else -1)
    if core >= 0:
        try:
            os.sched_setaffinity(0, {core})
        except OSError as e:
            print(f"pd_controller: warning: cannot pin to core {core}: {e}", file=sys.stderr)
    try:
        c = Controller(a.name, dof=a.dof, open_timeout=a.open_timeout)
    except WireError as e:
        print(f"pd_controller: error: {e}", file=sys.stderr)
        return 2
    n = a.dof

    def law(s):
        return [a.kp * (s.qr[i] - s.q[i]) + a.kd * (s.qdr[i] - s.qd[i]) for i in range(n)]

    try:
        answered = c.run(law, wait=a.wait)
    except WireError as e:
        print(f"pd_controller: error: {e}", file=sys.stderr)
        return 1
    c.close()
    print(f"pd_controller: answered {answered} states, {c.send_failures} send failures", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
