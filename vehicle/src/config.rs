//! `config/vehicle.toml`: the agent's identity, rates, world and core
//! parameters. Paths inside are relative to the file.
use crate::core::CoreParams;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, ConfigError};

/// The vehicle agent's configuration.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Runtime wiring.
    pub agent: AgentConfig,
    /// The simulated world.
    pub world: WorldConfig,
    /// Vehicle core parameters.
    pub core: CoreParams,
}

/// Runtime wiring.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentConfig {
    /// Vehicle id, one key chunk of `[A-Za-z0-9_-]`.
    pub id: String,
    /// Zenoh JSON5 configuration, relative to this file.
    pub zenoh_config: PathBuf,
    /// Physics and control rate, Hz.
    pub physics_hz: f64,
    /// State publication rate, Hz.
    pub state_hz: f64,
    /// Diagnostics publication rate, Hz.
    pub diag_hz: f64,
}

/// The embedded simulated world.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Lanelet2 OSM map, relative to this file.
    pub map: PathBuf,
    /// Lanelet ids of the route in driving order; empty: the longest chain.
    #[serde(default)]
    pub route: Vec<i64>,
    /// Projection origin latitude for lat/lon maps, degrees (default: first node).
    pub origin_lat_deg: Option<f64>,
    /// Projection origin longitude for lat/lon maps, degrees.
    pub origin_lon_deg: Option<f64>,
}

impl VehicleConfig {
    /// Loads `path` with `--set` overrides and resolves relative paths.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut c: VehicleConfig = config::load(path, overrides)?;
        c.agent.zenoh_config = config::resolve_relative(path, &c.agent.zenoh_config);
        c.world.map = config::resolve_relative(path, &c.world.map);
        let field = |field: &str, message: String| ConfigError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        tandem_common::keys::validate_id(&c.agent.id).map_err(|e| field("agent.id", e.to_string()))?;
        for (name, hz) in [
            ("agent.physics_hz", c.agent.physics_hz),
            ("agent.state_hz", c.agent.state_hz),
            ("agent.diag_hz", c.agent.diag_hz),
        ] {
            if !(hz > 0.0 && hz <= 1000.0) {
                return Err(field(name, format!("{hz} is not in (0, 1000] Hz")));
            }
        }
        let d = &c.core.deadman;
        if d.degrade_after_ms >= d.deadman_ms {
            return Err(field(
                "core.deadman.degrade_after_ms",
                "must be below core.deadman.deadman_ms".into(),
            ));
        }
        if c.core.safe_stop_decel_mps2 <= 0.0 || c.core.safe_stop_decel_mps2 > c.core.vehicle.max_decel_mps2 {
            return Err(field(
                "core.safe_stop_decel_mps2",
                "must be in (0, core.vehicle.max_decel_mps2]".into(),
            ));
        }
        if c.world.origin_lat_deg.is_some() != c.world.origin_lon_deg.is_some() {
            return Err(field(
                "world.origin_lat_deg",
                "set both origin_lat_deg and origin_lon_deg, or neither".into(),
            ));
        }
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/vehicle.toml")
    }

    #[test]
    fn shipped_config_loads() {
        let c = VehicleConfig::load(&shipped(), &[]).unwrap();
        assert_eq!(c.core.deadman.deadman_ms, 500);
        assert_eq!(c.core.deadman.degrade_after_ms, 150);
        assert!(c.world.map.exists());
    }

    #[test]
    fn override_and_validation_name_the_field() {
        let c = VehicleConfig::load(&shipped(), &["core.deadman.deadman_ms=800".into()]).unwrap();
        assert_eq!(c.core.deadman.deadman_ms, 800);
        let e = VehicleConfig::load(&shipped(), &["core.deadman.deadman_ms=100".into()]).unwrap_err();
        assert!(e.to_string().contains("core.deadman.degrade_after_ms"), "{e}");
        let e = VehicleConfig::load(&shipped(), &["agent.id=a/b".into()]).unwrap_err();
        assert!(
            e.to_string().contains("agent.id") && e.to_string().contains("vehicle.toml"),
            "{e}"
        );
    }
}
