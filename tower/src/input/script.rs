//! A script of timed commands: one line per step, `t_s steering_rad accel_mps2`,
//! times relative to the grant, each value held until the next line.
//! `#` starts a comment. The last line's values are held to the end.
use super::{DriverInput, InputSource};
use std::path::Path;
use tandem_common::msg::VehicleState;

/// A script that could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ScriptError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// File path.
        path: String,
        /// Underlying error.
        source: std::io::Error,
    },
    /// A line is not `t_s steering_rad accel_mps2` with increasing times.
    #[error("{path}:{line}: {message}")]
    Line {
        /// File path.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

/// A timed command script.
#[derive(Debug, Clone)]
pub struct Script {
    steps: Vec<(f64, DriverInput)>,
    end_s: f64,
}

impl Script {
    /// Loads a script file.
    pub fn load(path: &Path) -> Result<Self, ScriptError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScriptError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Parses script text; `path` is only used in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, ScriptError> {
        let mut steps: Vec<(f64, DriverInput)> = Vec::new();
        let mut end_s = 0.0;
        for (i, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let err = |message: String| ScriptError::Line {
                path: path.to_owned(),
                line: i + 1,
                message,
            };
            if let Some(rest) = line.strip_prefix("end") {
                end_s = rest.trim().parse().map_err(|_| err("expected `end <t_s>`".into()))?;
                continue;
            }
            let vals: Vec<f64> = line
                .split_whitespace()
                .map(|v| v.parse::<f64>().map_err(|_| err(format!("{v:?} is not a number"))))
                .collect::<Result<_, _>>()?;
            let [t, steer, accel] = vals[..] else {
                return Err(err(format!(
                    "expected 3 values (t_s steering_rad accel_mps2), got {}",
                    vals.len()
                )));
            };
            if !(t.is_finite() && steer.is_finite() && accel.is_finite()) {
                return Err(err("values must be finite".into()));
            }
            if steps.last().is_some_and(|(pt, _)| t <= *pt) {
                return Err(err(format!("time {t} is not after the previous line")));
            }
            steps.push((
                t,
                DriverInput {
                    steering_rad: steer,
                    accel_mps2: accel,
                    ..Default::default()
                },
            ));
        }
        if steps.is_empty() {
            return Err(ScriptError::Line {
                path: path.to_owned(),
                line: 0,
                message: "no commands".into(),
            });
        }
        Ok(Self { steps, end_s })
    }
}

impl InputSource for Script {
    fn name(&self) -> &'static str {
        "script"
    }

    fn sample(&mut self, t_s: f64, _state: Option<&VehicleState>) -> DriverInput {
        self.steps
            .iter()
            .rev()
            .find(|(t, _)| *t <= t_s)
            .map(|(_, i)| *i)
            .unwrap_or_default()
    }

    fn finished(&self, t_s: f64) -> bool {
        self.end_s > 0.0 && t_s >= self.end_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn holds_each_step() {
        let mut s = Script::parse("# t steer accel\n0 0 1\n2.0 0.1 0 # turn\nend 5\n", "s").unwrap();
        assert_eq!(s.sample(1.0, None).accel_mps2, 1.0);
        assert_eq!(s.sample(2.5, None).steering_rad, 0.1);
        assert!(!s.finished(4.9) && s.finished(5.0));
    }

    #[test]
    fn errors_name_file_and_line() {
        let e = Script::parse("0 0 1\n1 x 0\n", "drive.txt").unwrap_err().to_string();
        assert!(e.starts_with("drive.txt:2:"), "{e}");
        assert!(Script::parse("1 0 0\n0.5 0 0\n", "s").is_err());
        assert!(Script::parse("1 0\n", "s").is_err());
        assert!(Script::parse("# nothing\n", "s").is_err());
    }
}
