//! The shapes of the typed configuration's boundary that are not the core's own types: nested
//! sequences read as row-major matrices, and a network layer given by its rows. The bottom floor
//! below `config`, `network` and `policy` (it imports only serde and the errors).

use serde::de::{DeserializeSeed, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};

/// The prefix of the error of an unknown name; the bindings raise it as
/// `UnknownComponentError` (the message is `unknown name "x"; expected one of 'a', 'b'`).
pub const UNKNOWN_NAME: &str = "unknown name ";

/// The deserialization error of a name that is not among `names`.
pub fn unknown_name<E: serde::de::Error>(name: &str, names: &[&str]) -> E {
    E::custom(format!(
        "{UNKNOWN_NAME}{name:?}; expected {}",
        crate::error::one_of(names)
    ))
}

/// A row-major matrix (or vector) from nested sequences of any depth. The values are appended
/// as they arrive (no intermediate buffer: this runs for every matrix of every system).
pub fn flat<'de, De: Deserializer<'de>>(de: De) -> std::result::Result<Vec<f64>, De::Error> {
    let mut out = Vec::new();
    Flat(&mut out).deserialize(de)?;
    Ok(out)
}

/// Appends a number, or every number of a nested sequence in order, to its vector.
struct Flat<'a>(&'a mut Vec<f64>);

impl<'de> DeserializeSeed<'de> for Flat<'_> {
    type Value = ();

    fn deserialize<De: Deserializer<'de>>(self, de: De) -> std::result::Result<(), De::Error> {
        de.deserialize_any(self)
    }
}

impl<'de> Visitor<'de> for Flat<'_> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a number or a nested sequence of numbers")
    }

    fn visit_f64<E: serde::de::Error>(self, v: f64) -> std::result::Result<(), E> {
        self.0.push(v);
        Ok(())
    }

    fn visit_i64<E: serde::de::Error>(self, v: i64) -> std::result::Result<(), E> {
        self.0.push(v as f64);
        Ok(())
    }

    fn visit_u64<E: serde::de::Error>(self, v: u64) -> std::result::Result<(), E> {
        self.0.push(v as f64);
        Ok(())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<(), A::Error> {
        let out = self.0;
        while seq.next_element_seed(Flat(&mut *out))?.is_some() {}
        Ok(())
    }
}

/// An (out, in) matrix from its rows: the row-major values, `in` and `out`.
fn flat_rows<'de, De: Deserializer<'de>>(
    de: De,
) -> std::result::Result<(Vec<f64>, usize, usize), De::Error> {
    let rows = Vec::<Vec<f64>>::deserialize(de)?;
    let n_in = rows.first().map_or(0, Vec::len);
    if rows.iter().any(|r| r.len() != n_in) {
        return Err(serde::de::Error::custom(
            "rows of equal length (an (out, in) matrix)",
        ));
    }
    let n_out = rows.len();
    Ok((rows.into_iter().flatten().collect(), n_in, n_out))
}

/// A network layer on the wire: `{"weight": (out, in) rows, "bias": (out,)}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerWire {
    #[serde(deserialize_with = "flat_rows")]
    pub weight: (Vec<f64>, usize, usize),
    #[serde(deserialize_with = "flat")]
    pub bias: Vec<f64>,
}

/// The core error of a deserialization failure at `path` (serde_path_to_error's dotted path,
/// `.` for the root) with serde's message `msg`: an unknown name is `UnknownComponent`, anything
/// else `InvalidInput`, each naming the field.
pub fn boundary_error(path: &str, msg: &str) -> crate::error::Error {
    use crate::error::Error;
    let at = |field: &str| match (path, field) {
        (".", f) => f.to_string(),
        (p, "") => p.to_string(),
        (p, f) => format!("{p}.{f}"),
    };
    let quoted = |m: &str| m.split('`').nth(1).unwrap_or("").to_string();
    if let Some(rest) = msg.strip_prefix(UNKNOWN_NAME) {
        let (got, expected) = rest
            .split_once("; expected ")
            .unwrap_or((rest, "a known name"));
        return Error::unknown(&at(""), expected, got);
    }
    if let Some(rest) = msg.strip_prefix("unknown variant ") {
        let (got, expected) = rest
            .split_once(", expected ")
            .unwrap_or((rest, "a known name"));
        return Error::unknown(&at(""), expected, got);
    }
    if msg.starts_with("missing field ") {
        return Error::invalid(&at(&quoted(msg)), "a value", "none");
    }
    if let Some(rest) = msg.strip_prefix("unknown field ") {
        let (_, expected) = rest
            .split_once(", expected ")
            .unwrap_or((rest, "a known field"));
        return Error::invalid(
            &at(&quoted(msg)),
            format!("a field among {expected}"),
            "an unknown field",
        );
    }
    Error::invalid(&at(""), "a value of the right type", msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    #[test]
    fn boundary_errors_name_the_field() {
        let e = boundary_error(
            "scheduler.kind",
            "unknown name \"foo\"; expected one of 'a', 'b'",
        );
        assert_eq!(
            e,
            Error::unknown("scheduler.kind", "one of 'a', 'b'", "\"foo\"")
        );
        let e = boundary_error("systems[0]", "missing field `x0`");
        assert_eq!(e, Error::invalid("systems[0].x0", "a value", "none"));
        let e = boundary_error(".", "missing field `run`");
        assert_eq!(e, Error::invalid("run", "a value", "none"));
        let e = boundary_error(
            "control.policies[0]",
            "unknown variant `foo`, expected one of `zero`, `linear`",
        );
        assert!(
            matches!(e, Error::UnknownComponent { ref param, .. } if param == "control.policies[0]")
        );
        let e = boundary_error(
            "run",
            "unknown field `hrizon`, expected `horizon` or `runs`",
        );
        assert!(matches!(e, Error::InvalidInput { ref param, .. } if param == "run.hrizon"));
        let e = boundary_error("run.horizon", "invalid type: string \"x\", expected usize");
        assert!(matches!(e, Error::InvalidInput { ref param, .. } if param == "run.horizon"));
    }
}
