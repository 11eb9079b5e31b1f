//! `supervisor simulate` as a user runs it: files written, exit codes, error messages.

use crate::common;
use common::{refused_like, root, supervisor, tmp};

#[test]
fn simulate_writes_trace_summary_and_figures() {
    let _g = common::shared();
    let out = tmp("sim");
    let o = supervisor()
        .args(["simulate", "--scenario"])
        .arg(root().join("scenarios/thesis/fig3_26.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert!(lines.next().unwrap().starts_with("t,qr1,qr2,q1,q2,e1,e2,u1,u2,law"));
    assert_eq!(lines.count(), 800);
    let row3: Vec<&str> = trace.lines().nth(4).unwrap().split(',').collect();
    assert_eq!(row3[0], "0.03");
    assert_eq!(row3[9], "ch3");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    for key in [
        "ticks",
        "law_switches",
        "max_abs_error_after_2s",
        "max_abs_torque",
        "deadline_misses",
        "final_estimates",
        "safety_stop",
    ] {
        assert!(summary.get(key).is_some(), "summary.json lacks {key}");
    }
    assert_eq!(summary["ticks"], 800);
    assert!(summary["safety_stop"].is_null());
    for f in [
        "tracking_joint1",
        "tracking_joint2",
        "error_joint1",
        "error_joint2",
        "torque_joint1",
        "torque_joint2",
        "tracking",
        "error",
        "torque",
    ] {
        let png = std::fs::read(out.join("figures").join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG", "{f}");
        assert!(png.len() > 10_000, "{f} is suspiciously small");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn set_overrides_a_key() {
    let _g = common::shared();
    let out = tmp("set");
    let o = supervisor()
        .args(["simulate", "--no-figures", "--set", "plant.q0=[0.4, 1.8]", "--set", "ticks=10", "--scenario"])
        .arg(root().join("scenarios/thesis/fig3_11.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 11);
    assert!(trace.lines().nth(1).unwrap().starts_with("0,0.2,2,0.4,1.8,"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_input_exits_2_naming_file_key_and_reason() {
    let _g = common::shared();
    let dir = tmp("cli_simulate-bad");
    std::fs::create_dir_all(&dir).unwrap();
    // The message, exactly: `error: FILE:LINE:COL: key `KEY`: REASON` (`…` ends one whose rest
    // is serde's list of the section's fields).
    let file = dir.join("bad.toml");
    for (text, message) in [
        ("[ch3]\ndelta = -0.5\n", "2:9: key `ch3.delta`: the boundary layer δ must be ≥ 0 (0 = none), got -0.5"),
        ("[sliding]\np1 = 4\n", "2:6: key `sliding.p1`: must be a positive odd integer (eq. 2.41), got 4"),
        ("law = \"ch7\"\n", "1:7: key `law`: unknown variant `ch7`, expected `ch3` or `ch4`"),
        ("[plant]\nmodell = \"x\"\n", "2:1: key `plant.modell`: unknown field `modell`, …"),
        ("dt = [1\n", "1:8: unclosed array, expected `]`"),
    ] {
        std::fs::write(&file, text).unwrap();
        let o =
            supervisor().arg("simulate").arg("--scenario").arg(&file).arg("--out").arg(dir.join("o")).output().unwrap();
        refused_like(&o, &format!("error: {}:{message}", file.display()));
    }
    let o = supervisor().args(["simulate", "--scenario", "/nonexistent.toml", "--out", "/tmp/x"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(
        String::from_utf8_lossy(&o.stderr).trim_end(),
        "error: /nonexistent.toml: cannot read: No such file or directory (os error 2)"
    );
    let o = supervisor().args(["simulate"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn help_works() {
    let _g = common::shared();
    for args in [vec!["--help"], vec!["simulate", "--help"]] {
        let o = supervisor().args(&args).output().unwrap();
        assert!(o.status.success(), "{args:?}");
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
}
