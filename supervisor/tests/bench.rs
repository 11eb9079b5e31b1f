//! `supervisor bench --quick` as a user runs it: bench.json's shape (all four kinds, finite
//! figures, ordered percentiles), the plots, and exit code 2 for bad arguments. The issue's
//! performance targets are reported by the bench, never asserted here.

mod common;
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

#[test]
fn quick_bench_writes_all_four_kinds_with_ordered_percentiles() {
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
    for kind in ["stack", "timer", "transport", "hardware"] {
        let of_kind: Vec<&Value> = cases.iter().filter(|c| c["kind"] == kind).collect();
        // --quick: rates 1000 and 5000, waits spin and hybrid.
        let expected = if matches!(kind, "stack" | "timer") { 4 } else { 2 };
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
                "stack" | "timer" => {
                    assert!(c["rate_hz"].as_u64().is_some_and(|r| r == 1000 || r == 5000), "{label}");
                    assert!(c["misses"].as_u64().is_some_and(|m| m <= c["ticks"].as_u64().unwrap()), "{label}");
                    check_percentiles(c, "lateness_ns", &label);
                }
                _ => {
                    assert!(c["rate_hz"].is_null(), "{label}");
                    assert!(c["misses"].is_null(), "{label}");
                    check_percentiles(c, "roundtrip_ns", &label);
                }
            }
            if kind == "stack" {
                check_percentiles(c, "roundtrip_ns", &label);
                check_percentiles(c, "compute_ns", &label);
                let r = &c["ratios"];
                for key in ["roundtrip_vs_transport", "roundtrip_vs_hardware", "lateness_vs_timer"] {
                    assert!(r[key].is_object(), "{label}: ratios.{key}: {r}");
                    for p in ["p50", "p99", "p999"] {
                        assert!(r[key][p].is_null() || r[key][p].as_f64().is_some_and(|v| v >= 0.0), "{label}: {r}");
                    }
                }
            }
        }
    }
    assert_eq!(code, Some(0), "every case ran, so the exit code is 0\n{stderr}");

    assert!(stdout.contains("p99.99") && stdout.contains("transport") && stdout.contains("hardware"), "{stdout}");
    for f in ["roundtrip_spin.png", "lateness_hybrid.png", "misses.png"] {
        let bytes = std::fs::read(out.join("figures").join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(bytes.starts_with(b"\x89PNG"), "{f}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_arguments_exit_2() {
    let out = tmp("bad");
    for args in [
        &["--rates", "0"][..],
        &["--wait", "nap"],
        &["--duration", "-1"],
        &["--ticks", "10", "--duration", "1"],
        &["--scenario", "/nonexistent/scenario.toml"],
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
    use shared_types::ipc::{StateSample, TorqueSample};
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
