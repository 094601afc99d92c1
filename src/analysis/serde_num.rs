//! Serde for numbers that may be non-finite (JSON has no NaN or infinity): a finite
//! number as itself, the others as the strings `"nan"`, `"inf"`, `"-inf"`; with
//! `#[serde(with = "serde_num")]` on an `f64`, `serde_num::opt` on an `Option<f64>`,
//! `serde_num::vec_opt` on a `Vec<Option<f64>>`. Finite values read back bit for bit.

use serde::{Deserialize, Deserializer, Serialize, Serializer};

#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum Num {
    Finite(f64),
    Text(String),
}

pub fn serialize<S: Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    match *x {
        x if x.is_finite() => Num::Finite(x),
        x if x.is_nan() => Num::Text("nan".into()),
        x if x > 0.0 => Num::Text("inf".into()),
        _ => Num::Text("-inf".into()),
    }
    .serialize(s)
}

pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    match Num::deserialize(d)? {
        Num::Finite(x) => Ok(x),
        Num::Text(t) => match t.as_str() {
            "inf" => Ok(f64::INFINITY),
            "-inf" => Ok(f64::NEG_INFINITY),
            "nan" => Ok(f64::NAN),
            _ => Err(serde::de::Error::custom(format!(
                "`{t}` is not a number (expected a number, \"inf\", \"-inf\" or \"nan\")"
            ))),
        },
    }
}

pub mod opt {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(x: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
        match x {
            Some(x) => super::serialize(x, s),
            None => s.serialize_none(),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f64>, D::Error> {
        #[derive(Deserialize)]
        struct W(#[serde(with = "super")] f64);
        Ok(Option::<W>::deserialize(d)?.map(|w| w.0))
    }
}

pub mod vec_opt {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct W(#[serde(with = "super::opt")] Option<f64>);

    pub fn serialize<S: Serializer>(x: &[Option<f64>], s: S) -> Result<S::Ok, S::Error> {
        x.iter().map(|v| W(*v)).collect::<Vec<_>>().serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<Option<f64>>, D::Error> {
        Ok(Vec::<W>::deserialize(d)?.into_iter().map(|w| w.0).collect())
    }
}
