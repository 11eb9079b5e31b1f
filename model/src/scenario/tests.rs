//! The scenario module's own tests: defaults, key and position in errors, overrides.

use std::path::Path;

use super::*;
use tsm_core::law_id::LawId;

fn parse(text: &str) -> Result<Scenario, ScenarioError> {
    Scenario::parse(text, Path::new("s.toml"), &[])
}

#[test]
fn an_empty_file_is_the_thesis_case() {
    let s = parse("").unwrap();
    assert_eq!(s.tick_count(), 800);
    assert_eq!(s.dt, 0.01);
    assert_eq!(s.law, LawId::Ch3);
    assert_eq!(s.law_variant(), LawVariant::APPENDIX);
}

#[test]
fn scalars_and_arrays_both_fill_per_element_values() {
    let s = parse("[ch3]\neta = 30\nk_hat0 = [1, 2, 3, 4, 5, 6, 7]\n").unwrap();
    assert_eq!(s.ch3.eta.0, [30.0; 7]);
    assert_eq!(s.ch3.k_hat0.0[6], 7.0);
    let e = parse("[ch3]\nk_hat0 = [1, 2]\n").unwrap_err();
    assert_eq!(e.key(), "ch3.k_hat0");
}

#[test]
fn errors_name_the_key_and_position() {
    let e = parse("dt = 0.01\n[ch3]\netaa = 3\n").unwrap_err();
    assert_eq!(e.key(), "ch3.etaa");
    let msg = e.to_string();
    assert_eq!(msg, "s.toml:3:1: key `ch3.etaa`: unknown field `etaa`, expected one of `k_hat0`, `eta`, `delta`");

    let e = parse("dt = \"fast\"\n").unwrap_err();
    assert_eq!(e.key(), "dt");
    assert!(e.to_string().starts_with("s.toml:1:6"), "{e}");

    let e = parse("[ch3]\ndelta = -0.1\n").unwrap_err();
    assert_eq!(e.key(), "ch3.delta");
    assert!(e.to_string().starts_with("s.toml:2:9"), "{e}");
}

#[test]
fn bad_values_are_refused() {
    for (text, key) in [
        ("dt = 0", "dt"),
        ("dt = -1", "dt"),
        ("[sliding]\np1 = 2", "sliding.p1"),
        ("[sliding]\np1 = 5\np2 = 3", "sliding.p1"),
        ("[sliding]\np2 = 4", "sliding.p2"),
        ("[ch3]\neta = 0", "ch3.eta"),
        ("[ch3]\neta = [1, 1, 1, -1, 1, 1, 1]", "ch3.eta[3]"),
        ("[ch4]\nkappa = -2", "ch4.kappa"),
        ("[ch4]\ndelta = -1", "ch4.delta"),
        ("law = \"ch5\"", "law"),
        ("[plant]\nmodel = \"scara\"", "plant.model"),
        ("[reference]\nr = [1, 1]", "reference.r"),
        ("ticks = 10\nduration = 1.0", "duration"),
        ("ticks = 10\n[[switch]]\ntick = 10\nlaw = \"ch4\"", "switch[0]"),
        ("[plant]\nsubsteps = 4", "plant.substeps"),
        ("[realtime]\noverrun = \"later\"", "realtime.overrun"),
        ("[realtime]\nsupervisor_priority = \"high\"", "realtime.supervisor_priority"),
        ("[[fault]]\nkind = \"stall-plant\"\nt = 1.0", "fault[0].ms"),
        ("[[fault]]\nkind = \"stall-plant\"\nt = 1.0\nms = -5", "fault[0].ms"),
        ("[[fault]]\nkind = \"drop-torque\"\nt = 1.0\nms = 5", "fault[0].ms"),
    ] {
        let e = parse(text).expect_err(text);
        assert_eq!(e.key(), key, "{text}: {e}");
    }
}

#[test]
fn the_overrun_policy_and_supervisor_priority_are_keys() {
    let s = parse("").unwrap();
    assert_eq!(s.realtime.overrun, OverrunPolicy::Skip);
    assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Auto);
    // `auto`: idle unless a child spins.
    use tsm_core::WaitKind::{Hybrid, Sleep, Spin};
    use RunMode::{Lockstep, Realtime};
    let auto = SupervisorPriority::Auto;
    assert_eq!(auto.effective(Realtime, Hybrid, Hybrid), SupervisorPriority::Idle);
    assert_eq!(auto.effective(Realtime, Sleep, Hybrid), SupervisorPriority::Idle);
    assert_eq!(auto.effective(Realtime, Spin, Hybrid), SupervisorPriority::Normal);
    assert_eq!(auto.effective(Realtime, Hybrid, Spin), SupervisorPriority::Normal);
    assert_eq!(auto.effective(Lockstep, Hybrid, Hybrid), SupervisorPriority::Normal);
    assert_eq!(auto.effective(Lockstep, Sleep, Sleep), SupervisorPriority::Normal);
    for p in [SupervisorPriority::Idle, SupervisorPriority::Nice19, SupervisorPriority::Normal] {
        assert_eq!(p.effective(Realtime, Spin, Spin), p);
        assert_eq!(p.effective(Lockstep, Hybrid, Sleep), p);
    }
    let s = parse("[realtime]\nsupervisor_priority = \"auto\"\n").unwrap();
    assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Auto);
    let s = parse("[realtime]\noverrun = \"catch-up\"\nsupervisor_priority = \"nice19\"\n").unwrap();
    assert_eq!(s.realtime.overrun, OverrunPolicy::CatchUp);
    assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Nice19);
    let s = Scenario::parse(
        "",
        Path::new("s.toml"),
        &["realtime.overrun=catch-up".into(), "realtime.supervisor_priority=normal".into()],
    )
    .unwrap();
    assert_eq!(s.realtime.overrun, OverrunPolicy::CatchUp);
    assert_eq!(s.realtime.supervisor_priority, SupervisorPriority::Normal);
    // A bad value names the file, line and column, and the values allowed.
    let e = parse("dt = 0.001\n[realtime]\noverrun = \"later\"\n").unwrap_err();
    assert!(matches!(e, ScenarioError::Invalid { .. }), "{e:?}");
    let msg = e.to_string();
    assert_eq!(msg, "s.toml:3:11: key `realtime.overrun`: unknown variant `later`, expected `catch-up` or `skip`");
    let e = Scenario::parse("", Path::new("s.toml"), &["realtime.overrun=later".into()]).unwrap_err();
    assert_eq!(e.key(), "realtime.overrun");
    let s = parse("[[fault]]\nkind = \"stall-plant\"\nt = 0.5\nms = 40\n").unwrap();
    assert_eq!((s.faults[0].kind, s.faults[0].ms), (FaultKind::StallPlant, Some(40.0)));
}

#[test]
fn overrides_change_any_key() {
    let s = Scenario::parse(
        "[plant]\nq0 = [0.2, 2.0]\n",
        Path::new("s.toml"),
        &["plant.q0=[0.4, 1.8]".into(), "law=ch4".into(), "ch3.delta=0.06".into()],
    )
    .unwrap();
    assert_eq!(s.joints::<2>().q0, nalgebra::Vector2::new(0.4, 1.8));
    assert_eq!(s.law, LawId::Ch4);
    assert_eq!(s.ch3.delta, 0.06);
    let e = Scenario::parse("", Path::new("s.toml"), &["ch3.delta=-1".into()]).unwrap_err();
    assert_eq!(e.key(), "ch3.delta");
    // An overridden key has no line in the file: the message names the key, no position.
    assert!(e.to_string().starts_with("s.toml: key `ch3.delta`: "), "{e}");
    assert!(Scenario::parse("", Path::new("s.toml"), &["nokey".into()]).is_err());
}

/// Each enum named by string: its `as_str` is the name serde writes and reads, the irregular
/// names (`planar-2link`, `nice19`, `true`) among them.
#[test]
fn named_enums_read_and_write_their_as_str() {
    fn check<T: Copy + PartialEq + std::fmt::Debug + serde::Serialize + serde::de::DeserializeOwned>(
        values: &[T],
        as_str: fn(T) -> &'static str,
        names: &[&str],
    ) {
        let got: Vec<&str> = values.iter().map(|&v| as_str(v)).collect();
        assert_eq!(got, names);
        for &v in values {
            let json = format!("\"{}\"", as_str(v));
            assert_eq!(serde_json::to_string(&v).unwrap(), json);
            assert_eq!(serde_json::from_str::<T>(&json).unwrap(), v);
        }
    }
    use DisturbanceKind as D;
    use FaultKind as F;
    check(
        &[PlantModelKind::ThesisAppendix, PlantModelKind::Planar2Link, PlantModelKind::Urdf],
        PlantModelKind::as_str,
        &["thesis-appendix", "planar-2link", "urdf"],
    );
    check(
        &[
            F::KillController,
            F::KillPlant,
            F::KillSupervisor,
            F::DelayController,
            F::DropTorque,
            F::NanTorque,
            F::FreezeController,
            F::StaleTorque,
            F::DuplicateTorque,
            F::StallPlant,
        ],
        F::as_str,
        &[
            "kill-controller",
            "kill-plant",
            "kill-supervisor",
            "delay-controller",
            "drop-torque",
            "nan-torque",
            "freeze-controller",
            "stale-torque",
            "duplicate-torque",
            "stall-plant",
        ],
    );
    check(
        &[D::Constant, D::Sine, D::Noise, D::Impulse, D::Ramp],
        D::as_str,
        &["constant", "sine", "noise", "impulse", "ramp"],
    );
    check(
        &[JitterKind::None, JitterKind::Uniform, JitterKind::Normal, JitterKind::Exponential],
        JitterKind::as_str,
        &["none", "uniform", "normal", "exponential"],
    );
    check(&[LinkPath::Torque, LinkPath::State, LinkPath::Both], LinkPath::as_str, &["torque", "state", "both"]);
    check(
        &[VelocityMeasurement::True, VelocityMeasurement::Filtered],
        VelocityMeasurement::as_str,
        &["true", "filtered"],
    );
    check(&[RunMode::Lockstep, RunMode::Realtime], RunMode::as_str, &["lockstep", "realtime"]);
    check(
        &[SupervisorPriority::Idle, SupervisorPriority::Nice19, SupervisorPriority::Normal, SupervisorPriority::Auto],
        SupervisorPriority::as_str,
        &["idle", "nice19", "normal", "auto"],
    );
}
