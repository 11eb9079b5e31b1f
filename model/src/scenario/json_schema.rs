//! The JSON Schema of a scenario file as users write it (`supervisor schema`,
//! `docs/scenario.schema.json`), derived from the serde types with schemars.
//!
//! The schema is JSON Schema draft 7 with every subschema inlined (no `$ref`), so that editors
//! that read only the keywords of draft 4 (taplo, Even Better TOML) complete and check every key.
//! It holds each key's type, its description (the doc comment, with the unit), its default, the
//! allowed values of the enums, the ranges that [`Scenario::validate`] enforces on single values,
//! and `additionalProperties: false` wherever the loader refuses unknown keys. Checks that relate
//! two keys (`p1 < p2`, `t` or `tick`, a deadline within the tick) and the arm's joint count are
//! left to the loader.
//!
//! The value types whose serde forms are written by hand ([`PerJoint`], [`JointMatrix`],
//! [`GainMatrix`], [`Gravity`], [`PerElement`]) describe their written forms here. A bound given
//! on a key of such a type (`extend("exclusiveMinimum" = 0)`) applies to every number it holds:
//! [`scenario_schema`] moves it onto the numbers of each form.

use std::borrow::Cow;

use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};
use serde_json::{Map, Value};

use super::joints::{GainMatrix, Gravity, JointMatrix, PerJoint};
use super::schema::{PerElement, Scenario};

/// A number (any arm) or an array of numbers.
fn number_or_array(array: Value) -> Schema {
    json_schema!({ "anyOf": [{ "type": "number" }, array] })
}

impl JsonSchema for PerJoint {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        "PerJoint".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        number_or_array(serde_json::json!({ "type": "array", "items": { "type": "number" }, "minItems": 1 }))
    }
}

impl<const N: usize> JsonSchema for PerElement<N> {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        format!("PerElement{N}").into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        number_or_array(
            serde_json::json!({ "type": "array", "items": { "type": "number" }, "minItems": N, "maxItems": N }),
        )
    }
}

impl JsonSchema for JointMatrix {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        "JointMatrix".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "anyOf": [
                { "type": "number", "description": "a·I" },
                { "type": "array", "items": { "type": "number" }, "minItems": 1, "description": "the diagonal" },
                {
                    "type": "array",
                    "items": { "type": "array", "items": { "type": "number" }, "minItems": 1 },
                    "minItems": 1,
                    "description": "N rows of N numbers"
                }
            ]
        })
    }
}

impl JsonSchema for GainMatrix {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        "GainMatrix".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        json_schema!({
            "anyOf": [
                {
                    "type": "array",
                    "items": { "type": "number" },
                    "minItems": 2,
                    "maxItems": 2,
                    "description": "[k1, k2]: [k1·I k2·I]"
                },
                {
                    "type": "array",
                    "items": { "type": "array", "items": { "type": "number" }, "minItems": 2 },
                    "minItems": 1,
                    "description": "N rows of 2N numbers: [K1 K2]"
                }
            ]
        })
    }
}

impl JsonSchema for Gravity {
    fn inline_schema() -> bool {
        true
    }

    fn schema_name() -> Cow<'static, str> {
        "Gravity".into()
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        number_or_array(serde_json::json!({
            "type": "array",
            "items": { "type": "number" },
            "minItems": 3,
            "maxItems": 3,
            "description": "a world-frame vector [x, y, z] (URDF arms only)"
        }))
    }
}

/// The keywords of a bound on numbers.
const NUMBER_BOUNDS: [&str; 6] = ["minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum", "multipleOf", "not"];

/// The `type` of a schema, if it names one.
fn type_of(schema: &Map<String, Value>) -> Option<&str> {
    schema.get("type").and_then(Value::as_str)
}

/// Puts `bounds` on every number that `schema` admits: itself, its array items, the forms of
/// an `anyOf` or `oneOf`.
fn bound_numbers(schema: &mut Value, bounds: &Map<String, Value>) {
    let Some(obj) = schema.as_object_mut() else { return };
    match type_of(obj) {
        Some("number" | "integer") => obj.extend(bounds.clone()),
        Some("array") => {
            if let Some(items) = obj.get_mut("items") {
                bound_numbers(items, bounds);
            }
        }
        _ => {}
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(Value::Array(forms)) = obj.get_mut(key) {
            forms.iter_mut().for_each(|f| bound_numbers(f, bounds));
        }
    }
}

/// The subschemas of `schema` (one level down).
fn children(obj: &mut Map<String, Value>) -> Vec<&mut Value> {
    let mut out = Vec::new();
    for (k, v) in obj.iter_mut() {
        match (k.as_str(), v) {
            ("properties", Value::Object(props)) => out.extend(props.values_mut()),
            ("items" | "additionalProperties", v @ Value::Object(_)) => out.push(v),
            ("anyOf" | "oneOf" | "allOf", Value::Array(forms)) => out.extend(forms.iter_mut()),
            _ => {}
        }
    }
    out
}

/// Rewrites the generated schema into the file's form: `null` removed (TOML has none; an
/// absent key is the default), bounds on per-joint and matrix keys moved onto their numbers,
/// the defaults of whole sections dropped (each key has its own), the number formats of Rust's
/// types (`double`, `uint32`, …, not JSON Schema's) dropped, and the enums of names listed.
fn tidy(schema: &mut Value) {
    let Some(obj) = schema.as_object_mut() else { return };
    drop_null(obj);
    if !matches!(type_of(obj), Some("number" | "integer")) {
        let bounds: Map<String, Value> =
            NUMBER_BOUNDS.iter().filter_map(|k| obj.remove(*k).map(|v| (k.to_string(), v))).collect();
        if !bounds.is_empty() {
            let mut this = Value::Object(std::mem::take(obj));
            bound_numbers(&mut this, &bounds);
            let Value::Object(back) = this else { unreachable!("an object stays an object") };
            *obj = back;
        }
    }
    // A section's default is its keys' defaults, each given on the key.
    if obj.contains_key("properties") {
        obj.remove("default");
    }
    if matches!(obj.get("format").and_then(Value::as_str), Some(f) if f.starts_with("int") || f.starts_with("uint") || f == "double" || f == "float")
    {
        obj.remove("format");
    }
    enum_values(obj);
    for child in children(obj) {
        tidy(child);
    }
}

/// Removes `null` from a schema's types and forms, and a `null` default.
fn drop_null(obj: &mut Map<String, Value>) {
    if let Some(Value::Array(types)) = obj.get_mut("type") {
        types.retain(|t| t != "null");
        if let [one] = types.as_slice() {
            let one = one.clone();
            obj.insert("type".into(), one);
        }
    }
    for key in ["anyOf", "oneOf"] {
        let Some(Value::Array(forms)) = obj.get_mut(key) else { continue };
        forms.retain(|f| f.get("type").and_then(Value::as_str) != Some("null") && f.get("const") != Some(&Value::Null));
        if forms.len() == 1 {
            let Some(Value::Object(only)) = forms.pop() else { continue };
            obj.remove(key);
            for (k, v) in only {
                obj.entry(k).or_insert(v);
            }
        }
    }
    if obj.get("default") == Some(&Value::Null) {
        obj.remove("default");
    }
}

/// An enum of names (a `oneOf` of documented `const`s) also as an `enum`, with the names'
/// documentation where taplo looks for it (`x-taplo.docs.enumValues`), so that an editor
/// completes the names.
fn enum_values(obj: &mut Map<String, Value>) {
    let Some(Value::Array(forms)) = obj.get("oneOf") else { return };
    let names: Option<Vec<Value>> = forms.iter().map(|f| f.get("const").filter(|c| c.is_string()).cloned()).collect();
    let Some(names) = names else { return };
    let docs: Vec<Value> = forms.iter().map(|f| f.get("description").cloned().unwrap_or(Value::Null)).collect();
    obj.insert("enum".into(), Value::Array(names));
    obj.insert("x-taplo".into(), serde_json::json!({ "docs": { "enumValues": docs } }));
}

/// The JSON Schema of a scenario file (JSON Schema draft 7, every subschema inlined).
pub fn scenario_schema() -> Value {
    let generator = schemars::generate::SchemaSettings::draft07()
        .with(|s| {
            s.inline_subschemas = true;
        })
        .into_generator();
    let mut schema = generator.into_root_schema_for::<Scenario>().to_value();
    tidy(&mut schema);
    if let Some(obj) = schema.as_object_mut() {
        obj.insert("title".into(), "tsm-rt scenario".into());
    }
    schema
}

/// [`scenario_schema`] as the text `supervisor schema` prints and `docs/scenario.schema.json`
/// holds: pretty-printed, with a final newline.
pub fn scenario_schema_text() -> String {
    let mut text = serde_json::to_string_pretty(&scenario_schema()).expect("a JSON value prints");
    text.push('\n');
    text
}
