//! Reading a scenario: the file, the `--set KEY=VALUE` overrides, the arm its plant describes
//! (a URDF plant's file), validation, and where in the file a refused key is (line and
//! column).

use std::ops::Range;
use std::path::{Path, PathBuf};

use super::arm::ArmInfo;
use super::error::{KeyPath, KeySegment, OverrideError, Reason, ScenarioError, ValidationError};
use super::joints::PerJoint;
use super::schema::{PlantConfig, PlantModelKind, Scenario};
use crate::dynamics::{Chain, ChainOptions, UrdfError};

impl Scenario {
    /// Reads and validates a scenario file, applying `--set KEY=VALUE` overrides first.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ScenarioError::Io { file: path.to_path_buf(), source })?;
        let mut scenario = Self::parse(&text, path, overrides)?;
        if scenario.name.is_none() {
            scenario.name = path.file_stem().map(|s| s.to_string_lossy().into_owned());
        }
        Ok(scenario)
    }

    /// Parses and validates scenario text; `file` names it in errors.
    pub fn parse(text: &str, file: &Path, overrides: &[String]) -> Result<Scenario, ScenarioError> {
        let invalid = |key: String, span: Option<Range<usize>>, reason: String, src: &str| ScenarioError::Invalid {
            file: file.to_path_buf(),
            key,
            line_col: span.map(|s| line_col(src, s.start)),
            reason,
        };
        // With overrides, the text is re-rendered from the patched table; positions then refer
        // to the original file only where the key was not overridden, so they are dropped.
        let owned;
        let (src, positions) = if overrides.is_empty() {
            (text, true)
        } else {
            let mut table: toml::Table = text
                .parse()
                .map_err(|e: toml::de::Error| invalid(String::new(), e.span(), e.message().to_string(), text))?;
            for o in overrides {
                apply_override(&mut table, o)?;
            }
            owned = toml::to_string(&table)
                .map_err(|e| ScenarioError::Override { arg: overrides.join(" "), reason: e.into() })?;
            (owned.as_str(), false)
        };
        let de = toml::Deserializer::parse(src)
            .map_err(|e| invalid(String::new(), e.span(), e.message().to_string(), src))?;
        let mut scenario: Scenario = serde_path_to_error::deserialize(de).map_err(|e| {
            let key = e.path().to_string();
            let key = if key == "." { String::new() } else { key };
            let inner = e.into_inner();
            let span = if positions { inner.span() } else { None };
            invalid(key, span, inner.message().to_string(), src)
        })?;
        if let Err(error) = scenario.resolve_arm(file).and_then(|()| scenario.validate()) {
            let span = if positions { key_span(src, &error.key) } else { None };
            return Err(ScenarioError::Refused {
                file: file.to_path_buf(),
                line_col: span.map(|s| line_col(src, s.start)),
                error: Box::new(error),
            });
        }
        Ok(scenario)
    }

    /// Reads the arm the plant model describes: a URDF plant's file (resolved relative to the
    /// scenario `file` and rewritten as an absolute path, so that a resolved scenario written
    /// elsewhere still finds it) and its joints.
    fn resolve_arm(&mut self, file: &Path) -> Result<(), ValidationError> {
        let base = file.parent().unwrap_or(Path::new("."));
        let absolute = |p: &Path| -> PathBuf {
            let joined = if p.is_absolute() { p.to_path_buf() } else { base.join(p) };
            std::fs::canonicalize(&joined).unwrap_or(joined)
        };
        if let Some(n) = &self.ch4.nominal_urdf {
            self.ch4.nominal_urdf = Some(absolute(n));
        }
        if self.plant.model != PlantModelKind::Urdf {
            self.arm = ArmInfo::two_link();
            return Ok(());
        }
        let urdf_key = || KeyPath::new("plant").key("urdf");
        let Some(path) = &self.plant.urdf else {
            return Err(ValidationError::new(urdf_key(), Reason::NoUrdf));
        };
        let path = absolute(path);
        self.arm = self.plant.urdf_arm(&path).map_err(|e| ValidationError::new(urdf_key(), e.into()))?;
        self.plant.urdf = Some(path);
        if let Some(n) = &self.ch4.nominal_urdf {
            let nominal_key = || KeyPath::new("ch4").key("nominal_urdf");
            let nominal = self.plant.urdf_arm(n).map_err(|e| ValidationError::new(nominal_key(), e.into()))?;
            if nominal.dof != self.arm.dof {
                return Err(ValidationError::new(
                    nominal_key(),
                    Reason::NominalJoints {
                        nominal: nominal.source,
                        nominal_dof: nominal.dof,
                        plant: self.arm.source.clone(),
                        plant_dof: self.arm.dof,
                    },
                ));
            }
        }
        Ok(())
    }
}

impl PlantConfig {
    /// The chain of the URDF at `path` with this plant's locks and gravity; `armature` is
    /// applied when `with_armature` (its length is checked by validation, which first reads the
    /// chain without it to learn the DOF).
    pub fn urdf_chain(&self, path: &Path, with_armature: bool) -> Result<Chain, UrdfError> {
        let mut opts = ChainOptions {
            armature: None,
            lock: self.lock.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            gravity: self.gravity.vector(),
        };
        let chain = Chain::from_urdf_file(path, &opts)?;
        match (&self.armature, with_armature) {
            (Some(a), true) => {
                opts.armature = Some(match a {
                    PerJoint::Same(v) => vec![*v; chain.dof()],
                    PerJoint::Each(v) => v.clone(),
                });
                Chain::from_urdf_file(path, &opts)
            }
            _ => Ok(chain),
        }
    }

    /// The arm of the URDF at `path`: its joints and their limits.
    fn urdf_arm(&self, path: &Path) -> Result<ArmInfo, UrdfError> {
        self.urdf_chain(path, false).map(|chain| ArmInfo::of_chain(path, &chain))
    }
}

/// Converts a byte offset into a 1-based (line, column).
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let col = before.rfind('\n').map_or(before.chars().count(), |p| before[p + 1..].chars().count()) + 1;
    (line, col)
}

/// The span of `key`'s value in a TOML text (for errors found after parsing): the value of
/// the last step, or the key of the first step whose value is not a table; `None` where the
/// text does not give the key.
fn key_span(text: &str, key: &KeyPath) -> Option<Range<usize>> {
    use toml::de::{DeTable, DeValue};
    let root = DeTable::parse(text).ok()?;
    let mut table = root.get_ref();
    let mut steps = key.segments().iter().peekable();
    while let Some(step) = steps.next() {
        let KeySegment::Key(name) = step else { return None };
        let (k, mut value) = table.iter().find(|(k, _)| k.get_ref().as_ref() == *name)?;
        if let Some(&&KeySegment::Index(i)) = steps.peek() {
            steps.next();
            if let DeValue::Array(a) = value.get_ref() {
                value = a.get(i)?;
            }
        }
        if steps.peek().is_none() {
            return Some(value.span());
        }
        match value.get_ref() {
            DeValue::Table(t) => table = t,
            _ => return Some(k.span()),
        }
    }
    None
}

/// Splits `KEY=VALUE` and applies it to a TOML table (`VALUE` is TOML; a bare word is a string).
fn apply_override(table: &mut toml::Table, arg: &str) -> Result<(), ScenarioError> {
    let err = |reason: OverrideError| ScenarioError::Override { arg: arg.to_string(), reason };
    let (key, value) = arg.split_once('=').ok_or_else(|| err(OverrideError::NoValue))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(err(OverrideError::EmptyKey));
    }
    let value = value.trim();
    let parsed: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) => toml::Value::String(value.to_string()),
    };
    let mut parts: Vec<&str> = key.split('.').collect();
    let last = parts.pop().expect("non-empty key");
    let mut cur = table;
    for p in parts {
        let entry = cur.entry(p.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = match entry {
            toml::Value::Table(t) => t,
            _ => return Err(err(OverrideError::NotATable(p.to_string()))),
        };
    }
    cur.insert(last.to_string(), parsed);
    Ok(())
}
