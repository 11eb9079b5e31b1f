//! The scenario file's JSON Schema against what ships beside it: `docs/scenario.schema.json` is
//! the generated schema, `docs/scenarios.md` documents every key the schema has (and no other)
//! with the schema's default and enum names, and the broken examples that the outside validator
//! refuses (`scripts/check-scenarios.py`) are refused by the loader too.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;
use tsm_model::scenario::{scenario_schema, scenario_schema_text, Scenario};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

/// The keys of the tables that `schema` admits: its own `properties`, those of the tables of an
/// array of tables (`[[fault]]`), and those of each form of an `anyOf`, `oneOf` or `allOf`.
fn table_keys(schema: &Value) -> Option<BTreeMap<&str, &Value>> {
    let mut keys = BTreeMap::new();
    let mut table = false;
    if let Some(Value::Object(props)) = schema.get("properties") {
        table = true;
        keys.extend(props.iter().map(|(k, v)| (k.as_str(), v)));
    }
    if schema.get("type").and_then(Value::as_str) == Some("array") {
        if let Some(inner) = schema.get("items").and_then(table_keys) {
            table = true;
            keys.extend(inner);
        }
    }
    for forms in ["anyOf", "oneOf", "allOf"].iter().filter_map(|k| schema.get(*k).and_then(Value::as_array)) {
        for inner in forms.iter().filter_map(table_keys) {
            table = true;
            keys.extend(inner);
        }
    }
    table.then_some(keys)
}

/// Every key a scenario file can give a value to, as a dotted path (`plant.q0`, `fault.kind`),
/// with its schema: the keys of tables that are not tables themselves (a table of free keys,
/// `plant.lock`, is one key).
fn schema_keys<'a>(schema: &'a Value, prefix: &str, out: &mut BTreeMap<String, &'a Value>) {
    for (k, v) in table_keys(schema).unwrap_or_default() {
        let path = if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
        match table_keys(v) {
            Some(_) => schema_keys(v, &path, out),
            None => {
                out.insert(path, v);
            }
        }
    }
}

/// One row of the key tables of docs/scenarios.md.
struct DocRow {
    line: usize,
    cells: Vec<String>,
}

/// The rows of the tables under `## Keys` in docs/scenarios.md whose first cell is a key in
/// backticks, by key: (key, type, unit, default, allowed).
fn documented_keys(page: &str) -> BTreeMap<String, DocRow> {
    let mut rows = BTreeMap::new();
    let mut in_keys = false;
    for (i, line) in page.lines().enumerate() {
        if let Some(heading) = line.strip_prefix("## ") {
            in_keys = heading.trim() == "Keys";
            continue;
        }
        if !in_keys || !line.starts_with("| `") {
            continue;
        }
        // `\|` inside a cell is a literal bar.
        let cells: Vec<String> =
            line.replace("\\|", "\u{0}").split('|').map(|c| c.trim().replace('\u{0}', "|")).collect();
        let cells = cells[1..cells.len() - 1].to_vec();
        let key = cells[0].trim_matches('`').to_string();
        let previous = rows.insert(key.clone(), DocRow { line: i + 1, cells });
        assert!(previous.is_none(), "docs/scenarios.md documents `{key}` twice");
    }
    rows
}

/// The first value in backticks in a cell, read as TOML (`"ch3"`, `[0.5, 1.5]`, `-4`).
fn first_toml_value(cell: &str) -> Option<Value> {
    let start = cell.find('`')? + 1;
    let len = cell[start..].find('`')?;
    let table: toml::Table = format!("v = {}", &cell[start..start + len]).parse().ok()?;
    serde_json::to_value(&table["v"]).ok()
}

/// Whether a documented default is the schema's: numbers compared as numbers, and a number
/// stands for an array of that number (a per-joint or per-element value).
fn same_value(documented: &Value, schema: &Value) -> bool {
    match (documented, schema) {
        (Value::Number(a), Value::Number(b)) => a.as_f64() == b.as_f64(),
        (Value::Array(a), Value::Array(b)) => a.len() == b.len() && a.iter().zip(b).all(|(a, b)| same_value(a, b)),
        (Value::Number(_), Value::Array(b)) => !b.is_empty() && b.iter().all(|b| same_value(documented, b)),
        (a, b) => a == b,
    }
}

#[test]
fn the_shipped_schema_is_the_generated_one() {
    let shipped = std::fs::read_to_string(root().join("docs/scenario.schema.json")).unwrap();
    assert!(
        shipped == scenario_schema_text(),
        "docs/scenario.schema.json differs from the scenario types' schema; regenerate it with\n    \
         cargo run -p supervisor -- schema > docs/scenario.schema.json"
    );
}

#[test]
fn scenarios_md_documents_every_key_of_the_schema_and_no_other() {
    let schema = scenario_schema();
    let mut keys = BTreeMap::new();
    schema_keys(&schema, "", &mut keys);
    // The walk itself: sections, arrays of tables and tables of free keys.
    for k in ["dt", "plant.q0", "plant.lock", "fault.kind", "switch.law", "link.delay_us"] {
        assert!(keys.contains_key(k), "the schema walk misses `{k}`");
    }
    let page = std::fs::read_to_string(root().join("docs/scenarios.md")).unwrap();
    let docs = documented_keys(&page);

    let mut problems = Vec::new();
    let schema_set: BTreeSet<&String> = keys.keys().collect();
    let doc_set: BTreeSet<&String> = docs.keys().collect();
    for k in schema_set.difference(&doc_set) {
        problems.push(format!("`{k}`: a key of the scenario file that docs/scenarios.md does not document"));
    }
    for k in doc_set.difference(&schema_set) {
        let line = docs[*k].line;
        problems.push(format!("docs/scenarios.md:{line}: `{k}` is documented but the scenario file has no such key"));
    }
    for (k, row) in docs.iter().filter(|(k, _)| keys.contains_key(*k)) {
        let at = format!("docs/scenarios.md:{}: `{k}`", row.line);
        let [_, ty, _unit, default, allowed] = row.cells.as_slice() else {
            problems.push(format!("{at}: expected the five columns key, type, unit, default, allowed"));
            continue;
        };
        if ty.is_empty() {
            problems.push(format!("{at}: no type"));
        }
        let key_schema = keys[k];
        if let Some(names) = key_schema.get("enum").and_then(Value::as_array) {
            for name in names.iter().filter_map(Value::as_str) {
                if !allowed.contains(&format!("`{name}`")) {
                    problems.push(format!("{at}: the allowed values do not name `{name}`"));
                }
            }
        }
        match (key_schema.get("default"), first_toml_value(default)) {
            (Some(d), _)
                if d.as_object().is_some_and(|o| o.is_empty()) || d.as_array().is_some_and(|a| a.is_empty()) => {}
            (Some(d), Some(doc)) if !same_value(&doc, d) => {
                problems.push(format!("{at}: documented default {doc}, the schema's is {d}"))
            }
            (Some(d), None) => problems.push(format!("{at}: the default {d} is not documented (in backticks)")),
            _ => {}
        }
    }
    assert!(problems.is_empty(), "docs/scenarios.md and the scenario schema disagree:\n{}", problems.join("\n"));
}

#[test]
fn the_broken_examples_are_refused_by_the_loader() {
    let dir = root().join("tests/schema/broken");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            assert!(Scenario::load(&path, &[]).is_err(), "{} loads, but it is a broken example", path.display());
            n += 1;
        }
    }
    assert!(n >= 3, "expected the broken examples in {}", dir.display());
}
