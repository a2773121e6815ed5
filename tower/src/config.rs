//! `config/tower.toml`: the station's identity, rates and input sources.
//! Paths inside are relative to the file.
use crate::input::keyboard::KeyboardParams;
use crate::input::virtual_operator::VirtualOperatorParams;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, ConfigError};

/// The tower station's configuration.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TowerConfig {
    /// Runtime wiring.
    pub station: StationConfig,
    /// The simulated human driver.
    pub virtual_operator: VirtualOperatorConfig,
    /// Keyboard driving.
    pub keyboard: KeyboardParams,
    /// Vehicle video and audio.
    pub media: crate::media::MediaConfig,
}

/// Runtime wiring.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationConfig {
    /// Tower id, one key chunk of `[A-Za-z0-9_-]`.
    pub id: String,
    /// Zenoh JSON5 configuration, relative to this file.
    pub zenoh_config: PathBuf,
    /// Drive command rate, Hz.
    pub command_hz: f64,
    /// Status line and round-trip probe rate, Hz.
    pub status_hz: f64,
    /// Timeout of a grant request, ms.
    pub grant_timeout_ms: u64,
    /// Pause between refused grant requests, ms.
    pub grant_retry_ms: u64,
    /// Ask for control again on our own when the vehicle fell back to SafeStop
    /// while we held the grant (after a link outage). Unattended sources only.
    pub auto_reacquire: bool,
    /// Stop sending commands while the vehicle's newest state is older than
    /// this (a dead downlink: the operator would drive blind), ms.
    pub max_state_age_ms: u64,
    /// Control counts as lost when the vehicle has applied none of the
    /// commands sent this long ago (token no longer accepted), ms.
    pub commands_lost_after_ms: u64,
    /// At start-up, wait this long for another tower alive under the same
    /// id, or named by the vehicle as its grant holder, to leave (a killed
    /// one stays alive for a Zenoh lease and holds the grant until it
    /// lapses), then refuse to run, ms.
    pub duplicate_id_wait_ms: u64,
}

/// The virtual operator's route and driving style.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualOperatorConfig {
    /// Lanelet2 map the operator knows, relative to this file.
    pub map: PathBuf,
    /// Lanelet ids of the route; empty: the longest chain.
    #[serde(default)]
    pub route: Vec<i64>,
    /// Driving parameters.
    #[serde(flatten)]
    pub params: VirtualOperatorParams,
}

impl TowerConfig {
    /// Loads `path` with `--set` overrides and resolves relative paths.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut c: TowerConfig = config::load(path, overrides)?;
        c.station.zenoh_config = config::resolve_relative(path, &c.station.zenoh_config);
        c.virtual_operator.map = config::resolve_relative(path, &c.virtual_operator.map);
        let field = |field: &str, message: String| ConfigError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        tandem_common::keys::validate_id(&c.station.id).map_err(|e| field("station.id", e.to_string()))?;
        for (name, hz) in [
            ("station.command_hz", c.station.command_hz),
            ("station.status_hz", c.station.status_hz),
        ] {
            if !(hz > 0.0 && hz <= 1000.0) {
                return Err(field(name, format!("{hz} is not in (0, 1000] Hz")));
            }
        }
        c.media.validate().map_err(|(f, m)| field(&f, m))?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_config_loads() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/tower.toml");
        let c = TowerConfig::load(&p, &[]).unwrap();
        assert_eq!(c.station.command_hz, 50.0);
        assert!(c.virtual_operator.map.exists());
        let e = TowerConfig::load(&p, &["station.command_hz=0".into()]).unwrap_err();
        assert!(e.to_string().contains("station.command_hz"), "{e}");
    }
}
