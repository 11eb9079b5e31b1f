//! docs/WIRE.md against the Rust types: the tables of the page are parsed and compared with
//! `supervisor wire --json --dof 2`, so a layout change that forgets the page fails.

use crate::common;
use common::*;

fn wire_json(dof: usize) -> serde_json::Value {
    let o = supervisor().args(["wire", "--json", "--dof", &dof.to_string()]).output().unwrap();
    check(&o, "supervisor wire --json");
    serde_json::from_slice(&o.stdout).unwrap()
}

fn cells(line: &str) -> Vec<String> {
    line.trim().trim_matches('|').split('|').map(|c| c.trim().trim_matches('`').to_string()).collect()
}

#[test]
fn wire_doc_matches_the_types() {
    let _g = common::shared();
    let doc = std::fs::read_to_string(root().join("docs/WIRE.md")).unwrap();
    let w = wire_json(2);
    assert!(doc.contains(&format!("Layout version {}, 2 joints.", w["layout_version"])), "layout version line");

    // Services: name, payload, direction and QoS, in order.
    let services: Vec<Vec<String>> = doc.lines().filter(|l| l.starts_with("| `tsm-rt/{NAME}/")).map(cells).collect();
    let want: Vec<Vec<String>> = w["services"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            [
                "name",
                "payload",
                "direction",
                "max_publishers",
                "max_subscribers",
                "max_nodes",
                "history_size",
                "subscriber_max_buffer_size",
                "subscriber_max_borrowed_samples",
                "safe_overflow",
            ]
            .iter()
            .map(|k| match &s[k] {
                serde_json::Value::String(t) => t.clone(),
                v => v.to_string(),
            })
            .collect()
        })
        .collect();
    assert_eq!(services, want, "docs/WIRE.md's service table differs from `supervisor wire --json`");

    // Types: heading (name, type name, size, align) and field rows (name, offset, size, type, unit).
    let mut types: Vec<(String, Vec<Vec<String>>)> = Vec::new();
    for line in doc.lines() {
        if let Some(h) = line.strip_prefix("#### `") {
            types.push((h.to_string(), Vec::new()));
        } else if let Some((_, rows)) = types.last_mut() {
            let c = cells(line);
            if line.starts_with("| `") && c.len() == 5 {
                rows.push(c);
            }
        }
    }
    let want: Vec<(String, Vec<Vec<String>>)> = w["types"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            let head = format!(
                "{}` — iceoryx2 type name `{}`, {} bytes, align {}",
                t["name"].as_str().unwrap(),
                t["type_name"].as_str().unwrap(),
                t["size"],
                t["align"]
            );
            let rows = t["fields"]
                .as_array()
                .unwrap()
                .iter()
                .map(|f| {
                    vec![
                        f["name"].as_str().unwrap().to_string(),
                        f["offset"].to_string(),
                        f["size"].to_string(),
                        f["type"].as_str().unwrap().to_string(),
                        f["unit"].as_str().unwrap().to_string(),
                    ]
                })
                .collect();
            (head, rows)
        })
        .collect();
    assert_eq!(types, want, "docs/WIRE.md's type tables differ from `supervisor wire --json`");
}

#[test]
fn wire_json_covers_every_dof() {
    let _g = common::shared();
    for dof in 1..=7 {
        let w = wire_json(dof);
        let torque = &w["types"][1];
        assert_eq!(torque["type_name"], format!("tsm-rt/TorqueSample/v5/dof{dof}"));
        assert_eq!(torque["size"], 48 + 8 * dof as u64);
    }
    let o = supervisor().args(["wire", "--dof", "9"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}
