//! Loads the simulated world the agent runs on: the configured (or chosen)
//! scenario, its Lanelet2 map, and the [`SimWorld`] built from them.
use crate::config::WorldConfig;
use crate::sim::Scenario;
use crate::sim::{SimError, SimParams, SimWorld};
use std::path::{Path, PathBuf};
use tandem_common::config::ConfigError;
use tandem_common::lanelet2::{GeoOrigin, LaneletMap, MapError};

/// A world that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// The scenario file is unreadable or invalid.
    #[error(transparent)]
    Scenario(#[from] ConfigError),
    /// The scenario's map is unreadable or invalid.
    #[error("{scenario}: {source}")]
    Map {
        /// Scenario file naming the map.
        scenario: PathBuf,
        /// What is wrong with the map.
        source: MapError,
    },
    /// The scenario does not fit its map.
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// Choices on top of the configuration (from the command line).
#[derive(Debug, Clone, Default)]
pub struct WorldOptions {
    /// Scenario name in `config/scenarios/` or a path to a scenario file.
    pub scenario: Option<String>,
    /// Number of pedestrians of the scenario's first group.
    pub pedestrians: Option<usize>,
    /// Simulation seed (default: the scenario's).
    pub seed: Option<u64>,
    /// `--set` style overrides of scenario fields.
    pub overrides: Vec<String>,
}

/// A loaded world.
#[derive(Debug, Clone)]
pub struct World {
    /// The scenario as run.
    pub scenario: Scenario,
    /// Its map.
    pub map: LaneletMap,
    /// The simulated world, at time zero.
    pub sim: SimWorld,
    /// Seed in use.
    pub seed: u64,
}

/// The scenario file for `choice`: a path if it looks like one, else a name
/// next to the configured scenario.
pub fn scenario_path(cfg: &WorldConfig, choice: Option<&str>) -> PathBuf {
    match choice {
        None => cfg.scenario.clone(),
        Some(c) if c.contains('/') || c.ends_with(".toml") => PathBuf::from(c),
        Some(name) => cfg
            .scenario
            .parent()
            .unwrap_or(Path::new("."))
            .join(format!("{name}.toml")),
    }
}

impl World {
    /// Loads the scenario and map and builds the simulated world.
    pub fn load(cfg: &WorldConfig, params: SimParams, opts: &WorldOptions) -> Result<Self, WorldError> {
        let path = scenario_path(cfg, opts.scenario.as_deref());
        let mut scenario = Scenario::load(&path, &opts.overrides)?;
        if let Some(n) = opts.pedestrians {
            scenario = scenario.with_pedestrians(n);
        }
        let origin = match (cfg.origin_lat_deg, cfg.origin_lon_deg) {
            (Some(lat_deg), Some(lon_deg)) => Some(GeoOrigin { lat_deg, lon_deg }),
            _ => None,
        };
        let map = LaneletMap::load(&scenario.map, origin).map_err(|source| WorldError::Map {
            scenario: path.clone(),
            source,
        })?;
        let seed = opts.seed.unwrap_or(scenario.seed);
        let sim = SimWorld::new(params, &scenario, &map, seed)?;
        Ok(Self {
            scenario,
            map,
            sim,
            seed,
        })
    }
}
