//! Every message a refused scenario gives, byte for byte: the file, the line and column where
//! the file gives the key, the key and the reason (the CLI prints them, and its tests look for
//! them).

use std::path::{Path, PathBuf};

use tsm_model::scenario::{Reason, Scenario, ScenarioError, MAX_LAW_SWITCHES};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The message of `e` with the workspace's directory written `<root>`.
fn message(e: &ScenarioError) -> String {
    e.to_string().replace(&root().display().to_string(), "<root>")
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// (text of `s.toml`, `--set` overrides, message).
const TWO_LINK: &[(&str, &[&str], &str)] = &[
    ("dt = 0", &[], "s.toml:1:6: key `dt`: the tick length dt must be > 0, got 0"),
    ("dt = -1", &[], "s.toml:1:6: key `dt`: the tick length dt must be > 0, got -1"),
    ("dt = nan", &[], "s.toml:1:6: key `dt`: must be a finite number"),
    ("duration = 0", &[], "s.toml:1:12: key `duration`: the duration must be > 0, got 0"),
    ("ticks = 10\nduration = 1.0", &[], "s.toml:2:12: key `duration`: give `ticks` or `duration`, not both"),
    ("ticks = 0", &[], "s.toml:1:9: key `ticks`: must be at least 1"),
    ("ticks = 200000000", &[], "s.toml:1:9: key `ticks`: more than 10^8 ticks"),
    ("duration = 1e7", &[], "s.toml:1:12: key `duration`: more than 10^8 ticks"),
    ("[plant]\nmasses = [0.5, -1]", &[], "s.toml:2:16: key `plant.masses[1]`: a mass must be > 0, got -1"),
    ("[plant]\nmasses = [-1, -1]", &[], "s.toml:2:10: key `plant.masses`: a mass must be > 0, got -1"),
    ("[plant]\nlengths = [1, 0]", &[], "s.toml:2:15: key `plant.lengths[1]`: a length must be > 0, got 0"),
    ("[plant]\ninertias = [-0.1, 0]", &[], "s.toml:2:12: key `plant.inertias`: inertias must be ≥ 0"),
    ("[plant]\ninertias = [nan, 0]", &[], "s.toml:2:13: key `plant.inertias[0]`: must be a finite number"),
    ("[plant]\ngravity = [0, 0, -9.81]", &[], "s.toml:2:11: key `plant.gravity`: a two-link arm takes the magnitude G, not a vector"),
    ("[plant]\nurdf = \"x.urdf\"", &[], "s.toml:2:8: key `plant.urdf`: applies to `model = \"urdf\"` only, not thesis-appendix"),
    ("[plant]\narmature = 1.0", &[], "s.toml:2:12: key `plant.armature`: applies to `model = \"urdf\"` only, not thesis-appendix"),
    ("[plant]\nlock = { a = 0.0 }", &[], "s.toml:2:8: key `plant.lock`: applies to `model = \"urdf\"` only, not thesis-appendix"),
    ("[ch4]\nnominal_mass_scale = 0.8", &[], "s.toml:2:22: key `ch4.nominal_mass_scale`: applies to `model = \"urdf\"` only, not thesis-appendix"),
    ("[ch4]\nnominal_urdf = \"x.urdf\"", &[], "s.toml:2:16: key `ch4.nominal_urdf`: applies to `model = \"urdf\"` only, not thesis-appendix"),
    ("[plant]\ngravity = inf", &[], "s.toml:2:11: key `plant.gravity`: must be a finite number"),
    ("[plant]\nq0 = [1, 2, 3]", &[], "s.toml:2:6: key `plant.q0`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("[plant]\nqd0 = [nan, 0]", &[], "s.toml:2:8: key `plant.qd0[0]`: must be a finite number"),
    ("[plant]\nsubsteps = 0", &[], "s.toml:2:12: key `plant.substeps`: must be at least 1"),
    ("[plant]\nsubsteps = 4", &[], "s.toml:2:12: key `plant.substeps`: the thesis-appendix model does one Euler step per tick; substeps apply to planar-2link and urdf"),
    ("[reference]\nar1 = [1, 2, 3]", &[], "s.toml:2:7: key `reference.ar1`: expected a diagonal of 2 values (one per joint), got 3 for the two-link arm"),
    ("[reference]\nar2 = [[1, 2], [3]]", &[], "s.toml:2:7: key `reference.ar2`: expected 2 rows of 2 values, got 2 rows for the two-link arm"),
    ("[reference]\nbr1 = nan", &[], "s.toml:2:7: key `reference.br1`: must be a finite number"),
    ("[reference]\nr = [1, 1]\ntarget = [1, 1]", &[], "s.toml:3:10: key `reference.target`: give `r` or `target`, not both"),
    ("[reference]\nr = [1, 1]", &[], "s.toml:2:5: key `reference.r`: the thesis closed form holds only for Ar1 = -4I, Ar2 = -5I, Br1 = I, r = (5, 5), qr0 = (0.2, 2.0), qdr0 = 0; set reference.kind = \"linear\" to change it"),
    ("[reference]\nqr0 = [1]", &[], "s.toml:2:7: key `reference.qr0`: expected 2 values (one per joint), got 1 for the two-link arm"),
    ("[reference]\nqdr0 = [0, 0, 0]", &[], "s.toml:2:8: key `reference.qdr0`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("[reference]\nar1 = -3", &[], "s.toml:2:7: key `reference.ar1`: the thesis closed form holds only for Ar1 = -4I, Ar2 = -5I, Br1 = I, r = (5, 5), qr0 = (0.2, 2.0), qdr0 = 0; set reference.kind = \"linear\" to change it"),
    ("[reference]\ntarget = [1, 1]", &[], "s.toml:2:10: key `reference.target`: the thesis closed form holds only for Ar1 = -4I, Ar2 = -5I, Br1 = I, r = (5, 5), qr0 = (0.2, 2.0), qdr0 = 0; set reference.kind = \"linear\" to change it"),
    ("[reference]\nkind = \"linear\"\nbr1 = 0\ntarget = [1, 1]", &[], "s.toml:3:7: key `reference.br1`: Br1 must be invertible to reach `target`"),
    ("[sliding]\np1 = 2", &[], "s.toml:2:6: key `sliding.p1`: must be a positive odd integer (eq. 2.41), got 2"),
    ("[sliding]\np1 = 5\np2 = 3", &[], "s.toml:2:6: key `sliding.p1`: p1 must be less than p2 (eq. 2.41), got p1 = 5, p2 = 3"),
    ("[sliding]\np2 = 4", &[], "s.toml:2:6: key `sliding.p2`: must be a positive odd integer (eq. 2.41), got 4"),
    ("[sliding]\nc1 = [1, 2, 3]", &[], "s.toml:2:6: key `sliding.c1`: expected a diagonal of 2 values (one per joint), got 3 for the two-link arm"),
    ("[sliding]\nc2 = nan", &[], "s.toml:2:6: key `sliding.c2`: must be a finite number"),
    ("[ch3]\nk_hat0 = nan", &[], "s.toml:2:10: key `ch3.k_hat0`: must be a finite number"),
    ("[ch3]\neta = 0", &[], "s.toml:2:7: key `ch3.eta`: an adaptive constant η must be > 0, got 0"),
    ("[ch3]\neta = [1, 1, 1, -1, 1, 1, 1]", &[], "s.toml:2:17: key `ch3.eta[3]`: an adaptive constant η must be > 0, got -1"),
    ("[ch3]\ndelta = -0.1", &[], "s.toml:2:9: key `ch3.delta`: the boundary layer δ must be ≥ 0 (0 = none), got -0.1"),
    ("[ch3]\ndelta = nan", &[], "s.toml:2:9: key `ch3.delta`: must be a finite number"),
    ("[ch4]\nb_hat0 = [1, nan, 1]", &[], "s.toml:2:14: key `ch4.b_hat0[1]`: must be a finite number"),
    ("[ch4]\nkappa = -2", &[], "s.toml:2:9: key `ch4.kappa`: an adaptive constant κ must be > 0, got -2"),
    ("[ch4]\ndelta = -1", &[], "s.toml:2:9: key `ch4.delta`: the boundary layer δ must be ≥ 0 (0 = none), got -1"),
    ("[ch4]\nnominal_masses = [0, 1]", &[], "s.toml:2:19: key `ch4.nominal_masses[0]`: a nominal mass must be > 0, got 0"),
    ("[ch4]\nnominal_model = \"urdf\"", &[], "s.toml:2:17: key `ch4.nominal_model`: a URDF nominal model needs a URDF plant"),
    ("[ch4]\nk_gain = [[1, 2]]", &[], "s.toml:2:10: key `ch4.k_gain`: expected [k1, k2] or 2 rows of 4 values ([K1 K2]) for the two-link arm"),
    ("[ch4]\nk_gain = [nan, 1]", &[], "s.toml:2:11: key `ch4.k_gain[0]`: must be a finite number"),
    ("[limits]\ntorque_max = [1, 2, 3]", &[], "s.toml:2:14: key `limits.torque_max`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("[limits]\ntorque_max = [1, -2]", &[], "s.toml:2:18: key `limits.torque_max[1]`: a torque limit must be > 0, got -2"),
    ("[limits]\nqd_max = 0", &[], "s.toml:2:10: key `limits.qd_max`: a velocity limit must be > 0, got 0"),
    ("[limits]\nq_min = [0, 0]\nq_max = [0, 1]", &[], "s.toml:3:9: key `limits.q_max`: each q_max must be greater than its q_min"),
    ("[limits]\nq_min = [0.5, 0.0]", &[], "s.toml: key `plant.q0`: the initial state is outside the joint-angle limits"),
    ("[limits]\nq_max = [1, 2, 3]", &[], "s.toml:2:9: key `limits.q_max`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("[realtime]\ndamping = [1, 2, 3]", &[], "s.toml:2:11: key `realtime.damping`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("[safety]\nheartbeat_timeout_ms = 0", &[], "s.toml:2:24: key `safety.heartbeat_timeout_ms`: the heartbeat timeout must be > 0, got 0"),
    ("[safety]\nsafe_stop_s = -1", &[], "s.toml:2:15: key `safety.safe_stop_s`: the safe-stop time must be > 0, got -1"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = 1\ntick = 3", &[], "s.toml:3:5: key `fault[0].t`: give `t` or `tick`, not both"),
    ("[[fault]]\nkind = \"drop-torque\"", &[], "s.toml:1:1: key `fault[0]`: a fault needs `t` (s) or `tick`"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = -1", &[], "s.toml:3:5: key `fault[0].t`: must be a finite time ≥ 0"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = 1\nticks = 0", &[], "s.toml:4:9: key `fault[0].ticks`: must be at least 1"),
    ("[[fault]]\nkind = \"delay-controller\"\nt = 1", &[], "s.toml: key `fault[0].delay_us`: delay-controller needs `delay_us`"),
    ("[[fault]]\nkind = \"delay-controller\"\nt = 1\ndelay_us = 0", &[], "s.toml:4:12: key `fault[0].delay_us`: must be > 0"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = 1\ndelay_us = 5", &[], "s.toml:4:12: key `fault[0].delay_us`: only delay-controller takes `delay_us`"),
    ("[[fault]]\nkind = \"stall-plant\"\nt = 1", &[], "s.toml: key `fault[0].ms`: stall-plant needs `ms`"),
    ("[[fault]]\nkind = \"stall-plant\"\nt = 1\nms = 70000", &[], "s.toml:4:6: key `fault[0].ms`: must be > 0 and at most 60000 (ms)"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = 1\nms = 5", &[], "s.toml:4:6: key `fault[0].ms`: only stall-plant takes `ms`"),
    ("[[fault]]\nkind = \"drop-torque\"\nt = 1\n[[fault]]\nkind = \"drop-torque\"\n", &[], "s.toml:4:1: key `fault[1]`: a fault needs `t` (s) or `tick`"),
    ("[realtime]\ndeadline_us = 0", &[], "s.toml:2:15: key `realtime.deadline_us`: the deadline must be > 0, got 0"),
    ("[realtime]\ndeadline_us = 20000", &[], "s.toml:2:15: key `realtime.deadline_us`: the deadline (20000 µs) is longer than the tick (10000 µs)"),
    ("[realtime]\nspin_margin_us = -1", &[], "s.toml:2:18: key `realtime.spin_margin_us`: must be a finite number ≥ 0"),
    ("[realtime]\nfifo_priority = 100", &[], "s.toml:2:17: key `realtime.fifo_priority`: SCHED_FIFO priorities are 1 to 99, got 100"),
    ("[realtime]\nlockstep_timeout_ms = 0", &[], "s.toml:2:23: key `realtime.lockstep_timeout_ms`: the lockstep timeout must be > 0, got 0"),
    ("[link]\ndelay_us = -1", &[], "s.toml:2:12: key `link.delay_us`: must be a finite delay ≥ 0 µs, got -1"),
    ("[link]\ndelay_us = 7e7", &[], "s.toml:2:12: key `link.delay_us`: more than 60 s, got 70000000 µs"),
    ("[link]\njitter_us = -1", &[], "s.toml:2:13: key `link.jitter_us`: must be a finite scale ≥ 0 µs, got -1"),
    ("[link]\njitter_us = 7e7", &[], "s.toml:2:13: key `link.jitter_us`: more than 60 s, got 70000000 µs"),
    ("[link]\njitter_us = 5", &[], "s.toml: key `link.jitter`: `jitter_us` > 0 needs a distribution: `jitter = \"uniform\" | \"normal\" | \"exponential\"`"),
    ("[link]\nloss = 2", &[], "s.toml:2:8: key `link.loss`: must be a probability in [0, 1], got 2"),
    ("[[switch]]\nt = 1\ntick = 2\nlaw = \"ch4\"", &[], "s.toml:2:5: key `switch[0].t`: give `t` or `tick`, not both"),
    ("[[switch]]\nlaw = \"ch4\"", &[], "s.toml:1:1: key `switch[0]`: a switch needs `t` (s) or `tick`"),
    ("[[switch]]\nt = -1\nlaw = \"ch4\"", &[], "s.toml:2:5: key `switch[0].t`: must be a finite time ≥ 0"),
    ("ticks = 10\n[[switch]]\ntick = 10\nlaw = \"ch4\"", &[], "s.toml:2:1: key `switch[0]`: tick 10 is past the end of the run (10 ticks)"),
    ("[[switch]]\nt = 1\nlaw = \"ch4\"\n[[switch]]\nt = 100\nlaw = \"ch3\"", &[], "s.toml:4:1: key `switch[1]`: tick 10000 is past the end of the run (800 ticks)"),
    ("dt = [1\n", &[], "s.toml:1:8: unclosed array, expected `]`"),
    ("dt = \"fast\"", &[], "s.toml:1:6: key `dt`: invalid type: string \"fast\", expected f64"),
    ("law = \"ch7\"", &[], "s.toml:1:7: key `law`: unknown variant `ch7`, expected `ch3` or `ch4`"),
    ("[plant]\nmodell = \"x\"", &[], "s.toml:2:1: key `plant.modell`: unknown field `modell`, expected one of `model`, `masses`, `lengths`, `inertias`, `gravity`, `q0`, `qd0`, `substeps`, `urdf`, `armature`, `lock`, `friction`"),
    ("[ch3]\nk_hat0 = [1, 2]", &[], "s.toml:2:10: key `ch3.k_hat0`: invalid length 2, expected a number or an array of 7 numbers"),
    ("[ch3]\netaa = 3", &[], "s.toml:2:1: key `ch3.etaa`: unknown field `etaa`, expected one of `k_hat0`, `eta`, `delta`"),
    ("[plant]\ngravity = [1, 2]", &[], "s.toml:2:11: key `plant.gravity`: gravity is a number G or a vector [x, y, z], got 2 numbers"),
    ("[ch4]\nk_gain = [1, 2, 3]", &[], "s.toml:2:10: key `ch4.k_gain`: [k1, k2] takes 2 numbers, got 3"),
    ("[sliding]\nc1 = [1, [2]]", &[], "s.toml:2:6: key `sliding.c1`: mixes numbers and rows; give a number, a diagonal or rows"),
    ("[realtime]\noverrun = \"later\"", &[], "s.toml:2:11: key `realtime.overrun`: unknown variant `later`, expected `catch-up` or `skip`"),
    ("", &["nokey"], "--set nokey: expected KEY=VALUE"),
    ("", &["=1"], "--set =1: empty key"),
    ("", &["a..b=1"], "--set a..b=1: empty key"),
    ("dt = 0.01", &["dt.x=1"], "--set dt.x=1: `dt` is not a table"),
    ("", &["ch3.delta=-1"], "s.toml: key `ch3.delta`: the boundary layer δ must be ≥ 0 (0 = none), got -1"),
    ("", &["realtime.overrun=later"], "s.toml: key `realtime.overrun`: unknown variant `later`, expected `catch-up` or `skip`"),
    ("", &["plant.q0=[1, 2, 3]"], "s.toml: key `plant.q0`: expected 2 values (one per joint), got 3 for the two-link arm"),
    ("dt = [1", &["ch3.delta=1"], "s.toml:1:8: unclosed array, expected `]`"),
    ("[plant]\nmodel = \"urdf\"", &[], "s.toml: key `plant.urdf`: `model = \"urdf\"` needs `urdf = PATH` (relative to the scenario file)"),
];

/// The UR5 plant of `<root>/scenarios/robots/probe.toml` (a file that need not exist).
const UR5: &str =
    "[plant]\nmodel = \"urdf\"\nurdf = \"../../robots/ur5/ur5_robot.urdf\"\n[reference]\nkind = \"linear\"\n";

/// (text after [`UR5`], overrides, message).
const URDF: &[(&str, &[&str], &str)] = &[
    ("", &["plant.q0=[0.1, 0.2]"], "<root>/scenarios/robots/probe.toml: key `plant.q0`: expected 6 values (one per joint), got 2 for ur5_robot.urdf"),
    ("", &["plant.armature=[1, 1]"], "<root>/scenarios/robots/probe.toml: key `plant.armature`: expected 6 values (one per joint), got 2 for ur5_robot.urdf"),
    ("", &["plant.armature=-1"], "<root>/scenarios/robots/probe.toml: key `plant.armature`: armature (rotor inertia) must be ≥ 0"),
    ("", &["plant.q0=[0, 0, 4, 0, 0, 0]"], "<root>/scenarios/robots/probe.toml: key `plant.q0`: the initial state is outside the joint-angle limits"),
    ("", &["reference.kind=thesis"], "<root>/scenarios/robots/probe.toml: key `reference.kind`: the thesis closed form is for two joints; ur5_robot.urdf has 6: set reference.kind = \"linear\""),
    ("", &["ch4.nominal_mass_scale=-1"], "<root>/scenarios/robots/probe.toml: key `ch4.nominal_mass_scale`: the nominal mass scale must be > 0, got -1"),
    ("", &["ch4.nominal_mass_scale=1", "ch4.nominal_urdf=\"../../robots/ur5/ur5_robot.urdf\""], "<root>/scenarios/robots/probe.toml: key `ch4.nominal_urdf`: give `nominal_mass_scale` or `nominal_urdf`, not both"),
    ("", &["ch4.nominal_model=planar-2link"], "<root>/scenarios/robots/probe.toml: key `ch4.nominal_model`: a URDF plant's nominal model is a URDF (scaled, or `nominal_urdf`)"),
    ("", &["ch4.nominal_urdf=\"../../robots/panda/panda.urdf\""], "<root>/scenarios/robots/probe.toml: key `ch4.nominal_urdf`: <root>/robots/panda/panda.urdf: not a serial chain: link `panda_hand` has moving joints in more than one branch (panda_finger_joint1, panda_finger_joint2); lock all but one branch's joints at a value"),
    ("", &["ch4.nominal_urdf=\"nonexistent.urdf\""], "<root>/scenarios/robots/probe.toml: key `ch4.nominal_urdf`: <root>/scenarios/robots/nonexistent.urdf: cannot read the URDF: No such file or directory (os error 2)"),
    ("", &["plant.lock={ nojoint = 0.0 }"], "<root>/scenarios/robots/probe.toml: key `plant.urdf`: <root>/robots/ur5/ur5_robot.urdf: cannot lock joint `nojoint`: no such joint (joints: shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, wrist_3_joint, ee_fixed_joint, base_link-base_fixed_joint, wrist_3_link-tool0_fixed_joint, world_joint)"),
    ("", &["plant.urdf=\"../../robots/panda/panda.urdf\""], "<root>/scenarios/robots/probe.toml: key `plant.urdf`: <root>/robots/panda/panda.urdf: not a serial chain: link `panda_hand` has moving joints in more than one branch (panda_finger_joint1, panda_finger_joint2); lock all but one branch's joints at a value"),
    ("", &["plant.urdf=\"nonexistent.urdf\""], "<root>/scenarios/robots/probe.toml: key `plant.urdf`: <root>/scenarios/robots/nonexistent.urdf: cannot read the URDF: No such file or directory (os error 2)"),
    ("", &["sliding.c1=[1, 1]"], "<root>/scenarios/robots/probe.toml: key `sliding.c1`: expected a diagonal of 6 values (one per joint), got 2 for ur5_robot.urdf"),
    ("", &["ch4.k_gain=[[1, 2]]"], "<root>/scenarios/robots/probe.toml: key `ch4.k_gain`: expected [k1, k2] or 6 rows of 12 values ([K1 K2]) for ur5_robot.urdf"),
    ("[ch4]\nnominal_mass_scale = -1\n", &[], "<root>/scenarios/robots/probe.toml:7:22: key `ch4.nominal_mass_scale`: the nominal mass scale must be > 0, got -1"),
    ("", &["plant.urdf=\"../../robots/panda/panda.urdf\"", "plant.lock={ panda_finger_joint1 = 0.0 }"], "<root>/scenarios/robots/probe.toml: key `plant`: panda.urdf has 8 moving joints; tsm-rt runs arms of 1 to 7 joints"),
];

#[test]
fn two_link_messages_name_file_position_key_and_reason() {
    for (text, sets, expected) in TWO_LINK {
        let e = Scenario::parse(text, Path::new("s.toml"), &strings(sets)).expect_err(text);
        assert_eq!(e.to_string(), *expected, "{text:?} {sets:?}");
    }
}

#[test]
fn urdf_messages_name_the_arm() {
    let file = root().join("scenarios/robots/probe.toml");
    for (extra, sets, expected) in URDF {
        let text = format!("{UR5}{extra}");
        let e = Scenario::parse(&text, &file, &strings(sets)).expect_err(&text);
        assert_eq!(message(&e), *expected, "{extra:?} {sets:?}");
    }
    for (text, expected) in [
        (
            "[plant]\nmodel = \"urdf\"\nurdf = \"../../robots/panda/panda.urdf\"\nlock = { panda_finger_joint1 = 0.0 }\n[reference]\nkind = \"linear\"\n",
            "<root>/scenarios/robots/probe.toml:1:1: key `plant`: panda.urdf has 8 moving joints; tsm-rt runs arms of 1 to 7 joints",
        ),
        (
            "[plant]\nmodel = \"urdf\"\nurdf = \"../../robots/ur5/ur5_robot.urdf\"\narmature = -1\nq0 = [0, 0, 4, 0, 0, 0]\n[reference]\nkind = \"linear\"\n",
            "<root>/scenarios/robots/probe.toml:4:12: key `plant.armature`: armature (rotor inertia) must be ≥ 0",
        ),
        (
            "[plant]\nmodel = \"urdf\"\nurdf = \"../../robots/ur5/ur5_robot.urdf\"\nq0 = [0, 0, 4, 0, 0, 0]\n[reference]\nkind = \"linear\"\n",
            "<root>/scenarios/robots/probe.toml:4:6: key `plant.q0`: the initial state is outside the joint-angle limits",
        ),
    ] {
        let e = Scenario::parse(text, &file, &[]).expect_err(text);
        assert_eq!(message(&e), expected, "{text:?}");
    }
}

#[test]
fn files_that_cannot_be_read_are_named() {
    let e = Scenario::load(Path::new("/nonexistent-dir/s.toml"), &[]).unwrap_err();
    assert!(matches!(e, ScenarioError::Io { .. }), "{e:?}");
    assert_eq!(e.to_string(), "/nonexistent-dir/s.toml: cannot read: No such file or directory (os error 2)");
    let text = "[plant]\nmodel = \"urdf\"\nurdf = \"nonexistent.urdf\"\n";
    let e = Scenario::parse(text, Path::new("/nonexistent-dir/s.toml"), &[]).unwrap_err();
    assert!(matches!(&e, ScenarioError::Refused { error, .. } if matches!(error.reason, Reason::Urdf(_))), "{e:?}");
    assert_eq!(e.to_string(), "/nonexistent-dir/s.toml:3:8: key `plant.urdf`: /nonexistent-dir/nonexistent.urdf: cannot read the URDF: No such file or directory (os error 2)");
}

/// `n` law switches, one per tick from tick 1, alternating ch4 and ch3.
fn switches(n: usize) -> String {
    (0..n).map(|i| format!("[[switch]]\ntick = {}\nlaw = \"{}\"\n", i + 1, ["ch4", "ch3"][i % 2])).collect()
}

#[test]
fn more_law_switches_than_the_controller_holds_are_refused() {
    assert_eq!(MAX_LAW_SWITCHES, 64);
    let s = Scenario::parse(&format!("ticks = 100\n{}", switches(64)), Path::new("s.toml"), &[]).unwrap();
    assert_eq!(s.switches.len(), 64);
    let e = Scenario::parse(&format!("ticks = 100\n{}", switches(65)), Path::new("s.toml"), &[]).unwrap_err();
    assert_eq!(e.to_string(), "s.toml:2:1: key `switch`: 65 law switches scheduled; the controller holds at most 64");
    let ScenarioError::Refused { error, .. } = &e else { panic!("{e:?}") };
    assert!(matches!(error.reason, Reason::TooManySwitches { count: 65, max: 64 }), "{e:?}");
    assert_eq!(e.key(), "switch");
    // Given by an override, the key has no position in the file.
    let sets = vec![format!("switch={}", toml_switches(65))];
    let e = Scenario::parse("ticks = 100\n", Path::new("s.toml"), &sets).unwrap_err();
    assert_eq!(e.to_string(), "s.toml: key `switch`: 65 law switches scheduled; the controller holds at most 64");
}

/// `n` law switches as an inline TOML array, for `--set switch=…`.
fn toml_switches(n: usize) -> String {
    let entries: Vec<String> = (0..n).map(|i| format!("{{ tick = {}, law = \"ch4\" }}", i + 1)).collect();
    format!("[{}]", entries.join(", "))
}
