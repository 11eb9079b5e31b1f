#!/usr/bin/env bash
# scripts/two-hosts-bench.sh OUT [SECONDS] [AUTH] [PROTO] [--rate HZ] [--wait W] [--blocks N]:
# the round trip of a stack across two hosts (network namespaces, scripts/two-hosts.sh) against
# the paced Zenoh pair in the same namespaces, and against the same stack on one host's shared
# memory, all in the same run.
#
#   shm         the stack on one host (scenarios/default.toml), SECONDS
#   bridge      the stack across the namespaces through link-proc's bridge
#   bridge-inprocess  the same with the controller host's bridge inside controller-proc
#               (scripts/two-hosts.sh with TSM_TWO_HOSTS_INPROCESS=1: no link-proc there, the
#               controller's loop puts its torque on Zenoh itself)
#   bridge-inprocess-both  the bridge inside both processes: controller-proc as above, and the
#               plant host's inside plant-proc (TSM_TWO_HOSTS_PLANT_INPROCESS=1, `supervisor run
#               --link-inprocess`: no link-proc on either side, the plant's loop puts its state
#               on Zenoh itself)
#   zenoh-pair  the paced Zenoh pair (zenoh-pingpong): two processes with the stack's pinning,
#               wait, rate, deadline and torque gate, joined by plain Zenoh (the link's own
#               configuration and QoS), and nothing else
#
# bridge, bridge-inprocess, bridge-inprocess-both and zenoh-pair run interleaved in BLOCKS blocks
# each (pair, then the three bridges, each first in turn; default 4), SECONDS / BLOCKS long, so
# that a stall of the machine falls on all alike; the
# pair's even and odd blocks are its two halves, whose spread is the margin the stack's misses
# are judged with (as the one-host `supervisor bench` does). Real time at HZ (default 1000),
# the newest torque applied (`realtime.accept = newest`, the zero-order hold of a HIL rig), the
# N-miss policy off; W is the plant's and the controller's wait (spin, sleep or hybrid, the
# default; across the link a controller's hybrid polls as sleep does). AUTH is the link's
# authentication, for the stack and the pair alike: none (default), tls (--link-tls) or users
# (--link-users), with secrets made by scripts/link-certs.sh in OUT/certs. PROTO: tcp (default)
# or udp (QUIC with tls).
#
# Writes OUT/<case>/ (each run's output; OUT/bridge/N, OUT/bridge-inprocess/N,
# OUT/bridge-inprocess-both/N and OUT/zenoh-pair/N per block) and
# OUT/bench.json: {"machine": {..}, "rate_hz", "wait", "auth", "proto", "blocks", "cases": {NAME:
# {p50, p99, p999, max (round trip, ns), ticks, misses, steal_pct}}}, zenoh-pair with its
# "halves" and the pings the pong side received of those sent (pings_sent, pings_received,
# pings_lost); prints a table in µs and the stack against the pair. Needs root.
# scripts/check-two-hosts-bench.py OUT/bench.json checks that file's shape.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${TSM_RT_BIN_DIR:-$here/../target/release}
usage="usage: scripts/two-hosts-bench.sh OUT [SECONDS] [none|tls|users] [tcp|udp] [--rate HZ] [--wait spin|sleep|hybrid] [--blocks N]"
pos=(); rate=1000; wait=hybrid; blocks=4
while [ $# -gt 0 ]; do
    case $1 in
        --rate) rate=${2:?$usage}; shift 2 ;;
        --wait) wait=${2:?$usage}; shift 2 ;;
        --blocks) blocks=${2:?$usage}; shift 2 ;;
        -*) echo "$usage" >&2; exit 2 ;;
        *) pos+=("$1"); shift ;;
    esac
done
out=${pos[0]:?$usage}
secs=${pos[1]:-5}
auth=${pos[2]:-none}
proto=${pos[3]:-tcp}
case $proto in tcp|udp) ;; *) echo "two-hosts-bench.sh: PROTO is tcp or udp" >&2; exit 2 ;; esac
case $wait in spin|sleep|hybrid) ;; *) echo "two-hosts-bench.sh: --wait is spin, sleep or hybrid" >&2; exit 2 ;; esac
[[ $rate =~ ^[1-9][0-9]*$ ]] || { echo "two-hosts-bench.sh: --rate is a number of Hz" >&2; exit 2; }
[[ $blocks =~ ^[1-9][0-9]*$ ]] || { echo "two-hosts-bench.sh: --blocks is a number > 0" >&2; exit 2; }
for b in supervisor plant-proc controller-proc link-proc zenoh-pingpong; do
    [ -x "$bin/$b" ] || { echo "two-hosts-bench.sh: no $bin/$b (cargo build --release --features link-proc/zenoh)" >&2; exit 2; }
done
mkdir -p "$out"
link_auth=(); plant_auth=(); ctl_auth=()
case $auth in
    none) ;;
    tls|users)
        "$here/link-certs.sh" "$out/certs" >/dev/null 2>&1 || { echo "two-hosts-bench.sh: link-certs.sh failed" >&2; exit 2; }
        if [ "$auth" = tls ]; then
            link_auth=(--link-tls "$out/certs"); plant_auth=(--tls "$out/certs/plant"); ctl_auth=(--tls "$out/certs/controller")
        else
            link_auth=(--link-users "$out/certs"); plant_auth=(--users "$out/certs/plant/users"); ctl_auth=(--users "$out/certs/controller/users")
        fi ;;
    *) echo "two-hosts-bench.sh: AUTH is none, tls or users" >&2; exit 2 ;;
esac
scenario=$here/../scenarios/default.toml
# A block's length in ticks and seconds (at least one tick).
block_ticks=$(( secs * rate / blocks )); [ "$block_ticks" -ge 1 ] || block_ticks=1
block_s=$(python3 -c "print($block_ticks / $rate)")
flags=(--mode realtime --rate "$rate" --no-figures --quiet --set safety.max_consecutive_misses=1000000
       --set realtime.accept=newest --set realtime.plant_wait="$wait" --set realtime.controller_wait="$wait")
steal() { head -1 /proc/stat; } # the aggregate cpu line: user nice system idle iowait irq softirq steal ...

echo "== one host, shared memory ($secs s at $rate Hz, wait $wait)" >&2
rm -rf "$out/shm"
steal > "$out/shm.steal0"
"$bin/supervisor" run --scenario "$scenario" --out "$out/shm" "${flags[@]}" --duration "$secs" >/dev/null || echo "shm run failed" >&2
steal > "$out/shm.steal1"

# The two hosts, made once for every block (named as scripts/two-hosts.sh names them).
id=$(( ($$ % 500) * 100 + 50 ))
nsp=tsmP$id; nsc=tsmC$id; vp=tvP$id; vc=tvC$id
a=$((id / 250 % 250)); b=$((id % 250))
ipp=10.$((100 + a % 100)).$b.1; ipc=10.$((100 + a % 100)).$b.2
pong=
cleanup() {
    [ -n "$pong" ] && kill -TERM "$pong" 2>/dev/null
    ip netns del "$nsp" 2>/dev/null; ip netns del "$nsc" 2>/dev/null; ip link del "$vp" 2>/dev/null
    return 0
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM
ip netns add "$nsp" && ip netns add "$nsc" && ip link add "$vp" type veth peer name "$vc" \
    && ip link set "$vp" netns "$nsp" && ip link set "$vc" netns "$nsc" \
    && ip -n "$nsp" addr add "$ipp/24" dev "$vp" && ip -n "$nsc" addr add "$ipc/24" dev "$vc" \
    && ip -n "$nsp" link set lo up && ip -n "$nsc" link set lo up \
    && ip -n "$nsp" link set "$vp" up && ip -n "$nsc" link set "$vc" up \
    || { echo "two-hosts-bench.sh: cannot make the namespaces" >&2; exit 2; }

# One block of a stack case: CASE PORT [environment of two-hosts.sh].
stack_block() {
    local c=$1 port=$2; shift 2
    echo "== block $((k + 1))/$blocks: the stack through the $c ($block_s s)" >&2
    steal > "$out/$c/$k.steal0"
    env "$@" TSM_TWO_HOSTS_ID=$id TSM_TWO_HOSTS_NETNS_MADE=1 TSM_TWO_HOSTS_PORT="$port" TSM_RT_BIN_DIR="$bin" \
        "$here/two-hosts.sh" "$scenario" "$out/$c/$k" "${flags[@]}" --duration "$block_s" "${link_auth[@]}" \
        --link-proto "$proto" > "$out/$c/$k.log" 2>&1 || echo "$c block $k failed (see $out/$c/$k.log)" >&2
    steal > "$out/$c/$k.steal1"
}

rm -rf "$out/bridge" "$out/bridge-inprocess" "$out/bridge-inprocess-both" "$out/zenoh-pair"
mkdir -p "$out/bridge" "$out/bridge-inprocess" "$out/bridge-inprocess-both" "$out/zenoh-pair"
for ((k = 0; k < blocks; k++)); do
    # Each block listens on ports of its own: the last block's may still be in TIME_WAIT.
    pp=$((7500 + 4 * k)); sp=$((7501 + 4 * k)); ip_port=$((7502 + 4 * k)); both_port=$((7503 + 4 * k))
    echo "== block $((k + 1))/$blocks: the paced Zenoh pair ($block_ticks ticks)" >&2
    steal > "$out/zenoh-pair/$k.steal0"
    ip netns exec "$nsc" "$bin/zenoh-pingpong" pong --peer "$proto/$ipp:$pp" "${ctl_auth[@]}" --rate "$rate" --wait "$wait" \
        > "$out/zenoh-pair/$k.pong.json" 2> "$out/zenoh-pair/$k.pong.log" & pong=$!
    ip netns exec "$nsp" "$bin/zenoh-pingpong" ping --listen "$proto/$ipp:$pp" "${plant_auth[@]}" --rate "$rate" --wait "$wait" \
        --ticks "$block_ticks" --accept newest --roundtrips "$out/zenoh-pair/$k.roundtrips" \
        > "$out/zenoh-pair/$k.json" 2> "$out/zenoh-pair/$k.ping.log" || echo "pair block $k failed" >&2
    kill -TERM "$pong" 2>/dev/null; wait "$pong" 2>/dev/null; pong=
    steal > "$out/zenoh-pair/$k.steal1"
    # The three bridges each first in turn, so that none always follows the pair.
    plain() { stack_block bridge "$sp" TSM_TWO_HOSTS_INPROCESS=0 TSM_TWO_HOSTS_PLANT_INPROCESS=0; }
    controller() { stack_block bridge-inprocess "$ip_port" TSM_TWO_HOSTS_INPROCESS=1 TSM_TWO_HOSTS_PLANT_INPROCESS=0; }
    both() { stack_block bridge-inprocess-both "$both_port" TSM_TWO_HOSTS_INPROCESS=1 TSM_TWO_HOSTS_PLANT_INPROCESS=1; }
    case $((k % 3)) in
        0) plain; controller; both ;;
        1) controller; both; plain ;;
        *) both; plain; controller ;;
    esac
done

python3 - "$out" "$auth" "$proto" "$rate" "$wait" "$blocks" "$secs" <<'PY'
import csv, json, math, os, sys, platform
out, auth, proto, rate, wait, blocks, secs = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5], int(sys.argv[6]), sys.argv[7]

def quantile(v, q):
    # Nearest rank, as zenoh-pingpong's.
    if not v:
        return 0
    r = math.ceil(q * len(v))
    return v[min(max(r, 1), len(v)) - 1]

def pct(v):
    v = sorted(v)
    return {"p50": quantile(v, 0.5), "p90": quantile(v, 0.9), "p99": quantile(v, 0.99), "p999": quantile(v, 0.999), "max": v[-1] if v else 0}

def cpu(path):
    f = open(path).read().split()
    n = [int(x) for x in f[1:]]
    return n[7], sum(n[:8])

def steal_pct(pairs):
    s = t = 0
    for a, b in pairs:
        (s0, t0), (s1, t1) = cpu(a), cpu(b)
        s += s1 - s0; t += t1 - t0
    return round(100.0 * s / t, 2) if t > 0 else None

def stack_roundtrips(d):
    with open(os.path.join(d, "trace.csv")) as f:
        r = csv.reader(f)
        h = next(r)
        at = h.index("roundtrip_ns")
        return [int(row[at]) for row in r if row[at] not in ("", "0")]

def stack(dirs, steals):
    rts, ticks, misses, errors = [], 0, 0, []
    for d in dirs:
        try:
            s = json.load(open(os.path.join(d, "summary.json")))
            ticks += s["ticks"]; misses += s["deadline_misses"]
            rts += stack_roundtrips(d)
        except Exception as e:
            errors.append(f"{d}: {e}")
    if errors:
        return {"error": "; ".join(errors)}
    return dict(pct(rts), ticks=ticks, misses=misses, steal_pct=steal_pct(steals), blocks=len(dirs))

cases = {}
cases["shm"] = stack([os.path.join(out, "shm")], [(os.path.join(out, "shm.steal0"), os.path.join(out, "shm.steal1"))])
bdir = os.path.join(out, "bridge")
cases["bridge"] = stack([os.path.join(bdir, str(k)) for k in range(blocks)],
                        [(os.path.join(bdir, f"{k}.steal0"), os.path.join(bdir, f"{k}.steal1")) for k in range(blocks)])
idir = os.path.join(out, "bridge-inprocess")
cases["bridge-inprocess"] = stack([os.path.join(idir, str(k)) for k in range(blocks)],
                                  [(os.path.join(idir, f"{k}.steal0"), os.path.join(idir, f"{k}.steal1")) for k in range(blocks)])
bothdir = os.path.join(out, "bridge-inprocess-both")
cases["bridge-inprocess-both"] = stack([os.path.join(bothdir, str(k)) for k in range(blocks)],
                                       [(os.path.join(bothdir, f"{k}.steal0"), os.path.join(bothdir, f"{k}.steal1")) for k in range(blocks)])
pdir = os.path.join(out, "zenoh-pair")
try:
    rts, ticks, misses, received = [], 0, 0, 0
    halves = [{"blocks": 0, "ticks": 0, "misses": 0, "rts": []} for _ in range(2)]
    for k in range(blocks):
        j = json.load(open(os.path.join(pdir, f"{k}.json")))
        v = [int(x) for x in open(os.path.join(pdir, f"{k}.roundtrips")).read().split()]
        rts += v; ticks += j["ticks"]; misses += j["misses"]
        # The pings that reached the pong side (its line at exit; none: it saw no ping).
        try:
            received += json.loads(open(os.path.join(pdir, f"{k}.pong.json")).read().split("\n")[0])["pings"]
        except (OSError, ValueError, KeyError, IndexError):
            pass
        h = halves[k % 2]
        h["blocks"] += 1; h["ticks"] += j["ticks"]; h["misses"] += j["misses"]; h["rts"] += v
    pair = dict(pct(rts), ticks=ticks, misses=misses, blocks=blocks,
                pings_sent=ticks, pings_received=received, pings_lost=max(ticks - received, 0),
                steal_pct=steal_pct([(os.path.join(pdir, f"{k}.steal0"), os.path.join(pdir, f"{k}.steal1")) for k in range(blocks)]))
    if blocks >= 2:
        pair["halves"] = []
        for h in halves:
            p = pct(h["rts"])
            pair["halves"].append({"blocks": h["blocks"], "ticks": h["ticks"], "misses": h["misses"],
                                   "misses_pct": round(100.0 * h["misses"] / h["ticks"], 4) if h["ticks"] else 0.0,
                                   "p50": p["p50"], "p99": p["p99"]})
    cases["zenoh-pair"] = pair
except Exception as e:
    cases["zenoh-pair"] = {"error": str(e)}

load = open("/proc/loadavg").read().split()[:3]
every = [(os.path.join(out, "shm.steal0"), os.path.join(out, "shm.steal1"))] + \
    [(os.path.join(d, f"{k}.steal0"), os.path.join(d, f"{k}.steal1")) for d in (bdir, idir, bothdir, pdir) for k in range(blocks)]
bench = {"machine": {"host": platform.node(), "cpus": os.cpu_count(), "loadavg": load, "steal_pct": steal_pct(every)},
         "rate_hz": rate, "wait": wait, "auth": auth, "proto": proto, "blocks": blocks, "seconds": float(secs), "cases": cases}
json.dump(bench, open(os.path.join(out, "bench.json"), "w"), indent=2)

print(f"round trip, µs, at {rate} Hz, wait {wait} (link over {proto}, authentication: {auth}; {blocks} blocks; "
      f"load average {' '.join(load)}; steal {bench['machine']['steal_pct']} %):")
print(f"{'case':<22} {'p50':>8} {'p99':>8} {'p99.9':>8} {'max':>9} {'misses':>7} {'ticks':>7} {'steal %':>7}")
for c, v in cases.items():
    if "error" in v:
        print(f"{c:<22} {v['error']}")
        continue
    print(f"{c:<22} " + " ".join(f"{v[k] / 1e3:>8.1f}" for k in ["p50", "p99", "p999"]) + f" {v['max'] / 1e3:>9.1f}"
          + f" {v['misses']:>7} {v['ticks']:>7} {'' if v['steal_pct'] is None else v['steal_pct']:>7}")
p = cases.get("zenoh-pair", {})
share = lambda m, t: 100.0 * m / t if t else 0.0
if "p50" in p and p["p50"] and p["p99"]:
    line = f"misses: zenoh-pair {share(p['misses'], p['ticks']):.3f} %"
    if "halves" in p:
        a, b = (h["misses_pct"] for h in p["halves"])
        line += f" (halves {a:.3f} % and {b:.3f} %, spread {abs(a - b):.3f} %)"
    for name in ("bridge", "bridge-inprocess", "bridge-inprocess-both"):
        s = cases.get(name, {})
        if "p50" not in s:
            continue
        print(f"{name} / zenoh-pair: p50 {s['p50'] / p['p50']:.2f}x, p99 {s['p99'] / p['p99']:.2f}x, p99.9 {s['p999'] / max(p['p999'], 1):.2f}x")
        line += f", {name} {share(s['misses'], s['ticks']):.3f} %"
    print(line)
PY
