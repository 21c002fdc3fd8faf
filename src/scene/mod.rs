//! Scenes: TOML text → overrides → serde schema → validated setup. Built-in scenes are
//! embedded in the binary and loaded by name exactly like files.

pub mod builtin;
pub mod lattice;
pub mod overrides;
pub mod schema;
mod validate;

use crate::error::{Error, Result};
use std::path::Path;

pub use validate::defaults::{self, Choice, Numerics};
pub use validate::{
    planar_midpoints, ElementSetup, FiberSetup, Fill, Initial, Limits, Loading, RandomPlanar,
    Scene, SceneSetup, Segment, SphSetup, DEFAULT_HOURGLASS, DEFAULT_SHIFTING,
};

/// Where a scene came from.
#[derive(Debug, Clone, PartialEq)]
pub enum SceneSource {
    Builtin(&'static str),
    File(std::path::PathBuf),
}

/// Loads a scene by built-in name or path and applies `--set` overrides.
pub fn load(name_or_path: &str, overrides: &[String]) -> Result<Scene> {
    let (text, source, display) = if let Some(b) = builtin::find(name_or_path) {
        (
            b.text.to_string(),
            SceneSource::Builtin(b.name),
            b.name.to_string(),
        )
    } else {
        let path = Path::new(name_or_path);
        if !path.exists() {
            return Err(Error::UnknownScene {
                name: name_or_path.to_string(),
                available: builtin::names().join(", "),
            });
        }
        let text = read_text(path)?;
        (
            text,
            SceneSource::File(path.to_path_buf()),
            path.display().to_string(),
        )
    };
    from_str(&text, &display, source, overrides)
}

/// A text file's contents; bytes that are not UTF-8 are bad input (a TOML syntax error naming
/// the offset), not a failure to read.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    String::from_utf8(bytes).map_err(|e| Error::Syntax {
        source_name: path.display().to_string(),
        message: format!(
            "not UTF-8 text (byte {} is not): the file must be TOML, which is UTF-8",
            e.utf8_error().valid_up_to()
        ),
    })
}

/// Parses and validates scene text (`display` names it in messages).
pub fn from_str(
    text: &str,
    display: &str,
    source: SceneSource,
    overrides: &[String],
) -> Result<Scene> {
    let mut table: toml::Table = toml::from_str(text).map_err(|e| Error::Syntax {
        source_name: display.to_string(),
        message: syntax_message(&e, text),
    })?;
    for o in overrides {
        overrides::apply(&mut table, o)?;
    }
    check_finite(&toml::Value::Table(table.clone()), &mut Vec::new())?;
    let file: schema::SceneFile = deserialize(table.clone())?;
    let resolved = toml::to_string(&table).map_err(|e| Error::invalid("(scene)", e.to_string()))?;
    validate::validate(file, resolved, source)
}

/// Deserializes with the full key path of any error.
fn deserialize<T: serde::de::DeserializeOwned>(table: toml::Table) -> Result<T> {
    let value = toml::Value::Table(table);
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let msg = e.inner().to_string();
        translate_serde_error(if path == "." { "" } else { &path }, &msg)
    })
}

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Turns serde's messages into named-key errors.
fn translate_serde_error(path: &str, msg: &str) -> Error {
    let msg = overrides::first_line(msg);
    let ticked = |s: &str| -> Vec<String> {
        s.split('`')
            .skip(1)
            .step_by(2)
            .map(|x| x.to_string())
            .collect()
    };
    if let Some(rest) = msg.strip_prefix("unknown field ") {
        let names = ticked(rest);
        let key = names.first().cloned().unwrap_or_default();
        // serde_path_to_error stops the path at the table that holds the unknown key.
        let full = if path.ends_with(&key) {
            path.to_string()
        } else {
            join(path, &key)
        };
        let hint = if names.len() > 1 {
            format!("; allowed keys here: {}", names[1..].join(", "))
        } else {
            String::new()
        };
        return Error::UnknownKey { path: full, hint };
    }
    if let Some(rest) = msg.strip_prefix("missing field ") {
        let names = ticked(rest);
        return Error::MissingKey {
            path: join(path, names.first().map(String::as_str).unwrap_or("")),
            why: String::new(),
        };
    }
    if let Some(rest) = msg.strip_prefix("unknown variant ") {
        let names = ticked(rest);
        let got = names.first().cloned().unwrap_or_default();
        let allowed: Vec<String> = names[1.min(names.len())..]
            .iter()
            .map(|n| format!("\"{n}\""))
            .collect();
        return Error::invalid(
            path,
            format!("unknown name \"{got}\"; allowed: {}", allowed.join(", ")),
        );
    }
    // serde names Rust types; say what a scene author writes instead.
    let msg = msg
        .replace("expected i64", "expected a whole number")
        .replace("expected u64", "expected a whole number")
        .replace("expected f64", "expected a number")
        .replace("expected a sequence", "expected an array");
    Error::invalid(path, msg)
}

fn syntax_message(e: &toml::de::Error, text: &str) -> String {
    let m = overrides::first_line(e.message());
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format!("line {line}, column {col}: {m}")
        }
        None => m,
    }
}

/// Rejects NaN and infinities anywhere in the tree, naming the key.
fn check_finite(v: &toml::Value, path: &mut Vec<overrides::KeyPart>) -> Result<()> {
    use overrides::KeyPart;
    match v {
        toml::Value::Float(f) if !f.is_finite() => Err(Error::range(
            overrides::render(path),
            *f,
            "finite numbers only",
        )),
        toml::Value::Table(t) => {
            for (k, x) in t {
                path.push(KeyPart::Key(k.clone()));
                check_finite(x, path)?;
                path.pop();
            }
            Ok(())
        }
        toml::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(KeyPart::Index(i));
                check_finite(x, path)?;
                path.pop();
            }
            Ok(())
        }
        _ => Ok(()),
    }
}
