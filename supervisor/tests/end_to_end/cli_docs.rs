//! docs/cli.md against the binary: the page is the output of the hidden verb
//! `supervisor help-markdown` (clap-markdown over the clap definitions), so a verb or flag added,
//! removed or reworded without regenerating the page fails here. Likewise
//! docs/scenario.schema.json is the output of `supervisor schema`.

use crate::common;
use common::*;

#[test]
fn cli_doc_matches_the_help() {
    let _g = common::shared();
    let o = supervisor().arg("help-markdown").output().unwrap();
    check(&o, "supervisor help-markdown");
    let generated = String::from_utf8(o.stdout).unwrap();
    let page = std::fs::read_to_string(root().join("docs/cli.md")).unwrap();
    if page != generated {
        let line = page.lines().zip(generated.lines()).position(|(a, b)| a != b);
        let at = line.map_or_else(
            || {
                format!(
                    "lengths differ: {} lines in the page, {} generated",
                    page.lines().count(),
                    generated.lines().count()
                )
            },
            |i| format!("first difference at line {}", i + 1),
        );
        panic!(
            "docs/cli.md differs from `supervisor help-markdown` ({at}); regenerate it with\n    \
             cargo run -p supervisor -- help-markdown > docs/cli.md"
        );
    }
}

#[test]
fn scenario_schema_file_matches_the_schema_verb() {
    let _g = common::shared();
    let o = supervisor().arg("schema").output().unwrap();
    check(&o, "supervisor schema");
    let generated = String::from_utf8(o.stdout).unwrap();
    let schema: serde_json::Value = serde_json::from_str(&generated).unwrap();
    assert_eq!(schema["$schema"], "http://json-schema.org/draft-07/schema#");
    assert_eq!(schema["additionalProperties"], false);
    let shipped = std::fs::read_to_string(root().join("docs/scenario.schema.json")).unwrap();
    assert!(
        shipped == generated,
        "docs/scenario.schema.json differs from `supervisor schema`; regenerate it with\n    \
         cargo run -p supervisor -- schema > docs/scenario.schema.json"
    );
}
