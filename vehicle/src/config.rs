//! `config/vehicle.toml`: the agent's identity, rates, world and core
//! parameters. Paths inside are relative to the file.
use crate::core::CoreParams;
use crate::dbw::bus::BusConfig;
use crate::dbw::driver::DriverParams;
use crate::planning::PlanningConfig;
use crate::sim::ecu::EcuParams;
use crate::sim::SimParams;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, ConfigError};

/// The vehicle agent's configuration.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleConfig {
    /// Runtime wiring.
    pub agent: AgentConfig,
    /// Which world to simulate.
    pub world: WorldConfig,
    /// Simulator parameters: ego vehicle, actors, sensors.
    pub sim: SimParams,
    /// Drive-by-wire over CAN.
    pub dbw: DbwConfig,
    /// Vehicle core parameters.
    pub core: CoreParams,
    /// Motion planning.
    pub planning: PlanningConfig,
    /// Camera video and cabin audio to the towers.
    pub media: crate::media::MediaConfig,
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
    /// Rate bounds of the open control keys, checked before decoding.
    pub rate_bounds: RateBounds,
}

/// Rate bounds of the control keys (`[agent.rate_bounds]`).
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateBounds {
    /// `tandem/v/<vid>/control/cmd`.
    pub command: crate::teleop::RateBound,
    /// `tandem/v/<vid>/control/grant`.
    pub grant: crate::teleop::RateBound,
}

/// Drive-by-wire over CAN (`[dbw]`).
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DbwConfig {
    /// Drive the simulated vehicle through driver → CAN → ECU emulator
    /// (else the actuator targets reach the simulated vehicle directly).
    pub enabled: bool,
    /// The Movebox CAN database, relative to this file.
    pub dbc: PathBuf,
    /// External bus the traffic is mirrored to and frames are accepted from
    /// (`in_process`: none).
    pub bus: BusConfig,
    /// The driver.
    pub driver: DriverParams,
    /// The simulated box.
    pub ecu_emulator: EcuParams,
}

/// The embedded simulated world.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldConfig {
    /// Default scenario file, relative to this file; other scenarios are
    /// looked up by name next to it.
    pub scenario: PathBuf,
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
        c.world.scenario = config::resolve_relative(path, &c.world.scenario);
        c.dbw.dbc = config::resolve_relative(path, &c.dbw.dbc);
        let field = |field: &str, message: String| ConfigError::Field {
            path: path.to_owned(),
            field: field.to_owned(),
            message,
        };
        tandem_common::keys::validate_id(&c.agent.id).map_err(|e| field("agent.id", e.to_string()))?;
        c.media.validate().map_err(|(f, m)| field(&f, m))?;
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
        if c.core.safe_stop_decel_mps2 <= 0.0 || c.core.safe_stop_decel_mps2 > c.sim.ego.actuators.max_decel_mps2 {
            return Err(field(
                "core.safe_stop_decel_mps2",
                "must be in (0, sim.ego.actuators.max_decel_mps2]".into(),
            ));
        }
        let st = &c.sim.ego.single_track;
        if !(st.cg_to_front_m > 0.0 && st.cg_to_front_m < c.sim.ego.wheelbase_m) {
            return Err(field(
                "sim.ego.single_track.cg_to_front_m",
                "must lie between the axles (0, sim.ego.wheelbase_m)".into(),
            ));
        }
        if !(st.blend_low_mps >= 0.0 && st.blend_low_mps < st.blend_high_mps) {
            return Err(field(
                "sim.ego.single_track.blend_low_mps",
                "must be below sim.ego.single_track.blend_high_mps".into(),
            ));
        }
        let sensors = &c.sim.sensors;
        for (name, hz) in [
            ("sim.sensors.lidar.rate_hz", sensors.lidar.rate_hz),
            ("sim.sensors.gnss.rate_hz", sensors.gnss.rate_hz),
            ("sim.sensors.imu.rate_hz", sensors.imu.rate_hz),
            ("sim.sensors.odometry.rate_hz", sensors.odometry.rate_hz),
            ("sim.sensors.detector.rate_hz", sensors.detector.rate_hz),
        ] {
            if !(hz > 0.0 && hz <= 10_000.0) {
                return Err(field(name, format!("{hz} is not in (0, 10000] Hz")));
            }
        }
        if sensors.lidar.beams == 0 || sensors.lidar.columns == 0 {
            return Err(field(
                "sim.sensors.lidar.beams",
                "beams and columns must be at least 1".into(),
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
        assert!(c.world.scenario.exists());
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
