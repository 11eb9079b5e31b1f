#!/usr/bin/env bash
# scripts/two-hosts.sh SCENARIO OUT [--mode lockstep|realtime] [supervisor run flags]
#
# Two hosts on one machine: the plant side (supervisor, plant-proc, link-proc --plant; or
# plant-proc with the link in-process, TSM_TWO_HOSTS_PLANT_INPROCESS=1) in one fresh network
# namespace, the controller side (controller-proc --remote, link-proc; or controller-proc alone
# with the link in-process, TSM_TWO_HOSTS_INPROCESS=1) in another, joined by a veth pair. Each side has its own /dev/shm and /tmp/iceoryx2 (unshare -m and
# tmpfs), so nothing crosses through shared memory: only through the link, over the
# namespaces' own addresses. OUT is written as `supervisor run` writes it. The namespaces are
# removed on every exit path. Needs root (ip netns, mount).
#
# Flags of `supervisor run` pass through to the plant side; the link's go to both sides:
#   --link-tls DIR        DIR as made by scripts/link-certs.sh: DIR/plant here, DIR/controller there
#   --link-users DIR      user-password authentication: DIR/plant/users here, DIR/controller/users
#                         there (also made by scripts/link-certs.sh)
#   --link-proto tcp|udp  the link's transport (default tcp); with --link-tls, TCP runs TLS and
#                         UDP runs QUIC
# Environment:
#   TSM_RT_BIN_DIR        the binaries (default: target/release beside this script)
#   TSM_TWO_HOSTS_ID      a number that makes the namespace, veth and stack names unique (default: $$)
#   TSM_TWO_HOSTS_PORT    the port the plant side's link listens on (default 7447)
#   TSM_TWO_HOSTS_STATE   a file this script writes KEY=VALUE lines to (namespaces, veth, pids),
#                         for tests that cut the link or kill a side
#   TSM_TWO_HOSTS_CONTROLLER_ARGS  extra arguments of the remote controller-proc
#   TSM_TWO_HOSTS_INPROCESS=1  no link-proc on the controller side: controller-proc runs the
#                         link itself (--link-peer, --link-tls, --link-users)
#   TSM_TWO_HOSTS_PLANT_INPROCESS=1  no link-proc on the plant side: the supervisor runs with
#                         --link-inprocess, and plant-proc runs the link itself
#   TSM_TWO_HOSTS_CONTROLLER_SCENARIO  the controller side's scenario (default: OUT/scenario.toml,
#                         the resolved one the supervisor writes)
#   TSM_TWO_HOSTS_NETNS_MADE=1  the namespaces and veth of this id exist already (made by the
#                         caller with these names and addresses, as scripts/two-hosts-bench.sh
#                         does); use them and leave them
# Exit code: the supervisor's (2 when the namespaces cannot be made).
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
bin=${TSM_RT_BIN_DIR:-$here/../target/release}
[ $# -ge 2 ] || { echo "usage: scripts/two-hosts.sh SCENARIO OUT [--mode lockstep|realtime] [supervisor run flags]" >&2; exit 2; }
scenario=$1; out=$2; shift 2
for b in supervisor plant-proc controller-proc link-proc; do
    [ -x "$bin/$b" ] || { echo "two-hosts.sh: no $bin/$b (cargo build --release --features link-proc/zenoh)" >&2; exit 2; }
done
for t in ip unshare mount; do
    command -v $t >/dev/null || { echo "two-hosts.sh: $t is needed (iproute2, util-linux)" >&2; exit 2; }
done

id=${TSM_TWO_HOSTS_ID:-$$}
id=$((id % 60000))
nsp=tsmP$id; nsc=tsmC$id
vp=tvP$id; vc=tvC$id
a=$((id / 250 % 250)); b=$((id % 250))
ipp=10.$((100 + a % 100)).$b.1; ipc=10.$((100 + a % 100)).$b.2
port=${TSM_TWO_HOSTS_PORT:-7447}
name=two-hosts-$id
state=${TSM_TWO_HOSTS_STATE:-}

# The flags: the link's go to both sides (TLS and users: each its own files).
plant_flags=(); link_side=(); ctl_link=(); proto=tcp
while [ $# -gt 0 ]; do
    case $1 in
        --link-tls) plant_flags+=(--link-tls "$2/plant"); link_side+=(--tls "$2/controller")
            ctl_link+=(--link-tls "$2/controller"); shift 2 ;;
        --link-users) plant_flags+=(--link-users "$2/plant/users"); link_side+=(--users "$2/controller/users")
            ctl_link+=(--link-users "$2/controller/users"); shift 2 ;;
        --link-proto)
            case $2 in tcp|udp) proto=$2 ;; *) echo "two-hosts.sh: --link-proto is tcp or udp, not '$2'" >&2; exit 2 ;; esac
            shift 2 ;;
        --name) name=$2; shift 2 ;;
        *) plant_flags+=("$1"); shift ;;
    esac
done

made=${TSM_TWO_HOSTS_NETNS_MADE:-0}
pids=()
cleanup() {
    for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
    sleep 0.3
    for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null; done
    if [ "$made" != 1 ]; then
        ip netns del "$nsp" 2>/dev/null
        ip netns del "$nsc" 2>/dev/null
        ip link del "$vp" 2>/dev/null
    fi
    return 0
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

fail_ns() { echo "two-hosts.sh: cannot make the network namespaces: $1" >&2; exit 2; }
if [ "$made" = 1 ]; then
    ip -n "$nsp" link show "$vp" >/dev/null 2>&1 && ip -n "$nsc" link show "$vc" >/dev/null 2>&1 \
        || { echo "two-hosts.sh: TSM_TWO_HOSTS_NETNS_MADE=1 but there is no $vp in $nsp or no $vc in $nsc" >&2; exit 2; }
else
    ip netns add "$nsp" || fail_ns "ip netns add $nsp"
    ip netns add "$nsc" || fail_ns "ip netns add $nsc"
    ip link add "$vp" type veth peer name "$vc" || fail_ns "ip link add $vp type veth"
    ip link set "$vp" netns "$nsp" && ip link set "$vc" netns "$nsc" || fail_ns "ip link set netns"
    ip -n "$nsp" addr add "$ipp/24" dev "$vp" && ip -n "$nsc" addr add "$ipc/24" dev "$vc" || fail_ns "ip addr add"
    ip -n "$nsp" link set lo up; ip -n "$nsc" link set lo up
    ip -n "$nsp" link set "$vp" up && ip -n "$nsc" link set "$vc" up || fail_ns "ip link set up"
fi
mkdir -p /tmp/iceoryx2

if [ -n "$state" ]; then
    printf 'NS_PLANT=%s\nNS_CONTROLLER=%s\nVETH_PLANT=%s\nVETH_CONTROLLER=%s\nIP_PLANT=%s\nIP_CONTROLLER=%s\nPORT=%s\nPROTO=%s\nNAME=%s\n' \
        "$nsp" "$nsc" "$vp" "$vc" "$ipp" "$ipc" "$port" "$proto" "$name" > "$state"
fi

# A side: its own mount namespace with a private /dev/shm and /tmp/iceoryx2.
side() { # side NS COMMAND...
    local ns=$1; shift
    # exec: the background job's pid is the command's (the supervisor's, for the state file).
    exec ip netns exec "$ns" unshare -m --propagation private sh -c \
        'mount -t tmpfs -o size=512m tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp/iceoryx2 && exec "$@"' side "$@"
}

[ "${TSM_TWO_HOSTS_PLANT_INPROCESS:-0}" = 1 ] && plant_flags+=(--link-inprocess)

rm -f "$out/scenario.toml" 2>/dev/null
side "$nsp" "$bin/supervisor" run --scenario "$scenario" --out "$out" --name "$name" \
    --remote-controller --link-listen "$proto/$ipp:$port" "${plant_flags[@]}" &
sup=$!; pids+=("$sup")

# The controller side starts once the supervisor has written the resolved scenario.
for _ in $(seq 1 600); do
    [ -s "$out/scenario.toml" ] && break
    kill -0 "$sup" 2>/dev/null || break
    sleep 0.05
done
ctl_scenario=${TSM_TWO_HOSTS_CONTROLLER_SCENARIO:-$out/scenario.toml}
if [ -s "$ctl_scenario" ] && [ "${TSM_TWO_HOSTS_INPROCESS:-0}" = 1 ]; then
    # The link in controller-proc: no link-proc on this side.
    # shellcheck disable=SC2086
    side "$nsc" sh -c '
        ctl=
        trap '"'"'kill -TERM $ctl 2>/dev/null; sleep 0.3; kill -KILL $ctl 2>/dev/null; exit 143'"'"' TERM INT
        "$1/controller-proc" --name "$2" --scenario "$5" --remote --link-peer "$3" $4 $7 & ctl=$!
        [ -n "$6" ] && echo "CONTROLLER_PID=$ctl" >> "$6"
        wait $ctl' controller-side "$bin" "$name" "$proto/$ipp:$port" "${ctl_link[*]:-}" "$ctl_scenario" "$state" \
        "${TSM_TWO_HOSTS_CONTROLLER_ARGS:-}" &
    ctl=$!; pids+=("$ctl")
    [ -n "$state" ] && echo "CONTROLLER_SIDE_PID=$ctl" >> "$state"
elif [ -s "$ctl_scenario" ]; then
    # shellcheck disable=SC2086
    side "$nsc" sh -c '
        link=; ctl=
        trap '"'"'kill -TERM $ctl $link 2>/dev/null; sleep 0.3; kill -KILL $ctl $link 2>/dev/null; exit 143'"'"' TERM INT
        "$1/link-proc" --name "$2" --peer "$3" $4 & link=$!
        [ -n "$6" ] && echo "LINK_PID=$link" >> "$6"
        "$1/controller-proc" --name "$2" --scenario "$5" --remote --link-wake $7 & ctl=$!
        [ -n "$6" ] && echo "CONTROLLER_PID=$ctl" >> "$6"
        wait $ctl; rc=$?
        sleep 0.5; kill -TERM $link 2>/dev/null; wait $link
        exit $rc' controller-side "$bin" "$name" "$proto/$ipp:$port" "${link_side[*]:-}" "$ctl_scenario" "$state" \
        "${TSM_TWO_HOSTS_CONTROLLER_ARGS:-}" &
    ctl=$!; pids+=("$ctl")
    [ -n "$state" ] && echo "CONTROLLER_SIDE_PID=$ctl" >> "$state"
fi
[ -n "$state" ] && echo "SUPERVISOR_PID=$sup" >> "$state"

wait "$sup"; rc=$?
# The controller leaves on the plant's last state; give it a moment, then the trap ends it.
for _ in $(seq 1 60); do
    [ -n "${ctl:-}" ] && kill -0 "$ctl" 2>/dev/null || break
    sleep 0.05
done
exit $rc
