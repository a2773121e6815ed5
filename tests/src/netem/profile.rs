//! Link profiles: `config/links/<name>.toml`, one [`DirectionParams`] per
//! direction (`up` = vehicle → tower, `down` = tower → vehicle), the
//! outages both share and those of one direction only.
use super::model::{parse_trace, trace_wait_quantile_ms, Direction, DirectionParams, Outage, Rate};
use anyhow::Context;
use std::path::{Path, PathBuf};

/// Every profile shipped in `config/links/`, in the degradation matrix's
/// order (`lan` first: it is the reference, not a case of the matrix).
pub const SHIPPED: [&str; 9] = [
    "lan",
    "5g-good",
    "5g-edge",
    "lte-driving",
    "congested",
    "handover",
    "outage",
    "uplink-outage",
    "downlink-outage",
];

/// A link profile.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkProfile {
    /// Name (the file stem by convention).
    pub name: String,
    /// What it emulates.
    pub description: String,
    /// Vehicle → tower.
    pub up: DirectionParams,
    /// Tower → vehicle.
    pub down: DirectionParams,
    /// Outages of the whole link.
    #[serde(default)]
    pub outages: Vec<Outage>,
    /// Outages of the uplink only (vehicle → tower: state, video, replies).
    #[serde(default)]
    pub up_outages: Vec<Outage>,
    /// Outages of the downlink only (tower → vehicle: commands, requests).
    #[serde(default)]
    pub down_outages: Vec<Outage>,
    #[serde(skip)]
    dir: PathBuf,
}

impl LinkProfile {
    /// Loads `config/links/<name>.toml` under `root`, or a path.
    pub fn load(root: &Path, name: &str) -> anyhow::Result<Self> {
        let path = if name.ends_with(".toml") {
            PathBuf::from(name)
        } else {
            root.join("config/links").join(format!("{name}.toml"))
        };
        let mut p: LinkProfile = tandem_common::config::load(&path, &[])?;
        p.dir = path.parent().unwrap_or(Path::new(".")).to_owned();
        Ok(p)
    }

    /// Where a trace file named in the profile is: `shared:<path>` is inside
    /// the shared reference data (`$TANDEM_SHARED_DATA`, else
    /// `../shared/data` next to the project), anything else is relative to
    /// the profile.
    pub fn trace_path(&self, file: &Path) -> PathBuf {
        match file.to_str().and_then(|f| f.strip_prefix("shared:")) {
            Some(rest) => std::env::var_os("TANDEM_SHARED_DATA")
                .map(PathBuf::from)
                .unwrap_or_else(|| crate::repo_root().join("../shared/data"))
                .join(rest),
            None => tandem_common::config::resolve_relative(&self.dir.join("x"), file),
        }
    }

    /// Every outage window `[start, end)` starting before `until_s`, of
    /// either direction or both, in time order, seconds after the link came up.
    pub fn outage_windows(&self, until_s: f64) -> Vec<[f64; 2]> {
        let mut w: Vec<[f64; 2]> = [&self.outages, &self.up_outages, &self.down_outages]
            .into_iter()
            .flatten()
            .flat_map(|o| o.windows(until_s))
            .collect();
        w.sort_by(|a, b| a[0].total_cmp(&b[0]));
        w
    }

    /// The trace files this profile needs that are absent.
    pub fn missing_traces(&self) -> Vec<PathBuf> {
        [&self.up, &self.down]
            .into_iter()
            .filter_map(|d| match &d.rate {
                Rate::Trace { file } => Some(self.trace_path(file)),
                _ => None,
            })
            .filter(|p| !p.is_file())
            .collect()
    }

    fn trace(&self, d: &DirectionParams) -> anyhow::Result<Vec<u64>> {
        match &d.rate {
            Rate::Trace { file } => {
                let f = self.trace_path(file);
                let text = std::fs::read_to_string(&f).with_context(|| format!("trace {}", f.display()))?;
                parse_trace(&text).map_err(|e| anyhow::anyhow!("{}: {e}", f.display()))
            }
            _ => Ok(Vec::new()),
        }
    }

    /// The target for the remote commands' one-way latency p99 over
    /// a case of `secs`, ms: the downlink's delay, its jitter bound (3σ)
    /// and 5 ms, plus on a trace the p99 wait for the trace's next delivery
    /// opportunity (the cellular scheduler's gaps are part of that link's
    /// delay: 52 ms in `ATT-LTE-driving.down`'s first 20 s).
    pub fn command_latency_target_ms(&self, secs: f64) -> anyhow::Result<f64> {
        let d = &self.down;
        let wait = trace_wait_quantile_ms(&self.trace(d)?, secs, 0.99);
        Ok(d.delay_ms + 3.0 * d.jitter_ms + 5.0 + wait)
    }

    /// The two direction models, seeded from `seed`.
    pub fn models(&self, seed: u64) -> anyhow::Result<(Direction, Direction)> {
        let up_outages = [self.outages.as_slice(), &self.up_outages].concat();
        let down_outages = [self.outages.as_slice(), &self.down_outages].concat();
        Ok((
            Direction::new(self.up.clone(), up_outages, self.trace(&self.up)?, seed),
            Direction::new(self.down.clone(), down_outages, self.trace(&self.down)?, seed ^ 0x5A5A),
        ))
    }
}
