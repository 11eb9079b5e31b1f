#!/usr/bin/env bash
# scripts/tour.sh: the README's ten-minute tour, step by step, as a check that its commands run.
#
# Each step is the README's command with `./target/release` replaced by $BIN, and checks what
# that step shows (files written, exit codes). The real-time stacks are stopped with
# `supervisor stop` as soon as their step is done, so the whole tour takes about a minute with
# release binaries.
#
# Environment:
#   BIN          the directory of supervisor, plant-proc and controller-proc
#                (default: $TSM_RT_BIN_DIR, else target/release); e.g. BIN=target/debug
#   OUT          where the outputs go (default: out/tour)
#   TSM_PYTHON   a Python with the PyPI iceoryx2==0.10.0 bindings (default: target/py-venv/bin/python,
#                made with pip when missing, as the tour says)
# Exit code: 0 when every step did what the tour says, else the failing step's.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-${TSM_RT_BIN_DIR:-target/release}}
OUT=${OUT:-out/tour}
S="$BIN/supervisor"
[ -x "$S" ] || { echo "tour.sh: no $S (build first: cargo build --release)" >&2; exit 2; }
rm -rf "$OUT"
mkdir -p "$OUT"

step() { echo; echo "== tour: $*"; }
fail() { echo "tour.sh: $*" >&2; exit 1; }
# Waits until the stack NAME answers `supervisor status` (exit 0), for at most 60 s.
wait_running() {
    local name=$1 pid=$2
    for _ in $(seq 600); do
        if "$S" status --name "$name" >/dev/null 2>&1; then return 0; fi
        kill -0 "$pid" 2>/dev/null || fail "the stack $name ended before it answered status"
        sleep 0.1
    done
    fail "the stack $name did not answer status within 60 s"
}

step "1. simulate a thesis figure"
"$S" simulate --scenario scenarios/thesis/fig3_11.toml --out "$OUT/fig3_11"
test -s "$OUT/fig3_11/figures/tracking_joint1.png" || fail "no tracking figure"
test -s "$OUT/fig3_11/summary.json" || fail "no summary.json"

step "2. run the stack in real time"
"$S" run --scenario scenarios/default.toml --out "$OUT/rt" --name tour &
run_pid=$!
wait_running tour $run_pid

step "3. watch it"
"$S" status --name tour
"$S" stats --name tour
"$S" list

step "4. switch the law live"
"$S" switch --name tour --law ch4
"$S" stop --name tour
wait $run_pid || fail "supervisor run exited $?"
test -s "$OUT/rt/trace.csv" || fail "no trace.csv"
python3 -c 'import json, sys; sys.exit(json.load(open(sys.argv[1]))["ended_by"] != "stop command")' "$OUT/rt/summary.json" \
    || fail "the run did not end by the stop command"

step "5. sweep link delay and read the margin"
"$S" sweep --scenario scenarios/sweeps/standard_bl_1khz.toml \
    --vary link.delay_us=0:40000:4000 --vary law=ch3,ch4 --out "$OUT/sweep"
test -s "$OUT/sweep/sweep.csv" || fail "no sweep.csv"
test -s "$OUT/sweep/figures/max_e_norm_after_2s.png" || fail "no margin figure"

step "6. bring a Python controller"
PY=${TSM_PYTHON:-target/py-venv/bin/python}
if ! "$PY" -c 'import iceoryx2' 2>/dev/null; then
    python3 -m venv target/py-venv && target/py-venv/bin/pip install iceoryx2==0.10.0
    PY=target/py-venv/bin/python
fi
"$S" run --scenario scenarios/default.toml --out "$OUT/py" --name py1 --external controller --duration 3 &
py_run=$!
"$PY" clients/python/pd_controller.py --name py1
wait $py_run || fail "supervisor run with the Python controller exited $?"
test -s "$OUT/py/trace.csv" || fail "no trace.csv of the Python run"

step "7. record and inspect"
"$S" simulate --scenario scenarios/default.toml --out "$OUT/rec" --record "$OUT/rec/run.mcap"
"$S" inspect "$OUT/rec/run.mcap"
"$S" replay "$OUT/rec/run.mcap" --set ch4.kappa=30 --out "$OUT/replay"
test -s "$OUT/replay/replay_diff.csv" || fail "no replay_diff.csv"

echo
echo "tour.sh: every step ran (outputs in $OUT)"
