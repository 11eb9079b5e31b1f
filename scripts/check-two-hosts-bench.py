#!/usr/bin/env python3
"""scripts/check-two-hosts-bench.py OUT/bench.json [--ticks N] [--blocks N]: checks what
scripts/two-hosts-bench.sh wrote (python3 standard library only).

Every case (shm, bridge, bridge-inprocess, bridge-inprocess-both, zenoh-pair) has its round
trip p50 <= p99 <= p99.9 (ns, > 0), its ticks
(N when --ticks is given) and misses (at most its ticks); the pair has its two halves (with two
blocks or more) and lost no ping: the pong side received every ping the ping side sent.
Prints one line per case; exit 0 when all hold, 1 when one does not (each failure said), 2 on
bad usage or a file that is not a bench's JSON.
"""
import argparse
import json
import sys

CASES = ("shm", "bridge", "bridge-inprocess", "bridge-inprocess-both", "zenoh-pair")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", help="OUT/bench.json")
    ap.add_argument("--ticks", type=int, help="the ticks every case must have")
    ap.add_argument("--blocks", type=int, help="the blocks bench.json must say it ran")
    a = ap.parse_args()
    try:
        with open(a.bench) as f:
            b = json.load(f)
        cases = b["cases"]
    except (OSError, ValueError, KeyError, TypeError) as e:
        print(f"{a.bench}: not a two-hosts-bench.sh bench.json: {e}", file=sys.stderr)
        return 2
    failures = []

    def fail(case, what):
        failures.append(f"{a.bench}: {case}: {what}")

    if a.blocks is not None and b.get("blocks") != a.blocks:
        fail("blocks", f"{b.get('blocks')!r}, expected {a.blocks}")
    for name in CASES:
        c = cases.get(name)
        if not isinstance(c, dict):
            fail(name, "missing")
            continue
        if "error" in c:
            fail(name, f"error: {c['error']}")
            continue
        p = [c.get(k) for k in ("p50", "p99", "p999")]
        if not all(isinstance(v, int) and v > 0 for v in p):
            fail(name, f"p50, p99, p999 must be round trips in ns > 0: {p}")
        elif not p[0] <= p[1] <= p[2]:
            fail(name, f"p50 <= p99 <= p999 does not hold: {p}")
        ticks, misses = c.get("ticks"), c.get("misses")
        if not isinstance(ticks, int) or ticks <= 0:
            fail(name, f"ticks {ticks!r}")
        elif a.ticks is not None and ticks != a.ticks:
            fail(name, f"{ticks} ticks, expected {a.ticks}")
        if not isinstance(misses, int) or not isinstance(ticks, int) or not 0 <= misses <= ticks:
            fail(name, f"misses {misses!r} of {ticks!r} ticks")
        print(f"{name}: p50 {p[0]} ns, p99 {p[1]} ns, p99.9 {p[2]} ns, {misses} misses of {ticks} ticks")
    pair = cases.get("zenoh-pair")
    if isinstance(pair, dict) and "error" not in pair:
        sent, received = pair.get("pings_sent"), pair.get("pings_received")
        if not isinstance(sent, int) or not isinstance(received, int):
            fail("zenoh-pair", f"pings_sent {sent!r}, pings_received {received!r}")
        elif received < sent:
            fail("zenoh-pair", f"lost {sent - received} of {sent} pings")
        else:
            print(f"zenoh-pair: {received} of {sent} pings received")
        if b.get("blocks", 0) >= 2:
            halves = pair.get("halves")
            if not isinstance(halves, list) or len(halves) != 2:
                fail("zenoh-pair", f"two halves expected: {halves!r}")
            else:
                for h in halves:
                    if not all(isinstance(h.get(k), int) for k in ("ticks", "misses", "p50", "p99")):
                        fail("zenoh-pair", f"a half without ticks, misses, p50, p99: {h}")
    for f in failures:
        print(f, file=sys.stderr)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
