//! `supervisor model`: printing a chain, `--eval` against the golden records, bad URDFs.

use crate::common;
use std::path::{Path, PathBuf};
use std::process::Command;

fn supervisor() -> Command {
    Command::new(env!("CARGO_BIN_EXE_supervisor"))
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tsm-model-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn read(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    match v {
        serde_json::Value::Array(a) => a.iter().flat_map(floats).collect(),
        x => vec![x.as_f64().unwrap()],
    }
}

#[test]
fn model_prints_the_chain() {
    let _g = common::shared();
    let o = supervisor().arg("model").arg(root().join("robots/ur5/ur5_robot.urdf")).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    for want in ["dof 6", "shoulder_pan_joint", "wrist_3_joint", "revolute", "total mass", "base_link"] {
        assert!(text.contains(want), "no `{want}` in\n{text}");
    }
    let o = supervisor()
        .arg("model")
        .arg(root().join("robots/panda/panda.urdf"))
        .args(["--lock", "panda_finger_joint1=0", "--lock", "panda_finger_joint2=0.0", "--gravity", "0,0,-9.81"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("dof 7"));
}

/// `--eval` on the inputs of ur5.json and twolink.json reproduces their references.
#[test]
fn model_eval_round_trip_matches_the_references() {
    let _g = common::shared();
    let dir = tmp("eval");
    for (name, urdf, extra) in [
        ("ur5", "robots/ur5/ur5_robot.urdf", vec![]),
        ("twolink", "robots/twolink/twolink.urdf", vec!["--armature", "5,5"]),
    ] {
        let golden = read(&root().join("tests/data/robots").join(format!("{name}.json")));
        // Inputs only.
        let records: Vec<serde_json::Value> = golden["records"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| serde_json::json!({"q": r["q"], "v": r["v"], "a": r["a"], "tau": r["tau"]}))
            .collect();
        let input = dir.join(format!("{name}-in.json"));
        let out = dir.join(format!("{name}-out.json"));
        std::fs::write(&input, serde_json::json!({ "records": records }).to_string()).unwrap();
        let o = supervisor()
            .arg("model")
            .arg(root().join(urdf))
            .args(&extra)
            .arg("--eval")
            .arg(&input)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert!(o.status.success(), "{name}: {}", String::from_utf8_lossy(&o.stderr));
        let result = read(&out);
        let got = result["records"].as_array().unwrap();
        assert_eq!(got.len(), 64);
        for (k, (g, r)) in got.iter().zip(golden["records"].as_array().unwrap()).enumerate() {
            for key in ["q", "v", "a", "tau"] {
                assert_eq!(g[key], r[key], "{name} record {k} {key}");
            }
            for (key, tol) in [
                ("M", 1e-12),
                ("h", 1e-12),
                ("g", 1e-12),
                ("rnea", 1e-12),
                ("kinetic", 1e-12),
                ("potential", 1e-12),
                ("aba", 1e-10),
            ] {
                let (a, b) = (floats(&g[key]), floats(&r[key]));
                assert_eq!(a.len(), b.len(), "{name} record {k} {key}");
                for (x, y) in a.iter().zip(&b) {
                    assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{name} record {k} {key}: {x} vs {y}");
                }
            }
        }
        assert_eq!(result["joint_names"], golden["joint_names"]);
    }
}

#[test]
fn bad_urdfs_and_options_exit_2_with_a_message() {
    let _g = common::shared();
    let dir = tmp("cli_model-bad");
    let branching = dir.join("branching.urdf");
    std::fs::write(
        &branching,
        r#"<robot name="b"><link name="base"/>
        <link name="a"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
        <link name="c"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
        <joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
        <joint name="jc" type="revolute"><parent link="base"/><child link="c"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
        </robot>"#,
    )
    .unwrap();
    let ur5 = root().join("robots/ur5/ur5_robot.urdf");
    let (b, u) = (branching.display(), ur5.display());
    let ur5_joints = "shoulder_pan_joint, shoulder_lift_joint, elbow_joint, wrist_1_joint, wrist_2_joint, \
                      wrist_3_joint, ee_fixed_joint, base_link-base_fixed_joint, wrist_3_link-tool0_fixed_joint, world_joint";
    for (args, message) in [
        (
            vec![branching.to_str().unwrap()],
            format!(
                "error: {b}: not a serial chain: link `base` has moving joints in more than one branch (ja, jc); \
                 lock all but one branch's joints at a value"
            ),
        ),
        (
            vec![ur5.to_str().unwrap(), "--lock", "nope=0"],
            format!("error: {u}: cannot lock joint `nope`: no such joint (joints: {ur5_joints})"),
        ),
        (
            vec![ur5.to_str().unwrap(), "--armature", "1,2"],
            format!("error: {u}: armature has 2 values, the chain has 6 moving joints"),
        ),
        (vec![ur5.to_str().unwrap(), "--gravity", "0,-9.81"], "error: --gravity takes 3 values, got 2".into()),
        (
            vec!["/nonexistent/robot.urdf"],
            "error: /nonexistent/robot.urdf: cannot read the URDF: No such file or directory (os error 2)".into(),
        ),
    ] {
        let o = supervisor().arg("model").args(&args).output().unwrap();
        common::refused_with(&o, &message);
    }
}
