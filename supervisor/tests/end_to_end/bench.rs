//! `supervisor bench --quick` as a user runs it: bench.json's shape (all six kinds, finite
//! figures, ordered percentiles), the stack's comparisons with the paced pair and the other
//! floors and the three targets' verdicts recomputed from the same json, the interleaved blocks
//! and stall events, the plots, `--find-max-rate`, and exit code 2 for bad arguments. Whether
//! the stack meets the targets is reported by the bench, never asserted here. They run alone (`common::serial`): a bench spins both cores.

use crate::common;
use common::{check_percentiles, root, supervisor, tmp};

use serde_json::Value;

/// Every number anywhere in `v` is finite (serde_json cannot even hold NaN, but a figure
/// could be an absurd float where an integer count was meant).
fn all_finite(v: &Value, at: &str) {
    match v {
        Value::Number(n) => assert!(n.as_f64().is_some_and(f64::is_finite), "{at}: {n}"),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| all_finite(x, &format!("{at}[{i}]"))),
        Value::Object(m) => m.iter().for_each(|(k, x)| all_finite(x, &format!("{at}.{k}"))),
        _ => {}
    }
}

/// `a` and `b` agree to a relative 1e-9 (json round trips f64 exactly, but be lenient).
fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1.0)
}

/// The comparison `v` of a stack case with a floor at percentile `p`: its values are the two
/// cases', and it is the ratio where the floor reaches the threshold, else the excess in µs.
fn check_versus(v: &Value, stack: &Value, floor: &Value, p: &str, min_floor_ns: u64, at: &str) {
    let s = stack[p].as_u64().unwrap_or_else(|| panic!("{at}: stack {p}: {stack}"));
    let f = floor[p].as_u64().unwrap_or_else(|| panic!("{at}: floor {p}: {floor}"));
    assert_eq!(v["stack_ns"].as_u64(), Some(s), "{at}: {v}");
    assert_eq!(v["floor_ns"].as_u64(), Some(f), "{at}: {v}");
    if f >= min_floor_ns {
        let r =
            v["ratio"].as_f64().unwrap_or_else(|| panic!("{at}: floor {f} ns ≥ {min_floor_ns} ns, so a ratio: {v}"));
        assert!(close(r, s as f64 / f as f64), "{at}: ratio {r} ≠ {s}/{f}");
        assert!(v["excess_us"].is_null(), "{at}: {v}");
    } else {
        let e = v["excess_us"]
            .as_f64()
            .unwrap_or_else(|| panic!("{at}: floor {f} ns < {min_floor_ns} ns, so the excess: {v}"));
        assert!(close(e, (s as f64 - f as f64) / 1e3), "{at}: excess {e} ≠ ({s} − {f}) / 1000");
        assert!(v["ratio"].is_null(), "{at}: {v}");
    }
}

/// Stall events of a paced case: each in a block that ran, at a tick of it, longer than ten
/// periods, and as many per block as the block counts.
fn check_stalls(c: &Value, blocks: u64, label: &str) {
    let period_ms = 1e3 / c["rate_hz"].as_f64().unwrap();
    let events = c["stalls"].as_array().unwrap_or_else(|| panic!("{label}: no `stalls` array: {c}"));
    let per_block: Vec<u64> = match c["blocks"].as_array() {
        Some(b) => b.iter().map(|b| b["ticks"].as_u64().unwrap()).collect(),
        None => vec![c["ticks"].as_u64().unwrap()],
    };
    for e in events {
        let block = e["block"].as_u64().unwrap_or_else(|| panic!("{label}: {e}"));
        assert!(block < blocks.max(1), "{label}: {e}");
        let tick = e["tick"].as_u64().unwrap();
        assert!(tick >= 1 && tick < per_block[block as usize], "{label}: {e}");
        let (start, dur, periods) =
            (e["start_ms"].as_f64().unwrap(), e["duration_ms"].as_f64().unwrap(), e["periods"].as_f64().unwrap());
        assert!(dur > 10.0 * period_ms * (1.0 - 1e-9), "{label}: a stall is longer than 10 periods: {e}");
        assert!(periods > 10.0 && close(periods, dur / period_ms), "{label}: {e}");
        // It starts at the previous tick's wake-up: not before that tick was due.
        assert!(start >= (tick - 1) as f64 * period_ms * (1.0 - 1e-9), "{label}: {e}");
    }
    if let Some(bl) = c["blocks"].as_array() {
        let dropped = c["stalls_dropped"].as_u64().unwrap_or(0);
        let counted: u64 = bl.iter().map(|b| b["stalls"].as_u64().unwrap()).sum();
        assert_eq!(counted, events.len() as u64 + dropped, "{label}: block stall counts vs events");
    }
}

#[test]
fn quick_bench_writes_all_six_kinds_with_ordered_percentiles() {
    let _g = common::serial();
    let out = tmp("quick");
    let o = supervisor().current_dir(root()).args(["bench", "--quick", "--out"]).arg(&out).output().unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let code = o.status.code();
    assert!(matches!(code, Some(0 | 1)), "exit {code:?}\n{stdout}\n{stderr}");
    let text =
        std::fs::read_to_string(out.join("bench.json")).unwrap_or_else(|e| panic!("no bench.json ({e})\n{stderr}"));
    let bench: Value = serde_json::from_str(&text).unwrap();
    all_finite(&bench, "bench");

    let m = &bench["machine"];
    assert!(m["cores"].as_u64().is_some_and(|c| c >= 1), "{m}");
    for key in ["kernel", "cpu_model"] {
        assert!(m[key].as_str().is_some_and(|s| !s.is_empty()), "machine.{key}: {m}");
    }
    for key in ["sched_fifo", "mlockall", "pinned"] {
        assert!(m[key].is_boolean(), "machine.{key}: {m}");
    }

    let cases = bench["cases"].as_array().unwrap();
    let blocks = bench["settings"]["blocks"].as_u64().unwrap();
    assert_eq!(blocks, 2, "--quick interleaves two blocks");
    let min_floor = m["ratio_floor_min_ns"].as_u64().unwrap();
    let resolution = m["clock_resolution_ns"].as_u64().unwrap();
    assert!(resolution >= 1 && min_floor >= 1000 && min_floor >= 20 * resolution, "{m}");
    for kind in ["stack", "timer", "transport", "hardware", "pair", "anchor"] {
        let of_kind: Vec<&Value> = cases.iter().filter(|c| c["kind"] == kind).collect();
        // --quick: rates 1000 and 5000, waits spin and hybrid; the anchor once per run.
        let expected = match kind {
            "stack" | "timer" | "pair" => 4,
            "anchor" => 1,
            _ => 2,
        };
        assert_eq!(of_kind.len(), expected, "{kind} cases: {of_kind:?}");
        for c in of_kind {
            let label = format!("{kind} {} {}", c["rate_hz"], c["wait"]);
            assert!(matches!(c["wait"].as_str(), Some("spin" | "hybrid")), "{label}");
            for key in ["rate_hz", "misses", "ticks"] {
                assert!(c.get(key).is_some(), "{label}: no `{key}`");
            }
            // No case may fail, the stack's included: `cargo test --workspace` builds
            // plant-proc and controller-proc beside the supervisor (their own CLI tests make
            // cargo build them), so a stack case that cannot run is a failure, never a skip.
            assert!(c.get("error").is_none(), "{label} failed: {}\nexit {code:?}\n{stdout}\n{stderr}", c["error"]);
            assert!(c["ticks"].as_u64().is_some_and(|t| t > 0), "{label}: {c}");
            match kind {
                "stack" | "timer" | "pair" => {
                    assert!(c["rate_hz"].as_u64().is_some_and(|r| r == 1000 || r == 5000), "{label}");
                    assert!(c["misses"].as_u64().is_some_and(|m| m <= c["ticks"].as_u64().unwrap()), "{label}");
                    check_percentiles(c, "lateness_ns", &label);
                    check_stalls(c, blocks, &label);
                }
                _ => {
                    assert!(c["rate_hz"].is_null(), "{label}");
                    assert!(c["misses"].is_null(), "{label}");
                    check_percentiles(c, "roundtrip_ns", &label);
                }
            }
            if matches!(kind, "stack" | "pair") {
                // Interleaved: `blocks` blocks each, their ticks and misses adding up.
                let bl = c["blocks"].as_array().unwrap_or_else(|| panic!("{label}: no blocks: {c}"));
                assert_eq!(bl.len() as u64, blocks, "{label}");
                for (i, b) in bl.iter().enumerate() {
                    assert_eq!(b["index"].as_u64(), Some(i as u64), "{label}: {b}");
                }
                let sum = |k: &str| bl.iter().map(|b| b[k].as_u64().unwrap()).sum::<u64>();
                assert_eq!(sum("ticks"), c["ticks"].as_u64().unwrap(), "{label}");
                assert_eq!(sum("misses"), c["misses"].as_u64().unwrap(), "{label}");
                check_percentiles(c, "roundtrip_ns", &label);
            }
            if kind == "pair" {
                let sizes = c["sample_bytes"].as_array().unwrap_or_else(|| panic!("{label}: no sample_bytes"));
                assert_eq!(sizes.len(), 2, "{label}");
            }
            if kind == "stack" {
                check_percentiles(c, "compute_ns", &label);
                let pair = cases
                    .iter()
                    .find(|p| p["kind"] == "pair" && p["rate_hz"] == c["rate_hz"] && p["wait"] == c["wait"])
                    .unwrap_or_else(|| panic!("{label}: no pair case beside it"));
                // Pair and stack blocks alternate: pair i, stack i, pair i+1, …
                let starts = |x: &Value| -> Vec<f64> {
                    x["blocks"].as_array().unwrap().iter().map(|b| b["started_s"].as_f64().unwrap()).collect()
                };
                let (ps, ss) = (starts(pair), starts(c));
                for i in 0..ps.len() {
                    assert!(ps[i] < ss[i], "{label}: pair block {i} runs before stack block {i}: {ps:?} {ss:?}");
                    if i + 1 < ps.len() {
                        assert!(ss[i] < ps[i + 1], "{label}: stack block {i} before pair block {}", i + 1);
                    }
                }
                let r = &c["ratios"];
                let f = &c["floors"];
                // pair + compute and transport + compute, percentile by percentile.
                let plus_compute = |floor: &Value| -> Value {
                    let mut sum = serde_json::Map::new();
                    for p in ["p50", "p99", "p999"] {
                        let (a, k) = (floor["roundtrip_ns"][p].as_u64().unwrap(), c["compute_ns"][p].as_u64().unwrap());
                        sum.insert(p.into(), (a + k).into());
                    }
                    Value::Object(sum)
                };
                let transport = cases.iter().find(|f| f["kind"] == "transport" && f["wait"] == c["wait"]).unwrap();
                let floor_of = |kind: &str| {
                    cases
                        .iter()
                        .find(|f| {
                            f["kind"] == kind
                                && f["wait"] == c["wait"]
                                && (kind != "timer" || f["rate_hz"] == c["rate_hz"])
                        })
                        .unwrap()
                };
                let (pair_pc, transport_pc) = (plus_compute(pair), plus_compute(transport));
                for (section, key, quantity, floor) in [
                    (r, "roundtrip_vs_pair", "roundtrip_ns", &pair["roundtrip_ns"]),
                    (r, "lateness_vs_pair", "lateness_ns", &pair["lateness_ns"]),
                    (r, "roundtrip_vs_pair_plus_compute", "roundtrip_ns", &pair_pc),
                    (f, "roundtrip_vs_transport", "roundtrip_ns", &transport["roundtrip_ns"]),
                    (f, "roundtrip_vs_transport_plus_compute", "roundtrip_ns", &transport_pc),
                    (f, "roundtrip_vs_hardware", "roundtrip_ns", &floor_of("hardware")["roundtrip_ns"]),
                    (f, "lateness_vs_timer", "lateness_ns", &floor_of("timer")["lateness_ns"]),
                ] {
                    for p in ["p50", "p99", "p999"] {
                        let at = format!("{label}: {key}.{p}");
                        check_versus(&section[key][p], &c[quantity], floor, p, min_floor, &at);
                    }
                }
                let timer = floor_of("timer");
                let mt = &f["misses_vs_timer"];
                let (tm, tt) = (timer["misses"].as_u64().unwrap(), timer["ticks"].as_u64().unwrap());
                assert_eq!(
                    (mt["stack"].as_u64(), mt["timer"].as_u64()),
                    (c["misses"].as_u64(), Some(tm)),
                    "{label}: {mt}"
                );
                let stack_pct = 100.0 * c["misses"].as_f64().unwrap() / c["ticks"].as_f64().unwrap();
                assert!(
                    close(mt["excess_pct"].as_f64().unwrap(), stack_pct - 100.0 * tm as f64 / tt as f64),
                    "{label}: {mt}"
                );
                let mv = &r["misses_vs_pair"];
                let (sm, pm) = (c["misses"].as_u64().unwrap(), pair["misses"].as_u64().unwrap());
                let (st, pt) = (c["ticks"].as_u64().unwrap(), pair["ticks"].as_u64().unwrap());
                assert_eq!((mv["stack"].as_u64(), mv["pair"].as_u64()), (Some(sm), Some(pm)), "{label}: {mv}");
                let (sp, pp) = (100.0 * sm as f64 / st as f64, 100.0 * pm as f64 / pt as f64);
                assert!(close(mv["excess_pct"].as_f64().unwrap(), sp - pp), "{label}: {mv}");
                match mv["ratio"].as_f64() {
                    Some(x) => assert!(pm >= 10 && close(x, sm as f64 / pm as f64), "{label}: {mv}"),
                    None => assert!(pm < 10, "{label}: the pair missed {pm} ticks, so a ratio: {mv}"),
                }
                // The pair against itself: its halves (even- and odd-numbered blocks) add up
                // to its blocks, and the spread and verdicts are theirs.
                let pb = pair["blocks"].as_array().unwrap();
                let halves =
                    pair["halves"].as_array().unwrap_or_else(|| panic!("{label}: pair without halves: {pair}"));
                let mut shares = Vec::new();
                for (h, half) in halves.iter().enumerate() {
                    let of_half = || pb.iter().filter(|b| b["index"].as_u64().unwrap() % 2 == h as u64);
                    let sum = |k: &str| of_half().map(|b| b[k].as_u64().unwrap()).sum::<u64>();
                    assert_eq!(half["blocks"].as_u64(), Some(of_half().count() as u64), "{label}: {half}");
                    assert_eq!(
                        (half["ticks"].as_u64(), half["misses"].as_u64()),
                        (Some(sum("ticks")), Some(sum("misses")))
                    );
                    for p in ["roundtrip_p50_ns", "roundtrip_p99_ns"] {
                        assert!(half[p].as_u64().is_some_and(|p| p > 0), "{label}: {p} of {half}");
                    }
                    shares.push(100.0 * sum("misses") as f64 / sum("ticks") as f64);
                }
                let ps = &r["pair_self"];
                let spread = (shares[0] - shares[1]).abs();
                assert!(close(ps["misses_spread_pct"].as_f64().unwrap(), spread), "{label}: {ps} vs {spread}");
                assert_eq!(ps["misses_margin_resolved"].as_bool(), Some(spread <= 0.01 + 1e-9), "{label}: {ps}");
                let mut rt_resolved = Vec::new();
                for p in ["p50", "p99"] {
                    let of_halves: Vec<f64> =
                        halves.iter().map(|h| h[format!("roundtrip_{p}_ns")].as_f64().unwrap()).collect();
                    let x = of_halves[0].max(of_halves[1]) / of_halves[0].min(of_halves[1]);
                    assert!(close(ps[format!("roundtrip_{p}_spread")].as_f64().unwrap(), x), "{label}: {ps}");
                    let resolved = ps[format!("roundtrip_{p}_margin_resolved")].as_bool();
                    assert_eq!(resolved, Some(x <= 1.2), "{label}: {ps}");
                    rt_resolved.push(x <= 1.2);
                }
                assert!(
                    c["blocks"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .all(|b| b["roundtrip_p99_ns"].as_u64().is_some_and(|p| p > 0)),
                    "{label}: every stack block has its p99: {c}"
                );
                // The three targets, recomputed: round trip p50 and p99 ≤ 1.2 × (pair + compute),
                // unresolved where the pair's halves there are more than 1.2× apart; misses −
                // pair's ≤ max(0.01 %, the halves' spread) of ticks.
                let t = &c["targets"];
                let mut keys: Vec<&String> = t.as_object().unwrap().keys().collect();
                keys.sort();
                assert_eq!(keys, ["misses", "roundtrip_p50", "roundtrip_p99"], "{label}: exactly the three: {t}");
                for (i, p) in ["p50", "p99"].iter().enumerate() {
                    let at = |x: &Value, q: &str| x[q][p].as_f64().unwrap();
                    let limit = 1.2 * (at(pair, "roundtrip_ns") + at(c, "compute_ns"));
                    let target = &t[format!("roundtrip_{p}")];
                    assert!(close(target["limit_ns"].as_f64().unwrap(), limit), "{label}: {target}");
                    let want = match (rt_resolved[i], at(c, "roundtrip_ns") <= limit) {
                        (false, _) => "unresolved",
                        (true, true) => "met",
                        (true, false) => "missed",
                    };
                    assert_eq!(target["verdict"], want, "{label}: {target}");
                }
                let margin = spread.max(0.01);
                assert!(close(t["misses"]["margin_pct"].as_f64().unwrap(), margin), "{label}: {t}");
                let want = if sp - pp <= margin + 1e-9 { "met" } else { "missed" };
                assert_eq!(t["misses"]["verdict"], want, "{label}: {t}");
            }
        }
    }
    assert_eq!(code, Some(0), "every case ran, so the exit code is 0\n{stderr}");
    // The transport floor against the anchor (iceoryx2's own loop) of the same run.
    let anchor = cases.iter().find(|c| c["kind"] == "anchor").unwrap();
    assert_eq!(anchor["wait"], "spin");
    let anchor_p50 = anchor["roundtrip_ns"]["p50"].as_f64().unwrap();
    assert!(anchor_p50 > 0.0, "{anchor}");
    for t in cases.iter().filter(|c| c["kind"] == "transport") {
        let x = t["p50_vs_anchor"].as_f64().unwrap_or_else(|| panic!("no p50_vs_anchor: {t}"));
        assert!(close(x, t["roundtrip_ns"]["p50"].as_f64().unwrap() / anchor_p50), "{t}");
    }
    assert!(stdout.contains("transport floor against the anchor"), "{stdout}");

    assert!(stdout.contains("p99.99") && stdout.contains("transport") && stdout.contains("hardware"), "{stdout}");
    assert!(stdout.contains("roundtrip / pair") && stdout.contains("misses / pair"), "{stdout}");
    // The targets at a glance: one line per rate × wait, its three verdicts those of bench.json,
    // the supervisor's share of a core and the misses beside them.
    let lines: Vec<&str> = stdout.lines().collect();
    let head = lines
        .iter()
        .position(|l| l.starts_with("targets, against the paced pair"))
        .unwrap_or_else(|| panic!("no targets section: {stdout}"));
    let word = |v: &Value| match v.as_str() {
        Some("missed") => "MISSED".to_string(),
        Some(w) => w.to_string(),
        None => panic!("a verdict is a word: {v}"),
    };
    let stacks: Vec<&Value> = cases.iter().filter(|c| c["kind"] == "stack").collect();
    for (c, line) in stacks.iter().zip(&lines[head + 2..]) {
        let t = &c["targets"];
        let want = [
            c["rate_hz"].to_string(),
            word(&c["wait"]),
            word(&t["roundtrip_p50"]["verdict"]),
            word(&t["roundtrip_p99"]["verdict"]),
            word(&t["misses"]["verdict"]),
        ];
        let got: Vec<String> = line.split_whitespace().take(5).map(str::to_string).collect();
        assert_eq!(got, want, "{line}");
        let cpu = c["supervisor_cpu_per_s"].as_f64().unwrap_or_else(|| panic!("no supervisor_cpu_per_s: {c}"));
        assert!(line.contains(&format!("{:.2} % ({:.1} ms/s)", 100.0 * cpu, 1e3 * cpu)), "{line}");
        assert!(line.contains(&format!("{} / ", c["misses"])), "{line}");
    }
    let plus_compute: Vec<&str> = stdout.lines().filter(|l| l.contains("roundtrip / (pair + compute)")).collect();
    assert_eq!(plus_compute.len(), 4, "{stdout}");
    assert!(plus_compute.iter().all(|l| l.contains("p50 ≤ 1.2×: ") && l.contains("p99 ≤ 1.2×: ")), "{stdout}");
    // Each stack's misses line gives the margin, how far the pair's halves differ, and the
    // verdict.
    let misses_lines: Vec<&str> = stdout.lines().filter(|l| l.contains("misses / pair")).collect();
    assert_eq!(misses_lines.len(), 4, "{stdout}");
    for (c, l) in stacks.iter().zip(misses_lines) {
        let t = &c["targets"]["misses"];
        let spread = c["ratios"]["pair_self"]["misses_spread_pct"].as_f64().unwrap();
        let said = format!(
            "; margin {:.3} % (pair against itself: its halves differ by {spread:.3} %): {}",
            t["margin_pct"].as_f64().unwrap(),
            word(&t["verdict"])
        );
        assert!(l.ends_with(&said), "{l}\n{said}");
    }
    // Every comparison cell is a ratio (×) or an excess (µs), never a bare number.
    let rows: Vec<&str> =
        stdout.lines().filter(|l| l.contains("roundtrip / pair") || l.contains("lateness / pair")).collect();
    assert_eq!(rows.len(), 8, "{stdout}");
    for row in rows {
        // The three cells right after the row's name; the note after them may quote ratios of
        // its own.
        let after_name = row.split_once(" / pair").map_or("", |(_, rest)| rest);
        let cells: Vec<&str> = after_name.split_whitespace().take(3).collect();
        assert!(
            cells.len() == 3 && cells.iter().all(|w| w.ends_with('×') || w.ends_with("µs")),
            "p50, p99, p99.9 as ratio or excess: {row}"
        );
    }
    for f in ["roundtrip_spin.png", "lateness_hybrid.png", "misses.png"] {
        let bytes = std::fs::read(out.join("figures").join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{f}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_arguments_exit_2() {
    let _g = common::serial();
    let out = tmp("bench-bad");
    for args in [
        &["--rates", "0"][..],
        &["--wait", "nap"],
        &["--duration", "-1"],
        &["--ticks", "10", "--duration", "1"],
        &["--scenario", "/nonexistent/scenario.toml"],
        &["--blocks", "0"],
        &["--rate-duration", "1"],
    ] {
        let o = supervisor().arg("bench").args(args).arg("--out").arg(&out).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
        assert!(!String::from_utf8_lossy(&o.stderr).trim().is_empty(), "{args:?}");
    }
    assert!(!out.join("bench.json").exists());
}

/// The transport floor exchanges the scenario arm's samples: for the Panda (7 joints) the
/// 7-joint state and torque, as the stack would, not the two-link's.
#[test]
fn the_transport_floor_carries_the_scenario_arms_samples() {
    let _g = common::serial();
    use tsm_wire::ipc::{StateSample, TorqueSample};
    for (scenario, bytes) in [
        ("scenarios/default.toml", [size_of::<StateSample<2>>(), size_of::<TorqueSample<2>>()]),
        ("scenarios/robots/panda_ch4_bl.toml", [size_of::<StateSample<7>>(), size_of::<TorqueSample<7>>()]),
    ] {
        let out = tmp("floor-dof");
        let o = supervisor()
            .current_dir(root())
            .args(["bench", "--quick", "--no-stack", "--no-figures", "--wait", "spin", "--scenario", scenario, "--out"])
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{scenario}: {}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
        let transport: Vec<&Value> =
            v["cases"].as_array().unwrap().iter().filter(|c| c["kind"] == "transport").collect();
        assert_eq!(transport.len(), 1, "{scenario}");
        let got: Vec<usize> = transport[0]["sample_bytes"]
            .as_array()
            .unwrap_or_else(|| panic!("{scenario}: no sample_bytes"))
            .iter()
            .map(|b| b.as_u64().unwrap() as usize)
            .collect();
        assert_eq!(got, bytes, "{scenario}");
        assert!(transport[0]["ticks"].as_u64().unwrap() > 0, "{scenario}: no round trip measured");
    }
}

/// `--find-max-rate` with a tiny per-rate duration: max_rate.json and its figure, every step
/// judged by the documented rule (recomputed here from its own numbers), the highest
/// sustainable rates read off the steps, and the stack's never above the pair's.
#[test]
fn find_max_rate_reports_knees_consistent_with_its_steps() {
    let _g = common::serial();
    let out = tmp("knee");
    let o = supervisor()
        .current_dir(root())
        .args(["bench", "--find-max-rate", "--rates", "1000,2000", "--rate-duration", "0.2", "--blocks", "2"])
        .args(["--wait", "spin", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stdout}\n{stderr}");
    let v: Value = serde_json::from_str(&std::fs::read_to_string(out.join("max_rate.json")).unwrap()).unwrap();
    all_finite(&v, "max_rate");
    assert_eq!(v["rate_duration_s"].as_f64(), Some(0.2));
    let margin = v["margin_pct"].as_f64().unwrap();
    assert_eq!(margin, 0.01);
    let waits = v["waits"].as_array().unwrap();
    assert_eq!(waits.len(), 1);
    let w = &waits[0];
    assert_eq!(w["wait"], "spin");
    let steps = w["steps"].as_array().unwrap();
    assert!(!steps.is_empty() && steps[0]["rate_hz"] == 1000, "{w}");
    let rates: Vec<u64> = steps.iter().map(|s| s["rate_hz"].as_u64().unwrap()).collect();
    assert!(rates.windows(2).all(|r| r[0] < r[1]), "{rates:?}");
    assert!(rates.iter().all(|&r| (1000..=2000).contains(&r)), "{rates:?}");
    let (mut stack_fail, mut pair_fail) = (None::<u64>, None::<u64>);
    let mut resolved_rates = 0u64;
    let stack_rates = |ok: bool| steps.iter().filter(move |s| s["stack_ok"].as_bool() == Some(ok));
    let stack_sustained = stack_rates(true).map(|s| s["rate_hz"].as_u64().unwrap()).max();
    let stack_failed_somewhere = stack_rates(false).next().is_some();
    for s in steps {
        assert!(s.get("error").is_none(), "{s}");
        let rate = s["rate_hz"].as_u64().unwrap();
        let (pm, pt) = (s["pair_misses"].as_u64().unwrap(), s["pair_ticks"].as_u64().unwrap());
        assert_eq!(pt, (0.2 * rate as f64).round() as u64, "{s}");
        let pp = 100.0 * pm as f64 / pt as f64;
        assert!(close(s["pair_miss_pct"].as_f64().unwrap(), pp), "{s}");
        let pair_ok = pp <= margin + 1e-9;
        assert_eq!(s["pair_ok"].as_bool(), Some(pair_ok), "{s}");
        // The pair against itself at this rate, recomputed from its halves (one block each).
        let halves = s["pair_halves"].as_array().unwrap_or_else(|| panic!("no pair_halves: {s}"));
        let field = |h: &Value, k: &str| h[k].as_u64().unwrap_or_else(|| panic!("{k} of {h}"));
        assert_eq!(halves.len(), 2, "{s}");
        assert!(halves.iter().all(|h| field(h, "blocks") == 1), "{s}");
        assert_eq!(halves.iter().map(|h| field(h, "ticks")).sum::<u64>(), pt, "{s}");
        assert_eq!(halves.iter().map(|h| field(h, "misses")).sum::<u64>(), pm, "{s}");
        let half_pct: Vec<f64> =
            halves.iter().map(|h| 100.0 * field(h, "misses") as f64 / field(h, "ticks") as f64).collect();
        let ps = &s["pair_self"];
        for (i, x) in half_pct.iter().enumerate() {
            assert!(close(ps["misses_pct"][i].as_f64().unwrap(), *x), "{s}");
        }
        let spread = (half_pct[0] - half_pct[1]).abs();
        assert!(close(ps["misses_spread_pct"].as_f64().unwrap(), spread), "{s}");
        let resolved = spread <= margin + 1e-9;
        assert_eq!(ps["misses_margin_resolved"].as_bool(), Some(resolved), "{s}");
        resolved_rates += u64::from(resolved);
        let row = stdout
            .lines()
            .find(|l| l.split_whitespace().take(2).eq(["spin", rate.to_string().as_str()]))
            .unwrap_or_else(|| panic!("no table row for {rate} Hz: {stdout}"));
        let verdict = if resolved { "within the margin" } else { "wider than the margin: unresolved here" };
        assert!(row.contains(&format!("pair against itself: its halves differ by {spread:.3} % ({verdict})")), "{row}");
        if !pair_ok && pair_fail.is_none() {
            pair_fail = Some(rate);
        }
        if let Some(sm) = s["stack_misses"].as_u64() {
            let st = s["stack_ticks"].as_u64().unwrap();
            assert!(st > 0 && sm <= st, "{s}");
            let sp = 100.0 * sm as f64 / st as f64;
            assert!(close(s["excess_pct"].as_f64().unwrap(), sp - pp), "{s}");
            let ok = pair_ok && sp - pp <= margin + 1e-9;
            assert_eq!(s["stack_ok"].as_bool(), Some(ok), "{s}");
            if !ok && stack_fail.is_none() {
                stack_fail = Some(rate);
            }
        } else {
            // The stack is left out only where its knee is already bracketed below: above the
            // highest rate it sustained, once it has failed at some rate (above its first failure
            // as the ladder goes on with the pair alone, or between its knee's two rates when the
            // pair's knee is bisected there, with the pair alone).
            assert!(s["stack_ok"].is_null() && stack_failed_somewhere, "{s}");
            assert!(stack_sustained.is_none_or(|m| m < rate), "{s} (the stack sustained {stack_sustained:?})");
        }
    }
    let highest_ok = |key: &str, fail: Option<u64>| {
        steps
            .iter()
            .filter(|s| s[key].as_bool() == Some(true) && fail.is_none_or(|f| s["rate_hz"].as_u64().unwrap() < f))
            .map(|s| s["rate_hz"].as_u64().unwrap())
            .max()
    };
    assert_eq!(w["stack_first_failed_hz"].as_u64(), stack_fail, "{w}");
    assert_eq!(w["pair_first_failed_hz"].as_u64(), pair_fail, "{w}");
    let (stack_max, pair_max) = (w["stack_max_rate_hz"].as_u64(), w["pair_max_rate_hz"].as_u64());
    assert_eq!(stack_max, highest_ok("stack_ok", stack_fail), "{w}");
    assert_eq!(pair_max, highest_ok("pair_ok", pair_fail), "{w}");
    if let Some(s) = stack_max {
        assert!(pair_max.is_some_and(|p| s <= p), "the stack never sustains more than the pair: {w}");
    }
    assert!(stdout.contains("the stack sustains up to") && stdout.contains("the pair up to"), "{stdout}");
    let rates = if steps.len() == 1 { "rate" } else { "rates" };
    let counted =
        format!("the pair against itself resolved the 0.01 % margin at {resolved_rates} of {} {rates}", steps.len());
    assert!(stdout.contains(&counted), "{counted}: {stdout}");
    let png = std::fs::read(out.join("figures").join("max_rate.png")).unwrap();
    assert!(png.starts_with(b"\x89PNG"));
    let _ = std::fs::remove_dir_all(&out);
}

/// `bench --foxglove`: the stack case runs watched, a viewer subscribed to every channel of
/// the stack's Foxglove server for the whole block, and its case says what the viewer read and
/// what the server served. (What watching costs is measured on a quiet machine, never here.)
#[test]
fn a_watched_bench_has_a_viewer_on_every_channel() {
    let _g = common::serial();
    let out = tmp("bench-foxglove");
    let o = supervisor()
        .current_dir(root())
        .args(["bench", "--foxglove", "--rates", "1000", "--wait", "hybrid", "--duration", "1", "--blocks", "1"])
        .args(["--no-figures", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    let v: Value = serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    let stack = v["cases"].as_array().unwrap().iter().find(|c| c["kind"] == "stack").expect("a stack case");
    assert_eq!(stack["error"], Value::Null, "{stack}\n{stderr}");
    let w = &stack["viewer"];
    eprintln!("watched stack case: viewer {w}, misses {}, round trip {}", stack["misses"], stack["roundtrip_ns"]);
    assert_eq!(w["channels"], 6, "/state, /torque, /diagnostics, /timing, /events, /scene: {w}");
    assert_eq!(w["served"], 100, "1 s at 1 kHz served at 100 Hz: {w}");
    let frames = w["frames"].as_u64().unwrap();
    assert!(frames >= 5 * 90, "the viewer read the rows' messages on its channels: {w}");
    assert!(w["client_frames"].as_u64().unwrap() >= frames, "{w}");
    assert!(w["bytes"].as_u64().unwrap() > frames * 13, "each frame is more than its header: {w}");
    assert!(stack["note"].as_str().unwrap().contains("watched: `--foxglove`"), "{}", stack["note"]);
    // Unwatched, a stack case has no viewer.
    let floors = v["cases"].as_array().unwrap().iter().filter(|c| c["kind"] != "stack");
    assert!(floors.clone().all(|c| c.get("viewer").is_none()), "only the stack is watched");
}
