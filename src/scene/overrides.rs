//! `--set KEY=VALUE` overrides applied to the parsed TOML tree before validation.
//!
//! KEY is a dotted path (`material.eta11`, `element.segment[0].duration`); VALUE is parsed as a
//! TOML value (`2000`, `[[1,0,0],[0,1,0]]`, `"newtonian"`); a bare word that is not TOML
//! (`newtonian`, as left by a shell that removed the quotes) is taken as a string.

use crate::error::{Error, Result};
use toml::Value;

/// One step of a key path.
#[derive(Debug, Clone, PartialEq)]
pub enum KeyPart {
    Key(String),
    Index(usize),
}

/// Splits `a.b[2].c` into its parts.
pub fn parse_key_path(path: &str) -> std::result::Result<Vec<KeyPart>, String> {
    let mut parts = Vec::new();
    for piece in path.split('.') {
        let (name, mut rest) = match piece.find('[') {
            Some(i) => (&piece[..i], &piece[i..]),
            None => (piece, ""),
        };
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(format!("`{path}` is not a key path (expected names separated by dots, e.g. material.eta11)"));
        }
        parts.push(KeyPart::Key(name.to_string()));
        while !rest.is_empty() {
            let close = rest
                .find(']')
                .ok_or_else(|| format!("`{path}`: unclosed `[`"))?;
            let idx: usize = rest[1..close]
                .parse()
                .map_err(|_| format!("`{path}`: `{}` is not an array index", &rest[1..close]))?;
            parts.push(KeyPart::Index(idx));
            rest = &rest[close + 1..];
            if !rest.is_empty() && !rest.starts_with('[') {
                return Err(format!("`{path}` is not a key path"));
            }
        }
    }
    Ok(parts)
}

/// Parses the VALUE of an override as TOML, or as a bare-word string.
pub fn parse_value(text: &str) -> std::result::Result<Value, String> {
    let doc = format!("v = {text}");
    match toml::from_str::<toml::Table>(&doc) {
        Ok(mut t) => Ok(t.remove("v").expect("key v was just parsed")),
        Err(e) => {
            let bare = !text.is_empty()
                && text
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-.+".contains(c));
            if bare {
                Ok(Value::String(text.to_string()))
            } else {
                Err(format!(
                    "`{text}` is not a TOML value: {}",
                    first_line(&e.to_string())
                ))
            }
        }
    }
}

/// Applies one `KEY=VALUE` override to the tree, creating missing tables on the way.
pub fn apply(root: &mut toml::Table, arg: &str) -> Result<()> {
    let err = |message: String| Error::Override {
        arg: arg.to_string(),
        message,
    };
    let (key, value) = arg
        .split_once('=')
        .ok_or_else(|| err("expected KEY=VALUE, e.g. material.eta11=2000".into()))?;
    let parts = parse_key_path(key.trim()).map_err(err)?;
    let value = parse_value(value.trim()).map_err(err)?;
    let mut node: &mut Value = {
        // Treat the root as a table value for uniform navigation.
        let KeyPart::Key(first) = &parts[0] else {
            unreachable!("a path starts with a name")
        };
        if parts.len() == 1 {
            root.insert(first.clone(), value);
            return Ok(());
        }
        root.entry(first.clone())
            .or_insert_with(|| Value::Table(toml::Table::new()))
    };
    for (i, part) in parts.iter().enumerate().skip(1) {
        let last = i == parts.len() - 1;
        match part {
            KeyPart::Key(name) => {
                let Value::Table(t) = node else {
                    return Err(err(format!("`{}` is not a table", render(&parts[..i]))));
                };
                if last {
                    t.insert(name.clone(), value);
                    return Ok(());
                }
                node = t
                    .entry(name.clone())
                    .or_insert_with(|| Value::Table(toml::Table::new()));
            }
            KeyPart::Index(idx) => {
                let Value::Array(a) = node else {
                    return Err(err(format!("`{}` is not an array", render(&parts[..i]))));
                };
                let len = a.len();
                let slot = a.get_mut(*idx).ok_or_else(|| {
                    err(format!(
                        "index {idx} is out of range: `{}` has {len} entries",
                        render(&parts[..i])
                    ))
                })?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                node = slot;
            }
        }
    }
    unreachable!("the loop returns at the last part")
}

/// Renders a key path as `a.b[0].c`.
pub fn render(parts: &[KeyPart]) -> String {
    let mut s = String::new();
    for p in parts {
        match p {
            KeyPart::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            KeyPart::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

pub(crate) fn first_line(s: &str) -> String {
    s.lines().next().unwrap_or("").trim().to_string()
}
