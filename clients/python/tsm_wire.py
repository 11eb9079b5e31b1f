"""tsm-rt's wire for Python: ctypes layouts of the samples and a small `Controller` helper on
the PyPI `iceoryx2==0.10.0` bindings.

The reference is docs/WIRE.md; `supervisor wire --json --dof N` prints the same layouts from the
Rust types, and `python3 tsm_wire.py --layout-json --dof N` prints these, so that a test can
compare them.

A controller only has to:
  1. open the state subscriber, then the torque publisher, of `tsm-rt/NAME/...`;
  2. answer the state of tick k with a torque carrying tick k and that state's `seq`;
  3. stop on the last-state flag (or on a state whose tick is 2**64 - 1).
"""

import argparse
import ctypes
import json
import os
import sys
import time

LAYOUT_VERSION = 5
STATE_LAST = 1
TICK_NONE = 2**64 - 1

_u64, _u32, _f64 = ctypes.c_uint64, ctypes.c_uint32, ctypes.c_double

# (field, ctype, per-joint array?, unit) in wire order; the units are docs/WIRE.md's.
STATE_FIELDS = [
    ("tick", _u64, False, "tick k"),
    ("seq", _u64, False, "count"),
    ("t_ideal_ns", _u64, False, "ns"),
    ("t_sent_ns", _u64, False, "ns"),
    ("plant_time", _f64, False, "s"),
    ("q", _f64, True, "rad"),
    ("qd", _f64, True, "rad/s"),
    ("qr", _f64, True, "rad"),
    ("qdr", _f64, True, "rad/s"),
    ("qddr", _f64, True, "rad/s²"),
    ("r", _f64, True, "-"),
    ("flags", _u32, False, "bits"),
    ("reserved", _u32, False, "0"),
]
TORQUE_FIELDS = [
    ("tick", _u64, False, "tick k"),
    ("state_seq", _u64, False, "count"),
    ("u", _f64, True, "N·m"),
    ("t_state_received_ns", _u64, False, "ns"),
    ("t_torque_sent_ns", _u64, False, "ns"),
    ("compute_ns", _u64, False, "ns"),
    ("flags", _u32, False, "bits"),
    ("reserved", _u32, False, "0"),
]


def _struct(base, fields, dof):
    """A ctypes.Structure named after tsm-rt's iceoryx2 type name for `dof` joints."""
    type_name = f"tsm-rt/{base}/v{LAYOUT_VERSION}/dof{dof}"
    cfields = [(n, (t * dof) if per_joint else t) for n, t, per_joint, _ in fields]
    cls = type(
        f"{base}Dof{dof}",
        (ctypes.Structure,),
        {"_fields_": cfields, "type_name": staticmethod(lambda: type_name), "UNITS": {n: u for n, _, _, u in fields}},
    )
    return cls


def state_sample(dof):
    """The `StateSample` of an arm of `dof` joints."""
    return _struct("StateSample", STATE_FIELDS, dof)


def torque_sample(dof):
    """The `TorqueSample` of an arm of `dof` joints."""
    return _struct("TorqueSample", TORQUE_FIELDS, dof)


def _type_label(ctype, size):
    elem = {_u64: ("u64", 8), _u32: ("u32", 4), _f64: ("f64", 8)}
    for base, (name, esize) in elem.items():
        if ctype is base:
            return name
        if getattr(ctype, "_type_", None) is base:
            # As `supervisor wire`: a one-element array is shown as its element.
            return name if size == esize else f"{name}[{size // esize}]"
    raise ValueError(ctype)


def layout(cls, name):
    """The layout of a sample class, in the shape of `supervisor wire --json`'s types."""
    fields = []
    for fname, ftype in cls._fields_:
        desc = getattr(cls, fname)
        fields.append(
            {
                "name": fname,
                "offset": desc.offset,
                "size": desc.size,
                "type": _type_label(ftype, desc.size),
                "unit": cls.UNITS[fname],
            }
        )
    return {
        "name": name,
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": fields,
    }


class WireError(Exception):
    """The stack refused us: no such stack, or other sample types (the message names both)."""


def _existing_type(node, iox, service, base, fields):
    """The type name the existing service was created with, when it is one of tsm-rt's layouts
    of this version for another DOF (found by opening it with each; the bindings do not list a
    service's payload type)."""
    sn = iox.ServiceName.new(service)
    for dof in range(1, 8):
        cls = _struct(base, fields, dof)
        try:
            node.service_builder(sn).publish_subscribe(cls).open()
            return cls.type_name()
        except iox.PublishSubscribeOpenError:
            continue
    return None


class Controller:
    """A foreign controller of the stack `name`: opens the state subscriber and the torque
    publisher, then answers every state with `law(state) -> u` (a sequence of `dof` floats)."""

    def __init__(self, name, dof=2, open_timeout=30.0):
        import iceoryx2 as iox

        self.iox = iox
        self.dof = dof
        self.State = state_sample(dof)
        self.Torque = torque_sample(dof)
        self.cfg = iox.config.default()
        self.node = iox.NodeBuilder.new().config(self.cfg).create(iox.ServiceType.Ipc)
        self.names = {s: f"tsm-rt/{name}/{s}" for s in ("state", "torque")}
        state = self._open("state", self.State, open_timeout, "StateSample", STATE_FIELDS)
        torque = self._open("torque", self.Torque, open_timeout, "TorqueSample", TORQUE_FIELDS)
        # The subscriber first: the supervisor sees us ready once the torque publisher appears.
        self.state_sub = state.subscriber_builder().create()
        self.torque_pub = torque.publisher_builder().create()
        self.answered = 0
        self.send_failures = 0

    def _open(self, service, cls, timeout, base, fields):
        iox = self.iox
        sn = iox.ServiceName.new(self.names[service])
        deadline = time.monotonic() + timeout
        while True:
            try:
                return self.node.service_builder(sn).publish_subscribe(cls).open()
            except iox.PublishSubscribeOpenError as e:
                kind = e.args[0] if e.args else str(e)
                if kind == "DoesNotExist" and time.monotonic() < deadline:
                    time.sleep(0.005)
                    continue
                if kind == "IncompatibleTypes":
                    theirs = _existing_type(self.node, iox, self.names[service], base, fields) or "another type"
                    raise WireError(
                        f"incompatible types: service `{self.names[service]}` carries `{theirs}` "
                        f"but this client sends `{cls.type_name()}` (check --dof and the layout version)"
                    ) from None
                raise WireError(f"cannot open `{self.names[service]}`: {kind}") from None

    def run(self, law, wait="spin", idle_timeout=5.0, margin_ns=200_000):
        """Answers states until the last one; returns the number answered. `wait`: `spin`
        (busy-poll), `sleep` (20 µs naps between polls) or `hybrid` (sleep until `margin_ns`
        before the next tick's ideal time, then spin)."""
        now = time.monotonic_ns
        last_state_at = now()
        next_ideal = None
        period = None
        prev_ideal = None
        while True:
            if wait == "hybrid" and next_ideal is not None:
                pause = next_ideal - now()
                if pause > 0:
                    time.sleep(pause / 1e9)
            newest = None
            while True:
                sample = self.state_sub.receive()
                if sample is None:
                    break
                newest = self.State.from_buffer_copy(sample.payload().contents)
                sample.delete()
            if newest is None:
                if now() - last_state_at > idle_timeout * 1e9:
                    raise WireError("no state from the plant (stack gone?)")
                if wait == "sleep":
                    time.sleep(20e-6)
                continue
            t_recv = now()
            last_state_at = t_recv
            if newest.tick == TICK_NONE:
                return self.answered
            u = law(newest)
            t_done = now()
            torque = self.Torque(
                tick=newest.tick,
                state_seq=newest.seq,
                u=(ctypes.c_double * self.dof)(*u),
                t_state_received_ns=t_recv,
                t_torque_sent_ns=now(),
                compute_ns=t_done - t_recv,
            )
            try:
                self.torque_pub.send_copy(torque)
            except Exception:
                self.send_failures += 1
            self.answered += 1
            if newest.flags & STATE_LAST:
                return self.answered
            if prev_ideal is not None and newest.t_ideal_ns > prev_ideal:
                period = newest.t_ideal_ns - prev_ideal
            prev_ideal = newest.t_ideal_ns
            if period:
                next_ideal = newest.t_ideal_ns + period - margin_ns

    def close(self):
        """Drops the ports (the supervisor sees the torque publisher go)."""
        self.torque_pub.delete()
        self.state_sub.delete()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout-json", action="store_true", help="print the ctypes layouts as JSON")
    p.add_argument("--dof", type=int, default=2)
    a = p.parse_args()
    if a.layout_json:
        types = [layout(state_sample(a.dof), "StateSample"), layout(torque_sample(a.dof), "TorqueSample")]
        json.dump({"layout_version": LAYOUT_VERSION, "dof": a.dof, "types": types}, sys.stdout, indent=2)
        print()
        return 0
    p.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())
