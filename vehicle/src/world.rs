//! Builds the simulated world's reference path from the configured Lanelet2
//! map and route.
use crate::config::WorldConfig;
use tandem_common::geometry::Polyline;
use tandem_common::lanelet2::{GeoOrigin, LaneletMap, MapError};

/// A loaded map with the route to drive.
#[derive(Debug, Clone)]
pub struct World {
    /// The map.
    pub map: LaneletMap,
    /// Lanelet ids of the route.
    pub route: Vec<i64>,
    /// Reference path along the route.
    pub path: Polyline,
}

impl World {
    /// Loads the map and builds the route (the configured one, else the
    /// longest chain of road lanelets).
    pub fn load(cfg: &WorldConfig) -> Result<Self, MapError> {
        let origin = match (cfg.origin_lat_deg, cfg.origin_lon_deg) {
            (Some(lat_deg), Some(lon_deg)) => Some(GeoOrigin { lat_deg, lon_deg }),
            _ => None,
        };
        let map = LaneletMap::load(&cfg.map, origin)?;
        let (route, path) = map.route_or_longest(&cfg.route)?;
        Ok(Self { map, route, path })
    }
}
