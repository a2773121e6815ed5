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
        let route = if cfg.route.is_empty() {
            map.longest_route()
        } else {
            cfg.route.clone()
        };
        if route.is_empty() {
            return Err(MapError::Route(format!(
                "{}: no road lanelet to drive on",
                cfg.map.display()
            )));
        }
        let path = map.reference_path(&route)?;
        Ok(Self { map, route, path })
    }
}
