//! The simulated world: the road from a Lanelet2 map, the ego vehicle,
//! static obstacles, pedestrians, cyclists and sensors, stepped with
//! explicit time through one I/O-free call, [`SimWorld::step`].
//!
//! The vehicle agent paces it to real time; headless harnesses call it as
//! fast as they can. Every random choice comes from the seed given to
//! [`SimWorld::new`], split into one independent stream per subsystem
//! (spawning, pedestrians, each sensor), so enabling a sensor does not change
//! how the pedestrians walk. Same seed, same run, bit for bit.
use crate::actors::{pedestrian, ActorClass, Cyclist, CyclistParams, ObjectTruth, Pedestrian, SocialForceParams};
use crate::collision::{CollisionEvent, CollisionMonitor, Footprint};
use crate::ego::{Ego, EgoParams, EgoState};
use crate::scenario::{ObstacleKind, PedestrianBehaviour, Range, Region, Scenario, SceneryKind, SceneryRow};
use crate::sensors::{
    Gnss, GnssDegradedZone, Imu, Lidar, LidarSink, LidarSweep, Odometry, SceneObject, SceneShape, SensorParams,
    SimulatedObjectDetector,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tandem_common::geometry::{wrap_angle, Polyline, Pose2, Vec2};
use tandem_common::lanelet2::{LaneletMap, MapError, RoadBoundaries};
use tandem_types::{ActuatorCommand, Object, SensorFrame, SensorSource, VehicleMotion};

/// Size of an obstacle kind, metres.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct Size {
    /// Length, metres.
    pub length_m: f64,
    /// Width, metres.
    pub width_m: f64,
    /// Height, metres.
    pub height_m: f64,
}

/// Default sizes per obstacle kind (`[sim.obstacle_sizes]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSizes {
    /// Parked car.
    pub parked_car: Size,
    /// Construction barrier.
    pub barrier: Size,
    /// Traffic cone (a disc of diameter `width_m`).
    pub cone: Size,
    /// Wall segment.
    pub wall: Size,
}

/// Everything the simulator needs besides the scenario (`[sim]` in
/// `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    /// Ego vehicle.
    pub ego: EgoParams,
    /// Pedestrian social force.
    pub pedestrians: SocialForceParams,
    /// Cyclists.
    pub cyclists: CyclistParams,
    /// Obstacle sizes.
    pub obstacle_sizes: ObstacleSizes,
    /// Sensors.
    pub sensors: SensorParams,
}

/// A world that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The map or route is unusable.
    #[error(transparent)]
    Map(#[from] MapError),
    /// The scenario asks for something the route cannot hold.
    #[error("scenario {scenario}: {what}")]
    Scenario {
        /// Scenario name.
        scenario: String,
        /// What is wrong.
        what: String,
    },
}

/// What one step produced: the sensors' data and the contacts that began.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Observations {
    /// What the simulated sensors produced.
    pub sensors: SensorFrame,
    /// Contacts that started in this step (ground truth, for evaluation).
    pub collisions: Vec<CollisionEvent>,
}

/// Independent seed for subsystem `stream` (SplitMix64 of the pair).
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn uniform(rng: &mut ChaCha8Rng, r: Range) -> f64 {
    if r[1] > r[0] {
        rng.gen_range(r[0]..=r[1])
    } else {
        r[0]
    }
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct SimWorld {
    params: SimParams,
    name: String,
    route: Vec<i64>,
    path: Polyline,
    boundaries: RoadBoundaries,
    goal_s_m: f64,
    timeout_s: f64,
    t_s: f64,
    ego: Ego,
    obstacles: Vec<ObjectTruth>,
    /// Static structure only the LiDAR sees (ids from [`SCENERY_ID0`]).
    scenery: Vec<SceneObject>,
    /// The obstacles as pedestrians feel them (static: built once).
    repellers: Vec<pedestrian::Repeller>,
    pedestrians: Vec<Pedestrian>,
    cyclists: Vec<Cyclist>,
    ped_rng: ChaCha8Rng,
    lidar: Option<Lidar>,
    /// Where the sweeps go of a LiDAR fired elsewhere (`None`: fired here).
    lidar_sink: Option<LidarSink>,
    gnss: Gnss,
    imu: Imu,
    odometry: Odometry,
    detector: SimulatedObjectDetector,
    monitor: CollisionMonitor,
}

/// Ids of scenery in the LiDAR's labels start here (never a truth object's).
pub const SCENERY_ID0: u32 = 500_000;

/// The scenery of `rows` along `path`, drawn from `rng`.
fn build_scenery(path: &Polyline, rows: &[SceneryRow], rng: &mut ChaCha8Rng) -> Vec<SceneObject> {
    /// Depth of a building block behind its face, and the alley after it.
    const DEPTH_M: f64 = 8.0;
    const ALLEY_M: f64 = 1.0;
    let len = path.length();
    let mut out = Vec::new();
    for r in rows {
        let side = if r.lateral_m >= 0.0 { 1.0 } else { -1.0 };
        let mut s = r.s_m[0];
        while s < r.s_m[1].min(len) {
            let step = uniform(rng, r.spacing_m);
            let height_m = uniform(rng, r.height_m);
            let id = SCENERY_ID0 + out.len() as u32;
            let shape = match r.kind {
                SceneryKind::Facade => {
                    let block = (step - ALLEY_M).min(r.s_m[1].min(len) - s);
                    let setback = r.setback_m.map_or(0.0, |b| uniform(rng, b));
                    let mid = (s + 0.5 * block).min(len);
                    SceneShape::Box {
                        pose: Pose2 {
                            p: path.frenet_to_xy(mid, r.lateral_m + side * (setback + 0.5 * DEPTH_M)),
                            yaw: path.heading_at(mid),
                        },
                        half_extents_m: [0.5 * block.max(0.5), 0.5 * DEPTH_M],
                        height_m,
                    }
                }
                SceneryKind::Pole | SceneryKind::Tree => {
                    let default = if r.kind == SceneryKind::Pole {
                        [0.12, 0.12]
                    } else {
                        [0.2, 0.4]
                    };
                    SceneShape::Cylinder {
                        pose: Pose2 {
                            p: path.frenet_to_xy(s, r.lateral_m),
                            yaw: 0.0,
                        },
                        radius_m: uniform(rng, r.radius_m.unwrap_or(default)),
                        height_m,
                    }
                }
            };
            out.push(SceneObject { id, shape });
            s += step;
        }
    }
    out
}

fn region_polygon(path: &Polyline, r: &Region) -> Vec<Vec2> {
    let n = ((r.s_m[1] - r.s_m[0]) / 1.0).ceil().max(1.0) as usize;
    let side = |lat: f64| -> Vec<Vec2> {
        (0..=n)
            .map(|i| path.frenet_to_xy(r.s_m[0] + (r.s_m[1] - r.s_m[0]) * i as f64 / n as f64, lat))
            .collect()
    };
    let mut poly = side(r.lateral_m[0]);
    poly.extend(side(r.lateral_m[1]).into_iter().rev());
    poly
}

impl SimWorld {
    /// Builds the world of `scenario` on `map` with `seed` (use the
    /// scenario's own seed for its reference runs).
    pub fn new(params: SimParams, scenario: &Scenario, map: &LaneletMap, seed: u64) -> Result<Self, SimError> {
        let (route, path) = map.route_or_longest(&scenario.route)?;
        let boundaries = match scenario.corridor {
            crate::scenario::Corridor::Road => map.road_boundaries(&route)?,
            crate::scenario::Corridor::Lane => map.lane_boundaries(&route)?,
        };
        let bad = |what: String| SimError::Scenario {
            scenario: scenario.name.clone(),
            what,
        };
        let len = path.length();
        let goal_s_m = scenario.goal.s_m.unwrap_or(len);
        if !(0.0..=len).contains(&scenario.ego.s_m) || !(scenario.ego.s_m..=len).contains(&goal_s_m) {
            return Err(bad(format!(
                "ego start {} m and goal {goal_s_m} m must lie on the {len:.1} m route, start first",
                scenario.ego.s_m
            )));
        }
        let mut spawn = ChaCha8Rng::seed_from_u64(stream_seed(seed, 1));
        let mut next_id = 1u32;
        let mut id = || {
            let i = next_id;
            next_id += 1;
            i
        };
        let heading = |s: f64| path.heading_at(s.clamp(0.0, len));
        let mut obstacles = Vec::new();
        for o in &scenario.obstacles {
            let d = match o.kind {
                ObstacleKind::ParkedCar => params.obstacle_sizes.parked_car,
                ObstacleKind::Barrier => params.obstacle_sizes.barrier,
                ObstacleKind::Cone => params.obstacle_sizes.cone,
                ObstacleKind::Wall => params.obstacle_sizes.wall,
            };
            let (l, w, h) = (
                o.length_m.unwrap_or(d.length_m),
                o.width_m.unwrap_or(d.width_m),
                o.height_m.unwrap_or(d.height_m),
            );
            for k in 0..o.count {
                let s = o.s_m + k as f64 * o.step_s_m;
                let lat = o.lateral_m + k as f64 * o.step_lateral_m;
                let footprint = if o.kind == ObstacleKind::Cone {
                    Footprint::Disc { radius_m: 0.5 * w }
                } else {
                    Footprint::Box {
                        half_length_m: 0.5 * l,
                        half_width_m: 0.5 * w,
                    }
                };
                obstacles.push(ObjectTruth {
                    id: id(),
                    class: o.kind.class(),
                    pose: Pose2 {
                        p: path.frenet_to_xy(s, lat),
                        yaw: wrap_angle(heading(s) + o.yaw_rad),
                    },
                    velocity: Vec2::default(),
                    footprint,
                    height_m: h,
                    uncertainty: None,
                });
            }
        }
        let mut pedestrians = Vec::new();
        for g in &scenario.pedestrians {
            for i in 0..g.count {
                // Every other pedestrian walks the other way when alternating.
                let (a, b) = if g.alternate_sides && i % 2 == 1 {
                    (g.goal, g.spawn)
                } else {
                    (g.spawn, g.goal)
                };
                let s0 = uniform(&mut spawn, a.s_m);
                let l0 = uniform(&mut spawn, a.lateral_m);
                let s1 = match g.max_goal_offset_s_m {
                    Some(o) => (s0 + uniform(&mut spawn, [-o, o])).clamp(b.s_m[0], b.s_m[1]),
                    None => uniform(&mut spawn, b.s_m),
                };
                let l1 = uniform(&mut spawn, b.lateral_m);
                let from = path.frenet_to_xy(s0, l0);
                // Drawn only when configured, so scenarios without pauses
                // keep their random streams.
                let pause = g.pause.map(|q| {
                    let lp = uniform(&mut spawn, q.lateral_m);
                    let f = if (l1 - l0).abs() > 1e-9 {
                        ((lp - l0) / (l1 - l0)).clamp(0.0, 1.0)
                    } else {
                        0.5
                    };
                    pedestrian::Pause {
                        at: path.frenet_to_xy(s0 + f * (s1 - s0), l0 + f * (l1 - l0)),
                        duration_s: uniform(&mut spawn, q.duration_s),
                        until_s: None,
                    }
                });
                pedestrians.push(Pedestrian {
                    id: id(),
                    position: from,
                    velocity: Vec2::default(),
                    goal: path.frenet_to_xy(s1, l1),
                    origin: from,
                    desired_speed_mps: uniform(&mut spawn, g.speed_mps),
                    start_time_s: uniform(&mut spawn, g.start_time_s),
                    repeat: g.behaviour == PedestrianBehaviour::Patrol,
                    phase: pedestrian::Phase::Waiting,
                    pause,
                });
            }
        }
        let mut cyclists = Vec::new();
        for g in &scenario.cyclists {
            for _ in 0..g.count {
                let s = uniform(&mut spawn, g.start_s_m);
                let v = uniform(&mut spawn, g.speed_mps);
                let t = uniform(&mut spawn, g.start_time_s);
                cyclists.push(Cyclist::new(id(), &params.cyclists, &path, s, g.lateral_m, v, t));
            }
        }
        let mut ped_params = params.pedestrians;
        if let Some(r) = scenario.pedestrians_react_to_vehicle {
            ped_params.react_to_vehicle = r;
        }
        if let Some(g) = scenario.pedestrians_gap_acceptance_s {
            ped_params.gap_acceptance_s = g;
        }
        let params = SimParams {
            pedestrians: ped_params,
            ..params
        };
        let start = Pose2 {
            p: path.frenet_to_xy(scenario.ego.s_m, scenario.ego.lateral_m),
            yaw: heading(scenario.ego.s_m),
        };
        let zones = scenario
            .gnss_degraded_zones
            .iter()
            .map(|z| GnssDegradedZone {
                polygon: region_polygon(
                    &path,
                    &Region {
                        s_m: z.s_m,
                        lateral_m: z.lateral_m,
                    },
                ),
                multipath_bias_m: z.multipath_bias_m,
                outage: z.outage,
            })
            .collect();
        // A stream of its own: scenery leaves every other draw as it was.
        let scenery = build_scenery(
            &path,
            &scenario.scenery,
            &mut ChaCha8Rng::seed_from_u64(stream_seed(seed, 8)),
        );
        let s = &params.sensors;
        Ok(Self {
            scenery,
            name: scenario.name.clone(),
            route,
            boundaries,
            goal_s_m,
            timeout_s: scenario.timeout_s,
            t_s: 0.0,
            ego: Ego::new(params.ego, start, scenario.ego.speed_mps),
            repellers: obstacles
                .iter()
                .map(|o| pedestrian::Repeller {
                    pose: o.pose,
                    footprint: o.footprint,
                })
                .collect(),
            obstacles,
            pedestrians,
            cyclists,
            ped_rng: ChaCha8Rng::seed_from_u64(stream_seed(seed, 2)),
            lidar: s.lidar.enabled.then(|| Lidar::new(s.lidar, stream_seed(seed, 3), 0.0)),
            lidar_sink: None,
            gnss: Gnss::new(s.gnss, zones, stream_seed(seed, 4), 0.0),
            imu: Imu::new(s.imu, stream_seed(seed, 5), 0.0),
            odometry: Odometry::new(s.odometry, stream_seed(seed, 6), 0.0),
            detector: SimulatedObjectDetector::new(s.detector, s.lidar, stream_seed(seed, 7), 0.0),
            monitor: CollisionMonitor::default(),
            path,
            params,
        })
    }

    /// Scenario name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Simulation time, seconds.
    pub fn t_s(&self) -> f64 {
        self.t_s
    }

    /// Whether the scenario's time-out has passed.
    pub fn timed_out(&self) -> bool {
        self.t_s >= self.timeout_s
    }

    /// Lanelet ids of the route.
    pub fn route(&self) -> &[i64] {
        &self.route
    }

    /// Reference path along the whole route.
    pub fn path(&self) -> &Polyline {
        &self.path
    }

    /// Reference path from the start of the route to the goal.
    pub fn path_to_goal(&self) -> Polyline {
        self.path.truncated(self.goal_s_m)
    }

    /// Arc length of the goal on [`path`](Self::path), metres.
    pub fn goal_s_m(&self) -> f64 {
        self.goal_s_m
    }

    /// The planner's bounds along the route: the road's edges, or the
    /// route lane's (the scenario's `corridor`).
    pub fn boundaries(&self) -> &RoadBoundaries {
        &self.boundaries
    }

    /// Parameters in use.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Ego ground truth.
    pub fn ego(&self) -> &EgoState {
        self.ego.state()
    }

    /// Ego footprint and the pose of its centre.
    pub fn ego_footprint(&self) -> (Pose2, Footprint) {
        let e = self.ego.params();
        let s = self.ego.state();
        let off = e.body_centre_offset_m();
        (
            Pose2 {
                p: s.pose.p.plus(Vec2::new(s.pose.yaw.cos(), s.pose.yaw.sin()).scale(off)),
                yaw: s.pose.yaw,
            },
            Footprint::Box {
                half_length_m: 0.5 * e.length_m,
                half_width_m: 0.5 * e.width_m,
            },
        )
    }

    /// The static structure only the LiDAR sees (facades, poles, trees).
    pub fn scenery(&self) -> &[SceneObject] {
        &self.scenery
    }

    /// Ground truth of every object: static obstacles, then pedestrians,
    /// then cyclists, in id order within each.
    pub fn objects(&self) -> Vec<ObjectTruth> {
        let p = &self.params;
        let mut out = self.obstacles.clone();
        out.extend(self.pedestrians.iter().map(|q| ObjectTruth {
            id: q.id,
            class: ActorClass::Pedestrian,
            pose: Pose2 {
                p: q.position,
                yaw: q.heading(),
            },
            velocity: q.velocity,
            footprint: Footprint::Disc {
                radius_m: p.pedestrians.radius_m,
            },
            height_m: p.pedestrians.height_m,
            uncertainty: None,
        }));
        out.extend(self.cyclists.iter().map(|c| ObjectTruth {
            id: c.id,
            class: ActorClass::Cyclist,
            pose: c.centre(&p.cyclists),
            velocity: c.velocity(),
            footprint: Footprint::Box {
                half_length_m: 0.5 * p.cyclists.length_m,
                half_width_m: 0.5 * p.cyclists.width_m,
            },
            height_m: p.cyclists.height_m,
            uncertainty: None,
        }));
        out
    }

    /// Pedestrians (with their goals and phases).
    pub fn pedestrians(&self) -> &[Pedestrian] {
        &self.pedestrians
    }

    /// Collision events and minimum distances so far.
    pub fn monitor(&self) -> &CollisionMonitor {
        &self.monitor
    }

    /// Hands the LiDAR over to be fired elsewhere (`None` when it is
    /// disabled or already handed over). From now on each step puts a
    /// [`LidarSweep`] into `sink` instead of ray casting, and the frames
    /// carry no scans: the agent fires the sweeps on its perception thread,
    /// off the physics loop ([`Lidar::fire_sweep`]).
    pub fn defer_lidar(&mut self, sink: LidarSink) -> Option<Lidar> {
        let lidar = self.lidar.take()?;
        self.lidar_sink = Some(sink);
        Some(lidar)
    }

    /// Advances the world by `dt_s` with the ego's actuator targets `cmd`
    /// and returns what the sensors saw.
    pub fn step(&mut self, dt_s: f64, cmd: ActuatorCommand) -> Observations {
        let ego0 = self.ego.state().pose;
        self.ego.step(dt_s, cmd);
        self.advance(dt_s, ego0)
    }

    /// Advances the world by `dt_s` around an ego whose motion is measured
    /// elsewhere (`ego`: a real car behind a bus, the world simulating only
    /// what is around it) and returns what the sensors saw.
    pub fn step_measured(&mut self, dt_s: f64, ego: EgoState) -> Observations {
        let ego0 = self.ego.state().pose;
        self.ego.follow(ego);
        self.advance(dt_s, ego0)
    }

    /// Everything but the ego's own motion, after it moved from `ego0`.
    fn advance(&mut self, dt_s: f64, ego0: Pose2) -> Observations {
        let t0 = self.t_s;
        let (ego_pose, ego_fp) = self.ego_footprint();
        let e = self.ego.state();
        let (c, sn) = (e.pose.yaw.cos(), e.pose.yaw.sin());
        let vehicle = pedestrian::Vehicle {
            body: pedestrian::Repeller {
                pose: ego_pose,
                footprint: ego_fp,
            },
            velocity: Vec2::new(
                e.speed_mps * c - e.lateral_speed_mps * sn,
                e.speed_mps * sn + e.lateral_speed_mps * c,
            ),
        };
        pedestrian::step(
            &mut self.pedestrians,
            &self.repellers,
            Some(vehicle),
            &self.params.pedestrians,
            t0,
            dt_s,
            &mut self.ped_rng,
        );
        for c in &mut self.cyclists {
            c.step(&self.params.cyclists, &self.path, t0, dt_s);
        }
        self.t_s = t0 + dt_s;
        let t = self.t_s;
        let objects = self.objects();
        let ego = *self.ego.state();
        let before = self.monitor.events().len();
        let yaw = ego.pose.yaw;
        let ego_velocity = Vec2::new(
            ego.speed_mps * yaw.cos() - ego.lateral_speed_mps * yaw.sin(),
            ego.speed_mps * yaw.sin() + ego.lateral_speed_mps * yaw.cos(),
        );
        self.monitor.update(t, ego_pose, &ego_fp, ego_velocity, &objects);
        let collisions = self.monitor.events()[before..].to_vec();
        let scene = || {
            objects
                .iter()
                .map(scene_object)
                .chain(self.scenery.iter().copied())
                .collect::<Vec<SceneObject>>()
        };
        let lidar = match (&mut self.lidar, &self.lidar_sink) {
            (Some(l), _) => l.fire(t0, t, ego0, ego.pose, &scene()),
            (None, Some(sink)) => {
                sink.put(LidarSweep {
                    t0_s: t0,
                    t1_s: t,
                    ego0,
                    ego1: ego.pose,
                    scene: scene(),
                });
                Vec::new()
            }
            (None, None) => Vec::new(),
        };
        Observations {
            sensors: SensorFrame {
                t_s: t,
                lidar,
                gnss: self.gnss.sample(t, ego.pose),
                imu: self.imu.sample(t, &ego),
                odometry: self.odometry.sample(t, &ego),
                detections: self.detector.sample(t, ego.pose, &objects),
            },
            collisions,
        }
    }
}

/// The LiDAR's view of an object.
pub fn scene_object(o: &ObjectTruth) -> SceneObject {
    let shape = match o.footprint {
        Footprint::Disc { radius_m } => SceneShape::Cylinder {
            pose: o.pose,
            radius_m,
            height_m: o.height_m,
        },
        Footprint::Box {
            half_length_m,
            half_width_m,
        } => SceneShape::Box {
            pose: o.pose,
            half_extents_m: [half_length_m, half_width_m],
            height_m: o.height_m,
        },
    };
    SceneObject { id: o.id, shape }
}

/// The simulated world as the vehicle's sensor source: it moves its ego by
/// the actuator targets (or follows a measured motion) and returns the
/// simulated sensors' data; it alone knows the ground truth.
impl SensorSource for SimWorld {
    fn sense(&mut self, dt_s: f64, motion: VehicleMotion) -> SensorFrame {
        match motion {
            VehicleMotion::Actuate(cmd) => self.step(dt_s, cmd).sensors,
            VehicleMotion::Measured(ego) => self.step_measured(dt_s, ego).sensors,
        }
    }

    fn simulated_ego(&self) -> Option<EgoState> {
        Some(*self.ego())
    }

    fn truth_objects(&self) -> Option<Vec<Object>> {
        Some(self.objects())
    }

    fn name(&self) -> String {
        "sim".into()
    }
}
