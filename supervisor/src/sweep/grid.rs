//! `--vary KEY=VALUES`: the axes of a sweep and their Cartesian product.
//!
//! VALUES is `start:stop:step` (numbers; `stop` included when the steps land on it) or a
//! comma list of TOML values (a bare word is a string; commas inside `[...]` do not split).

/// The sweep's pseudo-key for the tick rate: `dt = 1/rate` with the run's duration kept
/// (as `supervisor run --rate`).
pub const RATE_KEYS: [&str; 2] = ["realtime.rate", "rate"];

/// The most values one axis may have.
pub const MAX_VALUES: usize = 100_000;

/// One `--vary`: a key and its values.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The dotted scenario key (or a [`RATE_KEYS`] pseudo-key).
    pub key: String,
    /// Each value as TOML text, as given to `--set KEY=VALUE`.
    pub values: Vec<String>,
    /// Each value as a number, where it is one.
    pub numbers: Vec<Option<f64>>,
}

impl Axis {
    /// Whether every value is a number.
    pub fn numeric(&self) -> bool {
        self.numbers.iter().all(Option::is_some)
    }

    /// Whether this axis is the tick-rate pseudo-key.
    pub fn is_rate(&self) -> bool {
        RATE_KEYS.contains(&self.key.as_str())
    }
}

/// A number as a value: rounded to 12 significant digits (so that `0:0.3:0.1` gives 0.3, not
/// 0.30000000000000004) and printed by Rust's `{}`, which round-trips.
fn number_text(v: f64) -> (String, f64) {
    let rounded: f64 = format!("{v:.11e}").parse().unwrap_or(v);
    let rounded = if rounded == 0.0 { 0.0 } else { rounded };
    (format!("{rounded}"), rounded)
}

/// Splits on commas outside brackets and quotes.
fn split_list(s: &str) -> Vec<&str> {
    let (mut depth, mut quoted, mut start) = (0_i32, false, 0);
    let mut out = Vec::new();
    for (i, c) in s.char_indices() {
        match c {
            '"' => quoted = !quoted,
            '[' | '{' if !quoted => depth += 1,
            ']' | '}' if !quoted => depth -= 1,
            ',' if depth == 0 && !quoted => {
                out.push(&s[start..i]);
                start = i + 1;
            }
            _ => {}
        }
    }
    out.push(&s[start..]);
    out
}

/// Why a `--vary` argument is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VaryError {
    /// No `=`.
    #[error("expected KEY=VALUES")]
    NoEquals,
    /// The key, or a part of it, is empty.
    #[error("empty key")]
    EmptyKey,
    /// Nothing after `=`.
    #[error("no values")]
    NoValues,
    /// A range without three parts.
    #[error("a range is start:stop:step, got `{0}`")]
    RangeParts(String),
    /// A part of a range that is not a finite number.
    #[error("the range's {what} `{text}` is not a number")]
    RangeNumber {
        /// `start`, `stop` or `step`.
        what: &'static str,
        /// Its text.
        text: String,
    },
    /// A range whose step is 0.
    #[error("the range's step is 0")]
    ZeroStep,
    /// A range that holds no value.
    #[error("empty range: {start} to {stop} by {step}")]
    EmptyRange {
        /// Its start.
        start: f64,
        /// Its stop.
        stop: f64,
        /// Its step.
        step: f64,
    },
    /// More values than [`MAX_VALUES`].
    #[error("{0} values, more than {MAX_VALUES}")]
    TooMany(usize),
    /// An empty item in a list.
    #[error("an empty value in `{0}`")]
    EmptyValue(String),
}

/// Parses `KEY=VALUES`.
pub fn parse_vary(arg: &str) -> Result<Axis, VaryError> {
    let (key, values) = arg.split_once('=').ok_or(VaryError::NoEquals)?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        return Err(VaryError::EmptyKey);
    }
    let values = values.trim();
    if values.is_empty() {
        return Err(VaryError::NoValues);
    }
    let parts: Vec<&str> = values.split(':').collect();
    if parts.len() > 1 && !values.starts_with('"') && !values.contains('[') {
        if parts.len() != 3 {
            return Err(VaryError::RangeParts(values.to_string()));
        }
        let mut n = [0.0; 3];
        for (slot, (p, what)) in n.iter_mut().zip(parts.iter().zip(["start", "stop", "step"])) {
            *slot = p
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| VaryError::RangeNumber { what, text: p.trim().to_string() })?;
        }
        let [start, stop, step] = n;
        if step == 0.0 {
            return Err(VaryError::ZeroStep);
        }
        let span = (stop - start) / step;
        if span < -1e-9 {
            return Err(VaryError::EmptyRange { start, stop, step });
        }
        let count = (span + 1e-9).floor() as usize + 1;
        if count > MAX_VALUES {
            return Err(VaryError::TooMany(count));
        }
        let (values, numbers) = (0..count)
            .map(|i| {
                let (t, v) = number_text(start + i as f64 * step);
                (t, Some(v))
            })
            .unzip();
        return Ok(Axis { key: key.to_string(), values, numbers });
    }
    let mut out = Axis { key: key.to_string(), values: Vec::new(), numbers: Vec::new() };
    for item in split_list(values) {
        let item = item.trim();
        if item.is_empty() {
            return Err(VaryError::EmptyValue(values.to_string()));
        }
        let number = item.parse::<f64>().ok().filter(|v| v.is_finite());
        out.values.push(item.to_string());
        out.numbers.push(number);
    }
    if out.values.len() > MAX_VALUES {
        return Err(VaryError::TooMany(out.values.len()));
    }
    Ok(out)
}

/// The cases of the Cartesian product: for each, the index of its value on every axis, the
/// last axis varying fastest.
pub fn product(axes: &[Axis]) -> Vec<Vec<usize>> {
    let mut cases = vec![Vec::new()];
    for a in axes {
        cases = cases
            .into_iter()
            .flat_map(|c| {
                (0..a.values.len()).map(move |i| {
                    let mut c = c.clone();
                    c.push(i);
                    c
                })
            })
            .collect();
    }
    cases
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_lists() {
        let a = parse_vary("link.delay_us=0:40000:10000").unwrap();
        assert_eq!(a.values, ["0", "10000", "20000", "30000", "40000"]);
        let a = parse_vary("x=0:0.3:0.1").unwrap();
        assert_eq!(a.values, ["0", "0.1", "0.2", "0.3"]);
        let a = parse_vary("law=ch3,ch4").unwrap();
        assert_eq!(a.values, ["ch3", "ch4"]);
        assert!(!a.numeric());
        let a = parse_vary("plant.q0=[0.4, 1.8],[0.2,2.0]").unwrap();
        assert_eq!(a.values, ["[0.4, 1.8]", "[0.2,2.0]"]);
        let refused = [
            ("x=1:0:1", VaryError::EmptyRange { start: 1.0, stop: 0.0, step: 1.0 }),
            ("x=0:1:0", VaryError::ZeroStep),
            ("x=a:1:1", VaryError::RangeNumber { what: "start", text: "a".into() }),
            ("x=", VaryError::NoValues),
            ("=1", VaryError::EmptyKey),
            ("x=1,,2", VaryError::EmptyValue("1,,2".into())),
            ("x=1:2", VaryError::RangeParts("1:2".into())),
            ("x", VaryError::NoEquals),
        ];
        for (bad, why) in refused {
            assert_eq!(parse_vary(bad), Err(why), "{bad}");
        }
        let p = product(&[parse_vary("a=1,2").unwrap(), parse_vary("b=1,2,3").unwrap()]);
        assert_eq!(p.len(), 6);
        assert_eq!(p[1], [0, 1]);
    }
}
