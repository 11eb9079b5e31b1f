//! Numbers that are not finite in the JSON outputs: serde_json writes NaN and ±∞ as `null`;
//! [`lossy`] reads such a `null` back as NaN, so that summary.json and sweep.json of a run
//! that diverged deserialise into the structs that wrote them.

use serde::{Deserialize, Deserializer};

/// An f64 written by serde_json: a number, or `null` for a value that was not finite.
#[derive(Debug, Clone, Copy)]
struct Lossy(f64);

impl<'de> Deserialize<'de> for Lossy {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Lossy(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN)))
    }
}

/// A field of f64s whose `null`s read as NaN.
pub trait LossyF64: Sized {
    /// Reads it.
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error>;
}

impl LossyF64 for f64 {
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Lossy::deserialize(d)?.0)
    }
}

impl LossyF64 for Vec<f64> {
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Vec::<Lossy>::deserialize(d)?.into_iter().map(|x| x.0).collect())
    }
}

impl LossyF64 for Option<Vec<f64>> {
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(Option::<Vec<Lossy>>::deserialize(d)?.map(|v| v.into_iter().map(|x| x.0).collect()))
    }
}

impl<const K: usize> LossyF64 for [f64; K]
where
    [Lossy; K]: for<'a> Deserialize<'a>,
{
    fn read<'de, D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(<[Lossy; K]>::deserialize(d)?.map(|x| x.0))
    }
}

/// `#[serde(deserialize_with = "lossy")]`: the field with its `null`s read as NaN.
pub fn lossy<'de, D: Deserializer<'de>, T: LossyF64>(d: D) -> Result<T, D::Error> {
    T::read(d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    struct S {
        #[serde(deserialize_with = "lossy")]
        x: f64,
        #[serde(deserialize_with = "lossy")]
        v: Vec<f64>,
        #[serde(deserialize_with = "lossy")]
        o: Option<Vec<f64>>,
        #[serde(deserialize_with = "lossy")]
        a: [f64; 2],
    }

    #[test]
    fn null_reads_as_nan() {
        let s: S = serde_json::from_str(r#"{"x": null, "v": [1.5, null], "o": null, "a": [null, 2.0]}"#).unwrap();
        assert!(s.x.is_nan() && s.v[0] == 1.5 && s.v[1].is_nan() && s.o.is_none());
        assert!(s.a[0].is_nan() && s.a[1] == 2.0);
        let s: S = serde_json::from_str(r#"{"x": 1.0, "v": [], "o": [null], "a": [0.0, 0.0]}"#).unwrap();
        assert!(s.x == 1.0 && s.o.is_some_and(|o| o[0].is_nan()));
    }
}
