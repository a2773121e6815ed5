//! What the autonomy is fed: the objects it plans around and the ego state
//! it plans from and tracks with (`[autonomy]` in `config/vehicle.toml`).
//!
//! Objects come from
//! - the simulator's ground truth (`sim-truth`, an oracle: exact poses,
//!   velocities and footprints);
//! - the sensor source's object detector, tracked (`detector`: the
//!   detector's boxes through the multi-object tracker of
//!   `tandem-perception`, so objects have velocities and stable ids; on the
//!   simulated world the detector is the simulated one: noisy boxes with
//!   misses and false positives);
//! - the same detector untracked (`sim-detector`: every object stands still
//!   to the planner and its id lasts one frame);
//! - the LiDAR (`lidar`): each scan deskewed with the twist odometry and IMU
//!   measured, ground removed, clustered and shaped (`tandem-perception`),
//!   the clusters merged with the detector's boxes (which give the class)
//!   and tracked.
//!
//! The perceiving inputs ([`crate::perceiver`]) run inline in `observe`
//! (experiments: deterministic, simulated time) or on the perception thread
//! ([`crate::perception_thread`], the real-time agent).
//!
//! The ego state comes from the simulator's ground truth; `ndt-ekf`
//! (localization, [`crate::localize`]) is driven by `vehicle simulate` so
//! far, and refused here. The choice is logged at start and written into
//! every experiment report, and an oracle says so, so no figure measured on
//! it passes for the system's.
use crate::perceiver::{to_world, Perceiver, Percept};
pub use crate::perceiver::{FeedParams, TRACK_ID0};
use crate::perception_thread::PerceptionThread;
use tandem_common::geometry::{Pose2, Vec2};
use tandem_perception::deskew::TwistEstimator;
use tandem_types::{DetectionFrame, EgoState, Footprint, Object, SensorFrame, SensorSource};

/// Where the autonomy's objects come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectInput {
    /// The simulator's ground truth of every object (an oracle).
    SimTruth,
    /// The simulated object detector's latest frame, untracked (objects
    /// stand still; ids last one frame).
    SimDetector,
    /// The sensor source's detector through the multi-object tracker.
    Detector,
    /// LiDAR clusters through the multi-object tracker.
    Lidar,
}

/// Where the autonomy's ego state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EgoInput {
    /// The simulator's ground truth of the ego vehicle (an oracle).
    SimTruth,
    /// NDT scan matching against the map, fused with the twist by the EKF
    /// (`tandem-localization`, wired in [`crate::localize`]); so far driven
    /// by `vehicle simulate` only.
    NdtEkf,
}

/// `[autonomy]`: the autonomy's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct AutonomyInputs {
    /// Objects to plan around.
    pub objects: ObjectInput,
    /// Ego state to plan from and track with.
    pub ego: EgoInput,
}

impl Default for AutonomyInputs {
    fn default() -> Self {
        Self {
            objects: ObjectInput::SimTruth,
            ego: EgoInput::SimTruth,
        }
    }
}

impl ObjectInput {
    /// Configuration name.
    pub fn name(self) -> &'static str {
        match self {
            ObjectInput::SimTruth => "sim-truth",
            ObjectInput::SimDetector => "sim-detector",
            ObjectInput::Detector => "detector",
            ObjectInput::Lidar => "lidar",
        }
    }

    /// Whether this source reads the simulator's ground truth.
    pub fn is_oracle(self) -> bool {
        matches!(self, ObjectInput::SimTruth)
    }
}

impl EgoInput {
    /// Configuration name.
    pub fn name(self) -> &'static str {
        match self {
            EgoInput::SimTruth => "sim-truth",
            EgoInput::NdtEkf => "ndt-ekf",
        }
    }

    /// Whether this source reads the simulator's ground truth.
    pub fn is_oracle(self) -> bool {
        matches!(self, EgoInput::SimTruth)
    }
}

impl AutonomyInputs {
    /// Whether any input is an oracle.
    pub fn is_oracle(&self) -> bool {
        self.objects.is_oracle() || self.ego.is_oracle()
    }

    /// One line for logs and reports, e.g. `objects: sim-truth (ORACLE),
    /// ego: sim-truth (ORACLE)`.
    pub fn describe(&self) -> String {
        let tag = |oracle: bool| {
            if oracle {
                " (ORACLE: simulator ground truth)"
            } else {
                ""
            }
        };
        format!(
            "objects: {}{}, ego: {}{}",
            self.objects.name(),
            tag(self.objects.is_oracle()),
            self.ego.name(),
            tag(self.ego.is_oracle())
        )
    }
}

impl AutonomyInputs {
    /// Compact form for CSV columns: `objects=sim-truth(oracle);ego=sim-truth(oracle)`.
    pub fn tag(&self) -> String {
        let o = |oracle: bool| if oracle { "(oracle)" } else { "" };
        format!(
            "objects={}{};ego={}{}",
            self.objects.name(),
            o(self.objects.is_oracle()),
            self.ego.name(),
            o(self.ego.is_oracle())
        )
    }
}

/// An input the sensor source cannot give.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum InputError {
    /// A ground-truth input over a source without ground truth (real sensors).
    #[error("[autonomy] {input} = \"sim-truth\" needs the simulated world; the sensor source {source_name} has no ground truth")]
    NoGroundTruth {
        /// `objects` or `ego`.
        input: &'static str,
        /// The source's name.
        source_name: String,
    },
    /// The perception thread could not start.
    #[error("starting the perception thread: {0}")]
    Thread(String),
    /// An input this path does not run yet.
    #[error("[autonomy] ego = \"ndt-ekf\" is run by `vehicle simulate` only so far; the planner loop of `vehicle run` and `vehicle experiment` still takes \"sim-truth\"")]
    NotWired,
}

/// The autonomy's inputs over a sensor source: what it is fed, with what the
/// sensors last gave.
#[derive(Debug)]
pub struct InputFeed {
    inputs: AutonomyInputs,
    perception: Perception,
    /// The ego's twist from odometry and IMU, for the deskew.
    twist: TwistEstimator,
}

/// How the objects are made.
#[derive(Debug)]
enum Perception {
    /// Read from the source's ground truth.
    Oracle,
    /// The detector's latest frame as it is.
    Untracked(Option<DetectionFrame>),
    /// A perceiver in the caller's thread.
    Inline(Box<Perceiver>),
    /// A perceiver on the perception thread.
    Threaded(PerceptionThread),
}

/// Ids of detector objects start here, apart from the simulator's.
const DETECTION_ID0: u32 = 1_000_000;

impl ObjectInput {
    /// The sensor a tracked input perceives (`None`: not tracked).
    fn percept(self) -> Option<Percept> {
        match self {
            ObjectInput::Detector => Some(Percept::Detector),
            ObjectInput::Lidar => Some(Percept::Lidar),
            ObjectInput::SimTruth | ObjectInput::SimDetector => None,
        }
    }
}

impl InputFeed {
    /// The feed of `inputs` over `source`, perceiving in the caller's
    /// thread; refused when `source` cannot give one of them. `params`
    /// configure the `detector` and `lidar` inputs.
    pub fn new(inputs: AutonomyInputs, params: FeedParams, source: &dyn SensorSource) -> Result<Self, InputError> {
        Self::check(inputs, source)?;
        let perception = match (inputs.objects, inputs.objects.percept()) {
            (_, Some(from)) => Perception::Inline(Box::new(Perceiver::new(from, params))),
            (ObjectInput::SimDetector, None) => Perception::Untracked(None),
            _ => Perception::Oracle,
        };
        Ok(Self {
            inputs,
            perception,
            twist: TwistEstimator::default(),
        })
    }

    /// The feed of `inputs` over the simulated world `sim`, perceiving on a
    /// thread of its own; the LiDAR input takes the world's LiDAR there.
    pub fn threaded(
        inputs: AutonomyInputs,
        params: FeedParams,
        sim: &mut tandem_sim::SimWorld,
    ) -> Result<Self, InputError> {
        let mut feed = Self::new(inputs, params, &*sim)?;
        if let Some(from) = inputs.objects.percept() {
            let thread = PerceptionThread::spawn(Perceiver::new(from, params), from, Some(sim))
                .map_err(|e| InputError::Thread(e.to_string()))?;
            feed.perception = Perception::Threaded(thread);
        }
        Ok(feed)
    }

    /// The oracle feed (ground-truth objects and ego).
    pub fn truth(source: &dyn SensorSource) -> Result<Self, InputError> {
        let inputs = AutonomyInputs::default();
        Self::check(inputs, source)?;
        Ok(Self {
            inputs,
            perception: Perception::Oracle,
            twist: TwistEstimator::default(),
        })
    }

    /// Refuses inputs `source` cannot give.
    fn check(inputs: AutonomyInputs, source: &dyn SensorSource) -> Result<(), InputError> {
        let missing = |input| InputError::NoGroundTruth {
            input,
            source_name: source.name(),
        };
        if inputs.objects == ObjectInput::SimTruth && source.truth_objects().is_none() {
            return Err(missing("objects"));
        }
        if inputs.ego == EgoInput::SimTruth && source.simulated_ego().is_none() {
            return Err(missing("ego"));
        }
        if inputs.ego == EgoInput::NdtEkf {
            return Err(InputError::NotWired);
        }
        Ok(())
    }

    /// What the autonomy is fed.
    pub fn inputs(&self) -> AutonomyInputs {
        self.inputs
    }

    /// Whether the objects still come (the perception thread can die).
    pub fn alive(&self) -> bool {
        match &self.perception {
            Perception::Threaded(t) => t.alive(),
            _ => true,
        }
    }

    /// The perception thread's latest output (`None` when perceiving
    /// inline or not at all).
    pub fn perceived(&self) -> Option<crate::perception_thread::Perceived> {
        match &self.perception {
            Perception::Threaded(t) => Some(t.latest()),
            _ => None,
        }
    }

    /// The latest LiDAR scan's thinned obstacle returns (`None` without
    /// LiDAR perception or before its first scan).
    pub fn points(&self) -> Option<std::sync::Arc<crate::perceiver::ScanPoints>> {
        let p = match &self.perception {
            Perception::Inline(p) => std::sync::Arc::new(p.points().clone()),
            Perception::Threaded(t) => t.latest().points,
            _ => return None,
        };
        (!p.points.is_empty() || p.returns > 0).then_some(p)
    }

    /// Takes in what the sensors gave this step; `ego` is the autonomy's
    /// ego state at the end of the step (detections and scans are relative
    /// to it); the step's odometry and IMU samples give the twist that
    /// deskews the scans.
    pub fn observe(&mut self, frame: &SensorFrame, ego: &EgoState) {
        let twist = self.twist.update(frame.odometry.as_ref(), &frame.imu);
        match &mut self.perception {
            Perception::Oracle => {}
            Perception::Untracked(latest) => {
                if let Some(d) = &frame.detections {
                    *latest = Some(d.clone());
                }
            }
            Perception::Inline(p) => p.observe(frame.detections.as_ref(), &frame.lidar, ego, twist),
            // Every step, so that the sweeps the world put into the queue
            // meet the ego state of their step.
            Perception::Threaded(t) => t.submit(frame.t_s, frame.detections.as_ref(), &frame.lidar, ego, twist),
        }
    }

    /// The objects the autonomy sees now; `ego` is the ego state it plans
    /// from (detections are relative to it).
    pub fn objects(&self, source: &dyn SensorSource, ego: &EgoState) -> Vec<Object> {
        match &self.perception {
            Perception::Oracle => source.truth_objects().unwrap_or_default(),
            Perception::Untracked(f) => f
                .as_ref()
                .map(|f| objects_from_detections(f, ego.pose))
                .unwrap_or_default(),
            Perception::Inline(p) => p.objects(),
            Perception::Threaded(t) => t.objects(),
        }
    }

    /// The ego state the autonomy sees now; `measured` is what the vehicle
    /// interface reports.
    pub fn ego(&self, source: &dyn SensorSource, measured: &EgoState) -> EgoState {
        match self.inputs.ego {
            EgoInput::SimTruth => source.simulated_ego().unwrap_or(*measured),
            // Refused by `check`.
            EgoInput::NdtEkf => *measured,
        }
    }
}

/// The boxes of a detector frame taken at `ego` (rear axle) as objects in
/// the world frame: standing still, ids by position in the frame.
pub fn objects_from_detections(frame: &DetectionFrame, ego: Pose2) -> Vec<Object> {
    frame
        .detections
        .iter()
        .enumerate()
        .map(|(i, d)| Object {
            id: DETECTION_ID0 + i as u32,
            class: d.class,
            pose: Pose2 {
                p: to_world(ego, d.centre_m),
                yaw: ego.yaw + d.yaw_rad,
            },
            velocity: Vec2::new(0.0, 0.0),
            footprint: Footprint::Box {
                half_length_m: 0.5 * d.size_m[0],
                half_width_m: 0.5 * d.size_m[1],
            },
            height_m: d.size_m[2],
            uncertainty: None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_truth_inputs_say_they_are_oracles() {
        let i: AutonomyInputs = serde_json::from_str(r#"{"objects": "sim-truth", "ego": "sim-truth"}"#).unwrap();
        assert_eq!(i, AutonomyInputs::default());
        assert!(i.is_oracle());
        assert_eq!(
            i.describe(),
            "objects: sim-truth (ORACLE: simulator ground truth), ego: sim-truth (ORACLE: simulator ground truth)"
        );
        assert_eq!(i.tag(), "objects=sim-truth(oracle);ego=sim-truth(oracle)");
        assert!(serde_json::from_str::<AutonomyInputs>(r#"{"objects": "truth", "ego": "sim-truth"}"#).is_err());
        let d: AutonomyInputs = serde_json::from_str(r#"{"objects": "sim-detector", "ego": "sim-truth"}"#).unwrap();
        assert!(!d.objects.is_oracle() && d.is_oracle(), "the ego is still the oracle");
        assert_eq!(d.tag(), "objects=sim-detector;ego=sim-truth(oracle)");
    }

    #[test]
    fn detections_land_in_the_world_frame_around_the_ego() {
        use tandem_types::{Detection, ObjectClass};
        let frame = DetectionFrame {
            t_s: 1.0,
            detections: vec![Detection {
                class: ObjectClass::Pedestrian,
                centre_m: [10.0, 2.0, 0.85],
                size_m: [0.6, 0.5, 1.7],
                yaw_rad: 0.1,
                score: 0.9,
                truth_id: Some(7),
            }],
        };
        // Ego at (100, 50) facing north: 10 m ahead is +y, 2 m left is -x.
        let ego = Pose2 {
            p: Vec2::new(100.0, 50.0),
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let o = objects_from_detections(&frame, ego);
        assert_eq!(o.len(), 1);
        assert!(
            (o[0].pose.p.x - 98.0).abs() < 1e-9 && (o[0].pose.p.y - 60.0).abs() < 1e-9,
            "{:?}",
            o[0].pose
        );
        assert!((o[0].pose.yaw - (std::f64::consts::FRAC_PI_2 + 0.1)).abs() < 1e-12);
        assert_eq!(o[0].velocity, Vec2::new(0.0, 0.0));
        assert_ne!(o[0].id, 7, "the truth id is for evaluation, never an input");
        assert_eq!(o[0].class, ObjectClass::Pedestrian);
        assert!((o[0].height_m - 1.7).abs() < 1e-12);
    }

    /// A source with a simulated ego at the origin and no ground truth of
    /// objects, as a car with a detector would be.
    #[derive(Debug)]
    struct DetectorOnly;

    impl SensorSource for DetectorOnly {
        fn sense(&mut self, _dt_s: f64, _motion: tandem_types::VehicleMotion) -> SensorFrame {
            unreachable!("the feed never senses")
        }
        fn simulated_ego(&self) -> Option<EgoState> {
            Some(EgoState::default())
        }
        fn truth_objects(&self) -> Option<Vec<Object>> {
            None
        }
        fn name(&self) -> String {
            "detector-only".into()
        }
    }

    fn params() -> FeedParams {
        let cfg = crate::config::VehicleConfig::load(std::path::Path::new("../../config/vehicle.toml"), &[]).unwrap();
        FeedParams::of(&cfg)
    }

    /// `ndt-ekf` is not an oracle, and the planner loop's feed refuses it
    /// (only `vehicle simulate` drives on it so far) instead of quietly
    /// handing the planner the truth.
    #[test]
    fn ndt_ekf_is_not_an_oracle_and_the_planner_feed_refuses_it() {
        let i: AutonomyInputs = serde_json::from_str(r#"{"objects": "detector", "ego": "ndt-ekf"}"#).unwrap();
        assert!(!i.is_oracle());
        assert_eq!(i.tag(), "objects=detector;ego=ndt-ekf");
        assert!(matches!(
            InputFeed::new(i, params(), &DetectorOnly),
            Err(InputError::NotWired)
        ));
    }

    #[test]
    fn the_tracked_detector_gives_a_walker_its_velocity_and_one_id() {
        use tandem_types::{Detection, ObjectClass};
        let inputs = AutonomyInputs {
            objects: ObjectInput::Detector,
            ego: EgoInput::SimTruth,
        };
        assert!(
            InputFeed::new(AutonomyInputs::default(), params(), &DetectorOnly).is_err(),
            "no truth here"
        );
        let mut feed = InputFeed::new(inputs, params(), &DetectorOnly).unwrap();
        let ego = EgoState::default();
        for k in 0..30 {
            let t = k as f64 * 0.1;
            let frame = SensorFrame {
                detections: Some(DetectionFrame {
                    t_s: t,
                    detections: vec![Detection {
                        class: ObjectClass::Pedestrian,
                        centre_m: [10.0, -3.0 + 1.2 * t, 0.85],
                        size_m: [0.6, 0.6, 1.7],
                        yaw_rad: 0.0,
                        score: 0.9,
                        truth_id: Some(3),
                    }],
                }),
                ..SensorFrame::default()
            };
            feed.observe(&frame, &ego);
        }
        let objects = feed.objects(&DetectorOnly, &ego);
        assert_eq!(objects.len(), 1);
        let o = &objects[0];
        assert_eq!(o.id, TRACK_ID0 + 1);
        assert!(
            (o.velocity.y - 1.2).abs() < 0.1 && o.velocity.x.abs() < 0.1,
            "{:?}",
            o.velocity
        );
        assert!((o.pose.p.y - (-3.0 + 1.2 * 2.9)).abs() < 0.1, "{:?}", o.pose);
        assert_eq!(o.footprint, Footprint::Disc { radius_m: 0.3 });
    }
}
