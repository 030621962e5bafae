//! TOML parameter files that override shipped defaults key by key (configs/*.toml, embedded in
//! the binary). A user file need only name the values it changes; unknown keys are errors, so a
//! typo cannot silently leave a default in force.

use crate::error::{Error, Result};
use serde::de::DeserializeOwned;
use std::path::Path;

fn parse_table(text: &str, origin: &Path, what: &str) -> Result<toml::Table> {
    text.parse::<toml::Table>().map_err(|e| {
        Error::bad_file(
            origin,
            format!("is not valid TOML ({e})"),
            format!("write the {what} as `key = value` lines, as in the shipped file"),
        )
    })
}

/// Recursively replace entries of `base` by those of `over`, keeping nested tables' other keys.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (key, value) in over {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// `defaults` with every key of `user` (if any) laid over it, deserialized into `T`.
/// `what` names the kind of file in messages ("vehicle file", "planner file").
pub fn overlay<T: DeserializeOwned>(
    defaults: &str,
    user: Option<(&str, &Path)>,
    what: &str,
) -> Result<T> {
    let default_origin = Path::new("(built-in defaults)");
    let mut table = parse_table(defaults, default_origin, what)?;
    let origin = match user {
        Some((text, path)) => {
            merge(&mut table, parse_table(text, path, what)?);
            path
        }
        None => default_origin,
    };
    table.try_into().map_err(|e: toml::de::Error| {
        Error::bad_file(
            origin,
            format!("is not a valid {what} ({e})"),
            "use only the keys of the shipped file, with values of the same type",
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Sample {
        a: f64,
        b: i64,
        inner: Inner,
    }

    #[derive(Debug, serde::Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Inner {
        c: f64,
        d: String,
    }

    const DEFAULTS: &str = "a = 1.0\nb = 2\n[inner]\nc = 3.0\nd = \"x\"\n";

    #[test]
    fn user_keys_override_defaults_one_by_one() {
        let s: Sample = overlay(
            DEFAULTS,
            Some(("b = 7\n[inner]\nd = \"y\"", Path::new("u.toml"))),
            "t",
        )
        .unwrap();
        assert_eq!(
            s,
            Sample {
                a: 1.0,
                b: 7,
                inner: Inner {
                    c: 3.0,
                    d: "y".into()
                }
            }
        );
    }

    #[test]
    fn unknown_or_mistyped_keys_name_the_user_file() {
        for bad in ["e = 1.0", "b = \"seven\"", "b = "] {
            let e = overlay::<Sample>(DEFAULTS, Some((bad, Path::new("u.toml"))), "t").unwrap_err();
            assert!(e.to_string().contains("u.toml"), "{e}");
        }
    }
}
