#!/usr/bin/env bash
# scripts/two-hosts-bench.sh OUT [SECONDS] [AUTH] [PROTO]: the round trip of a stack across two hosts
# (network namespaces, scripts/two-hosts.sh), against the same stack on one host's shared
# memory, against plain Zenoh ping-pong of the same payloads between the namespaces (the
# floor), and against ping-pong through upstream's tunnel in the tunnel's own processes
# (tunnel-inline: the stack's samples, no hop between processes), all in the same run: 1 kHz
# real time on scenarios/default.toml, SECONDS each (default 5). AUTH is the link's authentication, for the link cases and the floor alike:
# none (default), tls (--link-tls) or users (--link-users), with secrets made by
# scripts/link-certs.sh in OUT/certs. PROTO is the link's transport, for the link cases and the
# floor alike: tcp (default) or udp (QUIC with tls). Writes OUT/<case>/ (each run's output) and
# OUT/bench.json, and prints a table of p50 / p99 / p99.9 in µs. Needs root.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${TSM_RT_BIN_DIR:-$here/../target/release}
out=${1:?usage: scripts/two-hosts-bench.sh OUT [SECONDS] [none|tls|users] [tcp|udp]}
mkdir -p "$out"
secs=${2:-5}
auth=${3:-none}
proto=${4:-tcp}
case $proto in tcp|udp) ;; *) echo "two-hosts-bench.sh: PROTO is tcp or udp" >&2; exit 2 ;; esac
link_auth=(); pong_auth=(); ping_auth=()
case $auth in
    none) ;;
    tls|users)
        "$here/link-certs.sh" "$out/certs" >/dev/null 2>&1 || { echo "two-hosts-bench.sh: link-certs.sh failed" >&2; exit 2; }
        if [ "$auth" = tls ]; then
            link_auth=(--link-tls "$out/certs"); pong_auth=(--tls "$out/certs/controller"); ping_auth=(--tls "$out/certs/plant")
        else
            link_auth=(--link-users "$out/certs"); pong_auth=(--users "$out/certs/controller/users"); ping_auth=(--users "$out/certs/plant/users")
        fi ;;
    *) echo "two-hosts-bench.sh: AUTH is none, tls or users" >&2; exit 2 ;;
esac
scenario=$here/../scenarios/default.toml
flags=(--mode realtime --rate 1000 --duration "$secs" --no-figures --quiet --set safety.max_consecutive_misses=1000000 --set realtime.accept=newest)
id0=$(( ($$ % 500) * 100 + 50 ))

echo "== one host, shared memory" >&2
rm -rf "$out/shm"
"$bin/supervisor" run --scenario "$scenario" --out "$out/shm" "${flags[@]}" >/dev/null || echo "shm run failed" >&2

echo "== two hosts, link woken by events" >&2
rm -rf "$out/link-event"
TSM_TWO_HOSTS_ID=$((id0 + 1)) "$here/two-hosts.sh" "$scenario" "$out/link-event" "${flags[@]}" "${link_auth[@]}" --link-proto "$proto" --link-wake event >/dev/null \
    || echo "link-event run failed" >&2

echo "== two hosts, link polling every 50 µs" >&2
rm -rf "$out/link-poll"
TSM_TWO_HOSTS_ID=$((id0 + 2)) "$here/two-hosts.sh" "$scenario" "$out/link-poll" "${flags[@]}" "${link_auth[@]}" --link-proto "$proto" --link-wake poll --link-poll-us 50 >/dev/null \
    || echo "link-poll run failed" >&2

echo "== Zenoh ping-pong floor (144 B out, 64 B back, 1 kHz)" >&2
id=$((id0 + 3)); nsp=tsmP$id; nsc=tsmC$id; vp=tvP$id; vc=tvC$id
a=$((id / 250 % 250)); b=$((id % 250))
ipp=10.$((100 + a % 100)).$b.1; ipc=10.$((100 + a % 100)).$b.2
pong=; tpong=
cleanup() {
    [ -n "$pong" ] && kill -TERM "$pong" 2>/dev/null
    [ -n "$tpong" ] && kill -TERM "$tpong" 2>/dev/null && wait "$tpong" 2>/dev/null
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
ip netns exec "$nsc" "$bin/zenoh-pingpong" pong --listen "$proto/$ipc:7448" "${pong_auth[@]}" & pong=$!
ip netns exec "$nsp" "$bin/zenoh-pingpong" ping --peer "$proto/$ipc:7448" "${ping_auth[@]}" --count $((secs * 1000)) --period-us 1000 \
    > "$out/zenoh-pingpong.json" || echo "ping-pong failed" >&2
kill -TERM "$pong" 2>/dev/null; wait "$pong" 2>/dev/null; pong=

echo "== upstream's tunnel, ping and pong in the tunnel's processes (StateSample<2> out, TorqueSample<2> back)" >&2
# Each side its own /dev/shm and /tmp/iceoryx2, as in two-hosts.sh: only the link joins them.
side() { # side NS COMMAND...
    local ns=$1; shift
    exec ip netns exec "$ns" unshare -m --propagation private sh -c \
        'mount -t tmpfs -o size=64m tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && mount -t tmpfs tmpfs /tmp/iceoryx2 && exec "$@"' side "$@"
}
mkdir -p /tmp/iceoryx2
side "$nsc" "$bin/tunnel-pingpong" pong --name "tunnel-pp-$id" --listen "$proto/$ipc:7449" "${pong_auth[@]}" & tpong=$!
(side "$nsp" "$bin/tunnel-pingpong" ping --name "tunnel-pp-$id" --peer "$proto/$ipc:7449" "${ping_auth[@]}" \
    --count $((secs * 1000)) --period-us 1000) > "$out/tunnel-pingpong.json" || echo "tunnel ping-pong failed" >&2

python3 - "$out" "$auth" "$proto" <<'PY'
import json, os, sys, platform
out, auth, proto = sys.argv[1], sys.argv[2], sys.argv[3]
def stack(case):
    try:
        s = json.load(open(os.path.join(out, case, "summary.json")))
        l = s["latency_ns"]
        return {"p50": l["p50"], "p99": l["p99"], "p999": l["p999"], "max": l["max"], "ticks": s["ticks"], "misses": s["deadline_misses"]}
    except Exception as e:
        return {"error": str(e)}
cases = {c: stack(c) for c in ["shm", "link-event", "link-poll"]}
try:
    z = json.load(open(os.path.join(out, "zenoh-pingpong.json")))
    cases["zenoh-floor"] = dict(z["roundtrip_ns"], ticks=z["count"], misses=None, lost=z["lost"])
except Exception as e:
    cases["zenoh-floor"] = {"error": str(e)}
try:
    z = json.load(open(os.path.join(out, "tunnel-pingpong.json")))
    cases["tunnel-inline"] = dict(z["roundtrip_ns"], ticks=z["count"], misses=None, lost=z["lost"])
except Exception as e:
    cases["tunnel-inline"] = {"error": str(e)}
load = open("/proc/loadavg").read().split()[:3]
json.dump({"machine": {"host": platform.node(), "cpus": os.cpu_count(), "loadavg": load}, "auth": auth, "proto": proto, "cases": cases},
          open(os.path.join(out, "bench.json"), "w"), indent=2)
print(f"round trip, µs (link over {proto}, authentication: {auth}; load average {' '.join(load)}):")
print(f"{'case':<14} {'p50':>9} {'p99':>9} {'p99.9':>9} {'max':>9} {'misses':>7}")
for c, v in cases.items():
    if "error" in v:
        print(f"{c:<14} {v['error']}")
    else:
        m = v.get("misses")
        print(f"{c:<14} " + " ".join(f"{v[k]/1e3:>9.1f}" for k in ["p50", "p99", "p999", "max"]) + f" {'' if m is None else m:>7}")
f = cases.get("zenoh-floor", {})
for c in ["link-event", "link-poll", "tunnel-inline"]:
    e = cases.get(c, {})
    if "p50" in f and "p50" in e:
        print(f"{c} / floor: p50 {e['p50']/f['p50']:.2f}x, p99 {e['p99']/f['p99']:.2f}x")
PY
