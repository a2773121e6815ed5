//! Scenarios: TOML files in `config/scenarios/` that say where the ego
//! drives and who else is there.
//!
//! Positions are given along the route in Frenet coordinates: `s_m` is the
//! arc length along the route's reference path, `lateral_m` the offset to
//! its left (negative: right). Ranges `[lo, hi]` are sampled uniformly with
//! the scenario's seed.
use crate::actors::ActorClass;
use std::path::{Path, PathBuf};
use tandem_common::config::{self, ConfigError};

/// A closed interval `[lo, hi]` sampled uniformly.
pub type Range = [f64; 2];

/// The planner's bounds along the route.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Corridor {
    /// The road: the route's lanes with their side-by-side neighbours
    /// (the opposing lane included).
    #[default]
    Road,
    /// The route's own lanes only.
    Lane,
}

/// A scenario file.
#[derive(Debug, Clone, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name (the file stem by convention).
    pub name: String,
    /// What the scenario tests.
    pub description: String,
    /// Lanelet2 map, relative to the scenario file.
    pub map: PathBuf,
    /// Lanelet ids of the route in driving order; empty: the longest chain.
    #[serde(default)]
    pub route: Vec<i64>,
    /// Seed of every random choice in the scenario and the sensors.
    pub seed: u64,
    /// Run time-out, seconds.
    pub timeout_s: f64,
    /// Reference speed along the route, m/s.
    pub reference_speed_mps: f64,
    /// Where the ego starts.
    pub ego: EgoStart,
    /// Where the ego should stop.
    pub goal: Goal,
    /// Whether pedestrians react to the vehicle (overrides the default of
    /// `[sim.pedestrians]`; default there: off, they do not yield).
    pub pedestrians_react_to_vehicle: Option<bool>,
    /// Gap acceptance of pedestrians about to set off, seconds (overrides
    /// `[sim.pedestrians] gap_acceptance_s`; default there: 0, off).
    pub pedestrians_gap_acceptance_s: Option<f64>,
    /// Where the planner may drive: the whole road (default) or only the
    /// route's own lane (crossing into the opposing lane is then an
    /// operator's call).
    #[serde(default)]
    pub corridor: Corridor,
    /// Static obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Pedestrian populations.
    #[serde(default)]
    pub pedestrians: Vec<PedestrianGroup>,
    /// Cyclist populations.
    #[serde(default)]
    pub cyclists: Vec<CyclistGroup>,
    /// Regions of degraded GNSS (near buildings).
    #[serde(default)]
    pub gnss_degraded_zones: Vec<GnssZone>,
    /// Static structure along the street that the LiDAR sees and the
    /// autonomy is not told about: facades, poles, trees (what NDT
    /// localizes against).
    #[serde(default)]
    pub scenery: Vec<SceneryRow>,
}

/// A region of degraded GNSS along the route: noisier fixes, more of them
/// lost (`[sim.sensors.gnss] degraded_*`), and optionally an urban canyon's
/// multipath offset or no fix at all.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GnssZone {
    /// Arc-length range, metres.
    pub s_m: Range,
    /// Lateral range, metres.
    pub lateral_m: Range,
    /// A constant offset of every fix inside, in a direction drawn per
    /// zone (reflections off facades), metres (default 0).
    #[serde(default)]
    pub multipath_bias_m: f64,
    /// No fix at all inside (default false).
    #[serde(default)]
    pub outage: bool,
}

/// Kind of a piece of scenery.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneryKind {
    /// Building blocks: boxes 8 m deep behind a street face, 1 m alleys
    /// between them.
    Facade,
    /// Street-light or sign poles: thin upright cylinders.
    Pole,
    /// Tree trunks and crowns as one upright cylinder.
    Tree,
}

/// A row of scenery along one side of the route.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneryRow {
    /// Kind.
    pub kind: SceneryKind,
    /// Stretch along the route, metres.
    pub s_m: Range,
    /// Lateral offset of the street face (facades) or of the axis (poles,
    /// trees), metres; its sign says the side (positive: left).
    pub lateral_m: f64,
    /// Distance from one element to the next along the route (a facade's
    /// block length plus its alley), metres.
    pub spacing_m: Range,
    /// Height, metres.
    pub height_m: Range,
    /// Facades: how far each block's face stands back from `lateral_m`,
    /// away from the road, metres (default none).
    #[serde(default)]
    pub setback_m: Option<Range>,
    /// Poles and trees: radius, metres.
    #[serde(default)]
    pub radius_m: Option<Range>,
}

/// Ego start along the route.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgoStart {
    /// Arc length of the rear axle, metres.
    pub s_m: f64,
    /// Lateral offset, metres.
    #[serde(default)]
    pub lateral_m: f64,
    /// Initial speed, m/s.
    #[serde(default)]
    pub speed_mps: f64,
}

/// Goal along the route.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Goal {
    /// Arc length of the goal, metres (default: the end of the route).
    pub s_m: Option<f64>,
}

/// Kind of a static obstacle; sizes default from `[sim.obstacle_sizes]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ObstacleKind {
    /// A parked car.
    ParkedCar,
    /// A construction-zone barrier.
    Barrier,
    /// A traffic cone.
    Cone,
    /// A wall or building face.
    Wall,
}

impl ObstacleKind {
    /// The detector class of this kind.
    pub fn class(self) -> ActorClass {
        match self {
            ObstacleKind::ParkedCar => ActorClass::Car,
            ObstacleKind::Barrier => ActorClass::Barrier,
            ObstacleKind::Cone => ActorClass::Cone,
            ObstacleKind::Wall => ActorClass::Wall,
        }
    }
}

/// One static obstacle, or a row of `count` equal ones.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Kind.
    pub kind: ObstacleKind,
    /// Arc length of the (first) centre, metres.
    pub s_m: f64,
    /// Lateral offset of the (first) centre, metres.
    pub lateral_m: f64,
    /// Yaw relative to the route heading, radians.
    #[serde(default)]
    pub yaw_rad: f64,
    /// Length along its heading, metres (default per kind).
    pub length_m: Option<f64>,
    /// Width, metres (default per kind).
    pub width_m: Option<f64>,
    /// Height, metres (default per kind).
    pub height_m: Option<f64>,
    /// Number in the row.
    #[serde(default = "one")]
    pub count: usize,
    /// Step along the route between members of the row, metres.
    #[serde(default)]
    pub step_s_m: f64,
    /// Lateral step between members of the row, metres.
    #[serde(default)]
    pub step_lateral_m: f64,
}

fn one() -> usize {
    1
}

/// A region along the route.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Arc-length range, metres.
    pub s_m: Range,
    /// Lateral range, metres.
    pub lateral_m: Range,
}

/// How a pedestrian population moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PedestrianBehaviour {
    /// Walk from the spawn point to a goal across the road, then stand.
    Cross,
    /// Walk back and forth between spawn point and goal.
    Patrol,
}

/// A pedestrian population.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PedestrianGroup {
    /// How many.
    pub count: usize,
    /// Behaviour.
    pub behaviour: PedestrianBehaviour,
    /// Spawn region.
    pub spawn: Region,
    /// Goal region.
    pub goal: Region,
    /// Keep each goal's arc length within this distance of the spawn's, metres
    /// (crossing roughly straight); absent: independent.
    pub max_goal_offset_s_m: Option<f64>,
    /// Desired walking speed range, m/s.
    pub speed_mps: Range,
    /// Start time range, seconds.
    pub start_time_s: Range,
    /// Every other pedestrian starts in the goal region and walks to the spawn region.
    #[serde(default)]
    pub alternate_sides: bool,
    /// A stop on the way: each pedestrian halts where its straight line
    /// from spawn to goal crosses `lateral_m`, for `duration_s`.
    pub pause: Option<PauseSpec>,
}

/// Where on its crossing a pedestrian stops, and for how long.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PauseSpec {
    /// Lateral offset of the stop, m (sampled).
    pub lateral_m: Range,
    /// How long it stands, s (sampled).
    pub duration_s: Range,
}

/// A cyclist population riding along the route.
#[derive(Debug, Clone, Copy, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CyclistGroup {
    /// How many.
    pub count: usize,
    /// Start arc-length range, metres.
    pub start_s_m: Range,
    /// Riding position: lateral offset from the route, metres.
    pub lateral_m: f64,
    /// Desired speed range, m/s.
    pub speed_mps: Range,
    /// Start time range, seconds.
    pub start_time_s: Range,
}

impl Scenario {
    /// Loads a scenario file with `--set` style overrides; the map path is
    /// resolved against the file. Errors name the file and the field.
    pub fn load(path: &Path, overrides: &[String]) -> Result<Self, ConfigError> {
        let mut s: Scenario = config::load(path, overrides)?;
        s.map = config::resolve_relative(path, &s.map);
        s.validate(path)?;
        Ok(s)
    }

    /// The scenario file `config/scenarios/<name>.toml` next to `vehicle_config`.
    pub fn path_for(vehicle_config: &Path, name: &str) -> PathBuf {
        let dir = vehicle_config.parent().unwrap_or(Path::new("."));
        dir.join("scenarios").join(format!("{name}.toml"))
    }

    /// Sets the number of pedestrians of the first group (the crossing
    /// experiment's N); other groups are dropped when `n` is given.
    pub fn with_pedestrians(mut self, n: usize) -> Self {
        self.pedestrians.truncate(1);
        if let Some(g) = self.pedestrians.first_mut() {
            g.count = n;
        }
        self
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let field = |field: String, message: &str| ConfigError::Field {
            path: path.to_owned(),
            field,
            message: message.to_owned(),
        };
        let range = |name: String, r: Range, min: f64| -> Result<(), ConfigError> {
            if !(r[0].is_finite() && r[1].is_finite() && r[0] <= r[1] && r[0] >= min) {
                return Err(field(name, &format!("must be [lo, hi] with {min} <= lo <= hi")));
            }
            Ok(())
        };
        if !(self.timeout_s > 0.0 && self.timeout_s.is_finite()) {
            return Err(field("timeout_s".into(), "must be positive"));
        }
        if !(self.reference_speed_mps > 0.0 && self.reference_speed_mps.is_finite()) {
            return Err(field("reference_speed_mps".into(), "must be positive"));
        }
        if self
            .pedestrians_gap_acceptance_s
            .is_some_and(|g| !(g >= 0.0 && g.is_finite()))
        {
            return Err(field(
                "pedestrians_gap_acceptance_s".into(),
                "must be 0 (off) or positive",
            ));
        }
        for (i, g) in self.pedestrians.iter().enumerate() {
            range(format!("pedestrians[{i}].speed_mps"), g.speed_mps, 0.1)?;
            range(format!("pedestrians[{i}].start_time_s"), g.start_time_s, 0.0)?;
            range(format!("pedestrians[{i}].spawn.s_m"), g.spawn.s_m, 0.0)?;
            range(format!("pedestrians[{i}].goal.s_m"), g.goal.s_m, 0.0)?;
            range(format!("pedestrians[{i}].spawn.lateral_m"), g.spawn.lateral_m, f64::MIN)?;
            range(format!("pedestrians[{i}].goal.lateral_m"), g.goal.lateral_m, f64::MIN)?;
            if let Some(q) = &g.pause {
                range(format!("pedestrians[{i}].pause.lateral_m"), q.lateral_m, f64::MIN)?;
                range(format!("pedestrians[{i}].pause.duration_s"), q.duration_s, 0.0)?;
            }
        }
        for (i, g) in self.cyclists.iter().enumerate() {
            range(format!("cyclists[{i}].speed_mps"), g.speed_mps, 0.1)?;
            range(format!("cyclists[{i}].start_time_s"), g.start_time_s, 0.0)?;
            range(format!("cyclists[{i}].start_s_m"), g.start_s_m, 0.0)?;
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            for (name, v) in [
                ("length_m", o.length_m),
                ("width_m", o.width_m),
                ("height_m", o.height_m),
            ] {
                if v.is_some_and(|v| !(v > 0.0 && v.is_finite())) {
                    return Err(field(format!("obstacles[{i}].{name}"), "must be positive"));
                }
            }
            if o.count == 0 {
                return Err(field(format!("obstacles[{i}].count"), "must be at least 1"));
            }
        }
        for (i, z) in self.gnss_degraded_zones.iter().enumerate() {
            range(format!("gnss_degraded_zones[{i}].s_m"), z.s_m, 0.0)?;
            if !(z.multipath_bias_m >= 0.0 && z.multipath_bias_m.is_finite()) {
                return Err(field(
                    format!("gnss_degraded_zones[{i}].multipath_bias_m"),
                    "must be 0 or positive",
                ));
            }
        }
        for (i, r) in self.scenery.iter().enumerate() {
            range(format!("scenery[{i}].s_m"), r.s_m, 0.0)?;
            range(format!("scenery[{i}].spacing_m"), r.spacing_m, 1.5)?;
            range(format!("scenery[{i}].height_m"), r.height_m, 0.1)?;
            if let Some(b) = r.setback_m {
                range(format!("scenery[{i}].setback_m"), b, 0.0)?;
            }
            if let Some(b) = r.radius_m {
                range(format!("scenery[{i}].radius_m"), b, 0.01)?;
            }
        }
        Ok(())
    }
}
