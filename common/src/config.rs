//! Configuration files: TOML in `config/`, with `--set section.field=value`
//! command-line overrides applied before deserialisation.
//!
//! Every error names the file and, when it is about one field, the field's
//! dotted path.
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A configuration that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: cannot read: {source}")]
    Read {
        /// File path.
        path: PathBuf,
        /// Underlying error.
        source: std::io::Error,
    },
    /// The file is not valid TOML.
    #[error("{path}: invalid TOML: {message}")]
    Syntax {
        /// File path.
        path: PathBuf,
        /// Parser message, with line and column.
        message: String,
    },
    /// A field is missing, unknown, of the wrong type or out of range.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// File path.
        path: PathBuf,
        /// Dotted path of the field.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// A `--set` override is not of the form `a.b=value`.
    #[error("override {0:?}: expected section.field=value")]
    Override(String),
}

/// Loads `path` as TOML, applies `overrides` (`a.b.c=value`, value parsed as
/// TOML, else taken as a string) and deserialises it into `T`.
pub fn load<T: DeserializeOwned>(path: &Path, overrides: &[String]) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    from_str(&text, path, overrides)
}

/// Like [`load`] on text already read; `path` is only used in errors.
pub fn from_str<T: DeserializeOwned>(text: &str, path: &Path, overrides: &[String]) -> Result<T, ConfigError> {
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| ConfigError::Syntax {
        path: path.to_owned(),
        message: e.to_string().trim().to_owned(),
    })?;
    for o in overrides {
        apply_override(&mut table, o)?;
    }
    serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| ConfigError::Field {
        path: path.to_owned(),
        field: e.path().to_string(),
        message: e.inner().to_string(),
    })
}

fn apply_override(table: &mut toml::Table, o: &str) -> Result<(), ConfigError> {
    let (key, raw) = o.split_once('=').ok_or_else(|| ConfigError::Override(o.to_owned()))?;
    let parts: Vec<&str> = key.trim().split('.').collect();
    if parts.iter().any(|p| p.is_empty()) {
        return Err(ConfigError::Override(o.to_owned()));
    }
    let value = parse_value(raw.trim());
    let mut cur = table;
    for p in &parts[..parts.len() - 1] {
        let entry = cur
            .entry(p.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        cur = entry
            .as_table_mut()
            .ok_or_else(|| ConfigError::Override(o.to_owned()))?;
    }
    cur.insert(parts[parts.len() - 1].to_owned(), value);
    Ok(())
}

fn parse_value(raw: &str) -> toml::Value {
    let doc = format!("v = {raw}");
    match doc.parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_owned())),
        Err(_) => toml::Value::String(raw.to_owned()),
    }
}

/// Resolves a path from a config file relative to the file's directory.
pub fn resolve_relative(config_file: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_owned()
    } else {
        config_file.parent().map(|d| d.join(p)).unwrap_or_else(|| p.to_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Teleop {
        deadman_ms: u32,
        name: String,
    }
    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        teleop: Teleop,
    }

    const TEXT: &str = "[teleop]\ndeadman_ms = 500\nname = \"a\"\n";

    #[test]
    fn loads_and_overrides() {
        let c: Cfg = from_str(
            TEXT,
            Path::new("x.toml"),
            &["teleop.deadman_ms=600".into(), "teleop.name=rct".into()],
        )
        .unwrap();
        assert_eq!(c.teleop.deadman_ms, 600);
        assert_eq!(c.teleop.name, "rct");
    }

    #[test]
    fn wrong_type_names_file_and_field() {
        let err = from_str::<Cfg>(
            TEXT,
            Path::new("cfg/vehicle.toml"),
            &["teleop.deadman_ms=\"slow\"".into()],
        )
        .unwrap_err();
        let s = err.to_string();
        assert!(s.contains("cfg/vehicle.toml") && s.contains("teleop.deadman_ms"), "{s}");
    }

    #[test]
    fn unknown_field_is_named() {
        let err = from_str::<Cfg>(
            "[teleop]\ndeadman_ms = 1\nname = \"a\"\ntypo = 3\n",
            Path::new("v.toml"),
            &[],
        )
        .unwrap_err();
        assert!(err.to_string().contains("typo"), "{err}");
    }

    #[test]
    fn syntax_error_names_file() {
        let err = from_str::<Cfg>("[teleop\n", Path::new("bad.toml"), &[]).unwrap_err();
        assert!(matches!(err, ConfigError::Syntax { .. }));
        assert!(err.to_string().contains("bad.toml"));
    }

    #[test]
    fn bad_override_is_rejected() {
        assert!(matches!(
            from_str::<Cfg>(TEXT, Path::new("v.toml"), &["nonsense".into()]),
            Err(ConfigError::Override(_))
        ));
    }
}
