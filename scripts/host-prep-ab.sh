#!/usr/bin/env bash
# Host-preparation A/B runs: each setting against the machine's default,
# interleaved A B A B. Prints misses, stall events and lateness p99.9 per run.
set -u
SUP=${SUP:-./target/release/supervisor}
cd "$(dirname "$0")/.."
OUT=${OUT:-target/host-prep}; mkdir -p $OUT
# Whatever happens, put the machine back as it was.
ORIG_RT=$(cat /proc/sys/kernel/sched_rt_runtime_us)
declare -A ORIG_IRQ ORIG_KD
for f in /proc/irq/*/smp_affinity_list; do ORIG_IRQ[$f]=$(cat "$f"); done
for k in $(pgrep kdamond); do ORIG_KD[$k]=$(taskset -pc "$k" | sed 's/.*: //'); done
restore() {
  echo "$ORIG_RT" > /proc/sys/kernel/sched_rt_runtime_us
  for k in "${!ORIG_KD[@]}"; do taskset -pc "${ORIG_KD[$k]}" "$k" >/dev/null; done
  for f in "${!ORIG_IRQ[@]}"; do echo "${ORIG_IRQ[$f]}" > "$f" 2>/dev/null; done
}
trap restore EXIT
one() { # label, args...
  local label=$1; shift
  local d=$OUT/$label-$(date +%s%N)
  $SUP run --scenario scenarios/default.toml --no-figures --quiet --out $d "$@" >/dev/null 2>$d.err
  python3 - "$label" "$d" <<'PY'
import json,sys
s=json.load(open(sys.argv[2]+"/summary.json"))
print(f"{sys.argv[1]:<22} ticks {s['ticks']:>6} misses {s['deadline_misses']:>5} stalls {s['stall_count']:>3} skipped {s['ticks_skipped']:>5} lateness p99.9 {s['tick_jitter_ns']['p999']/1e3:>9.1f} us  max {s['tick_jitter_ns']['max']/1e3:>9.1f} us  sup_cpu {s['supervisor_cpu_per_s']*1e3:.2f} ms/s  load {open('/proc/loadavg').read().split()[0]}")
PY
}
case "${1:-all}" in
throttle|all)
  echo "== RT throttling: SCHED_FIFO 80, plant spin, controller hybrid, 1 kHz, 10 s"
  orig=$(cat /proc/sys/kernel/sched_rt_runtime_us)
  for i in 1 2; do
    echo $orig > /proc/sys/kernel/sched_rt_runtime_us
    one "throttle-$orig" --rate 1000 --duration 10 --set realtime.fifo_priority=80 --set realtime.plant_wait=spin --set realtime.controller_wait=hybrid
    echo -1 > /proc/sys/kernel/sched_rt_runtime_us
    one "throttle-off" --rate 1000 --duration 10 --set realtime.fifo_priority=80 --set realtime.plant_wait=spin --set realtime.controller_wait=hybrid
  done
  echo $orig > /proc/sys/kernel/sched_rt_runtime_us
  ;;&
kdamond|all)
  echo "== kdamond.0 off the plant's core (taskset to CPU 1), 2 kHz spin, 20 s"
  k=$(pgrep kdamond | head -1)
  for i in 1 2; do
    taskset -pc 0,1 $k >/dev/null; one "kdamond-0,1" --rate 2000 --duration 20 --wait spin
    taskset -pc 1 $k >/dev/null; one "kdamond-1" --rate 2000 --duration 20 --wait spin
  done
  taskset -pc 0,1 $k >/dev/null
  ;;&
irq|all)
  echo "== device IRQs off the plant's core (smp_affinity_list 1), 2 kHz spin, 20 s"
  for i in 1 2; do
    for f in /proc/irq/*/smp_affinity_list; do echo 0-1 > $f 2>/dev/null; done; one "irqs-0-1" --rate 2000 --duration 20 --wait spin
    for f in /proc/irq/*/smp_affinity_list; do echo 1 > $f 2>/dev/null; done; one "irqs-1" --rate 2000 --duration 20 --wait spin
  done
  for f in /proc/irq/*/smp_affinity_list; do echo 0-1 > $f 2>/dev/null; done
  ;;
esac
