//! Configuration files: TOML in `config/`, with `--set section.field=value`
//! command-line overrides applied before deserialisation.
//!
//! Every error names the file and, when it is about one field, the field's
//! dotted path.
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// Placeholder of a field that a configuration file defines once in another
/// section and its loader copies in (the serde default of skipped fields).
/// NaN, so a copy that was forgotten fails validation.
pub fn set_at_load() -> f64 {
    f64::NAN
}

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

/// Field checks of one loaded configuration file, in the order the caller
/// runs them; the first failure becomes the [`ConfigError::Field`].
///
/// Every comparison is written so that NaN fails it: a NaN limit would
/// otherwise disable the range check that uses it.
///
/// ```
/// # use tandem_common::config::Check;
/// # use std::path::Path;
/// let mut ck = Check::new(Path::new("vehicle.toml"));
/// ck.section("planning").positive("replan_hz", f64::NAN);
/// assert!(ck.finish().unwrap_err().to_string().contains("planning.replan_hz"));
/// ```
#[derive(Debug)]
pub struct Check {
    path: PathBuf,
    prefix: String,
    error: Option<ConfigError>,
}

impl Check {
    /// Checks of the file at `path` (named in the error).
    pub fn new(path: &Path) -> Self {
        Self {
            path: path.to_owned(),
            prefix: String::new(),
            error: None,
        }
    }

    /// Names the following fields relative to `prefix` (a dotted section, `""`
    /// for top-level names).
    pub fn section(&mut self, prefix: &str) -> &mut Self {
        self.prefix = prefix.to_owned();
        self
    }

    /// The dotted name of `field` in the current section.
    pub fn name(&self, field: &str) -> String {
        if self.prefix.is_empty() {
            field.to_owned()
        } else {
            format!("{}.{field}", self.prefix)
        }
    }

    /// Records a failure of `field` unless `ok`; only the first failure counts.
    pub fn require(&mut self, field: &str, ok: bool, message: impl FnOnce() -> String) -> &mut Self {
        if !ok && self.error.is_none() {
            self.error = Some(ConfigError::Field {
                path: self.path.clone(),
                field: self.name(field),
                message: message(),
            });
        }
        self
    }

    /// `value` is finite (any sign).
    pub fn finite(&mut self, field: &str, value: f64) -> &mut Self {
        self.require(field, value.is_finite(), || format!("{value} is not a finite number"))
    }

    /// `value` is finite and greater than zero.
    pub fn positive(&mut self, field: &str, value: f64) -> &mut Self {
        self.require(field, value.is_finite() && value > 0.0, || {
            format!("{value} must be finite and greater than 0")
        })
    }

    /// `value` is finite and not negative.
    pub fn non_negative(&mut self, field: &str, value: f64) -> &mut Self {
        self.require(field, value.is_finite() && value >= 0.0, || {
            format!("{value} must be finite and at least 0")
        })
    }

    /// `lo <= value <= hi`.
    pub fn within(&mut self, field: &str, value: f64, lo: f64, hi: f64) -> &mut Self {
        self.require(field, value >= lo && value <= hi, || {
            format!("{value} is not in [{lo}, {hi}]")
        })
    }

    /// `lo < value <= hi`.
    pub fn above_within(&mut self, field: &str, value: f64, lo: f64, hi: f64) -> &mut Self {
        self.require(field, value > lo && value <= hi, || {
            format!("{value} is not in ({lo}, {hi}]")
        })
    }

    /// `lo < value < hi`.
    pub fn strictly_within(&mut self, field: &str, value: f64, lo: f64, hi: f64) -> &mut Self {
        self.require(field, value > lo && value < hi, || {
            format!("{value} is not in ({lo}, {hi})")
        })
    }

    /// `value <= bound`, where `bound` is the value of the field named `bound_field`.
    pub fn at_most(&mut self, field: &str, value: f64, bound_field: &str, bound: f64) -> &mut Self {
        self.require(field, value <= bound, || {
            format!("{value} must not exceed {bound_field} ({bound})")
        })
    }

    /// `value < bound`, where `bound` is the value of the field named `bound_field`.
    pub fn below(&mut self, field: &str, value: f64, bound_field: &str, bound: f64) -> &mut Self {
        self.require(field, value < bound, || {
            format!("{value} must be below {bound_field} ({bound})")
        })
    }

    /// `value > bound`, where `bound` is the value of the field named `bound_field`.
    pub fn above(&mut self, field: &str, value: f64, bound_field: &str, bound: f64) -> &mut Self {
        self.require(field, value > bound, || {
            format!("{value} must be above {bound_field} ({bound})")
        })
    }

    /// [`positive`](Self::positive) for each `(field, value)`; see [`fields!`](crate::fields).
    pub fn all_positive(&mut self, fields: &[(&str, f64)]) -> &mut Self {
        for (f, v) in fields {
            self.positive(f, *v);
        }
        self
    }

    /// [`non_negative`](Self::non_negative) for each `(field, value)`.
    pub fn all_non_negative(&mut self, fields: &[(&str, f64)]) -> &mut Self {
        for (f, v) in fields {
            self.non_negative(f, *v);
        }
        self
    }

    /// [`within`](Self::within) for each `(field, value)`.
    pub fn all_within(&mut self, fields: &[(&str, f64)], lo: f64, hi: f64) -> &mut Self {
        for (f, v) in fields {
            self.within(f, *v, lo, hi);
        }
        self
    }

    /// The first failure, if any.
    pub fn finish(self) -> Result<(), ConfigError> {
        self.error.map_or(Ok(()), Err)
    }
}

/// `(name, value as f64)` pairs of fields of one struct, for the `all_*`
/// checks of [`Check`], so a field's name cannot drift from the value checked:
/// `fields!(limits; max_accel_mps2, max_decel_mps2)`.
#[macro_export]
macro_rules! fields {
    ($s:expr; $($f:ident),+ $(,)?) => {
        [$((stringify!($f), $s.$f as f64)),+]
    };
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

    fn failure(f: impl FnOnce(&mut Check)) -> Option<String> {
        let mut ck = Check::new(Path::new("cfg/v.toml"));
        ck.section("sec");
        f(&mut ck);
        ck.finish().err().map(|e| {
            let ConfigError::Field { field, .. } = &e else {
                panic!("not a field error: {e}")
            };
            assert!(e.to_string().contains("cfg/v.toml"), "{e}");
            field.clone()
        })
    }

    #[test]
    fn nan_fails_every_check() {
        let n = f64::NAN;
        assert_eq!(
            failure(|c| {
                c.finite("a", n);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.positive("a", n);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.non_negative("a", n);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.within("a", n, 0.0, 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.above_within("a", n, 0.0, 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.strictly_within("a", n, 0.0, 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.at_most("a", n, "b", 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.at_most("a", 0.5, "b", n);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.below("a", n, "b", 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.above("a", n, "b", 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
    }

    #[test]
    fn bounds_are_checked_at_their_edges() {
        assert_eq!(
            failure(|c| {
                c.positive("a", 0.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.positive("a", f64::INFINITY);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.positive("a", 1e-9);
            }),
            None
        );
        assert_eq!(
            failure(|c| {
                c.non_negative("a", 0.0);
            }),
            None
        );
        assert_eq!(
            failure(|c| {
                c.non_negative("a", -1e-9);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.within("a", 1.0, 0.0, 1.0);
            }),
            None
        );
        assert_eq!(
            failure(|c| {
                c.above_within("a", 0.0, 0.0, 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.strictly_within("a", 1.0, 0.0, 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.at_most("a", 1.0, "b", 1.0);
            }),
            None
        );
        assert_eq!(
            failure(|c| {
                c.below("a", 1.0, "b", 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
        assert_eq!(
            failure(|c| {
                c.above("a", 1.0, "b", 1.0);
            })
            .as_deref(),
            Some("sec.a")
        );
    }

    #[test]
    fn the_first_failure_is_reported_with_its_section() {
        struct L {
            x_m: f64,
            n: u32,
        }
        let l = L { x_m: 1.0, n: 0 };
        let got = failure(|c| {
            c.all_positive(&fields!(l; x_m, n));
            c.section("").positive("top", -1.0);
        });
        assert_eq!(got.as_deref(), Some("sec.n"));
        assert_eq!(
            failure(|c| {
                c.section("").positive("top", -1.0);
            })
            .as_deref(),
            Some("top")
        );
        let msg = {
            let mut ck = Check::new(Path::new("v.toml"));
            ck.section("s").at_most("a", 2.0, "t.b", 1.0);
            ck.finish().unwrap_err().to_string()
        };
        assert!(msg.contains("s.a") && msg.contains("t.b"), "{msg}");
    }
}
