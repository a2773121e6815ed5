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
//! The ego state comes from the simulator's ground truth (`sim-truth`, an
//! oracle) or from the localizer (`ndt-ekf`: NDT scan matching against the
//! map fused with the twist by the EKF, [`crate::localize`]), inline or on
//! the perception thread before the scan is perceived. Until the localizer
//! has its first estimate there is no ego state and nothing drives. The
//! choice is logged at start and written into every experiment report, and
//! an oracle says so, so no figure measured on it passes for the system's.
use crate::localize::{Estimate, LocalizationFeed};
use crate::perceiver::{to_world, Perceiver, Percept};
pub use crate::perceiver::{FeedParams, TRACK_ID0};
use crate::perception_thread::PerceptionThread;
use tandem_common::geometry::{Pose2, Vec2};
use tandem_localization::LocalizerState;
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
    /// (`tandem-localization`, wired in [`crate::localize`]).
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
    /// `ndt-ekf` without a localizer (and its map) to run it.
    #[error("[autonomy] ego = \"ndt-ekf\" needs the localization map; none was loaded")]
    NoLocalization,
}

/// The autonomy's inputs over a sensor source: what it is fed, with what the
/// sensors last gave.
#[derive(Debug)]
pub struct InputFeed {
    inputs: AutonomyInputs,
    perception: Perception,
    localization: Localization,
    /// Perception and localization off the caller's thread, when threaded.
    thread: Option<PerceptionThread>,
    /// The ego's twist from odometry and IMU, for the deskew.
    twist: TwistEstimator,
    /// Time of the latest step taken in, s.
    t_s: f64,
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
    Threaded,
}

/// How the ego state is made.
#[derive(Debug)]
enum Localization {
    /// Read from the source's ground truth.
    Oracle,
    /// NDT + EKF in the caller's thread.
    Inline(Box<LocalizationFeed>),
    /// NDT + EKF on the perception thread.
    Threaded,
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
    /// The feed of `inputs` over `source`, perceiving and localizing in the
    /// caller's thread; refused when `source` cannot give one of them, or
    /// when `ego = "ndt-ekf"` comes without `localization`. `params`
    /// configure the `detector` and `lidar` inputs; `localization` is
    /// dropped for `ego = "sim-truth"`.
    pub fn new(
        inputs: AutonomyInputs,
        params: FeedParams,
        source: &dyn SensorSource,
        localization: Option<LocalizationFeed>,
    ) -> Result<Self, InputError> {
        Self::check(inputs, source, localization.is_some())?;
        let localization = match (inputs.ego, localization) {
            (EgoInput::NdtEkf, Some(l)) => Localization::Inline(Box::new(l)),
            _ => Localization::Oracle,
        };
        Ok(Self::inline(inputs, params, localization))
    }

    /// The feed perceiving in the caller's thread, localizing as said.
    fn inline(inputs: AutonomyInputs, params: FeedParams, localization: Localization) -> Self {
        let perception = match (inputs.objects, inputs.objects.percept()) {
            (_, Some(from)) => Perception::Inline(Box::new(Perceiver::new(from, params))),
            (ObjectInput::SimDetector, None) => Perception::Untracked(None),
            _ => Perception::Oracle,
        };
        Self {
            inputs,
            perception,
            localization,
            thread: None,
            twist: TwistEstimator::default(),
            t_s: 0.0,
        }
    }

    /// The feed of `inputs` over the simulated world `sim`, perceiving and
    /// localizing on a thread of its own; the thread takes the world's
    /// LiDAR when it perceives or localizes with it.
    pub fn threaded(
        inputs: AutonomyInputs,
        params: FeedParams,
        sim: &mut tandem_sim::SimWorld,
        localization: Option<LocalizationFeed>,
    ) -> Result<Self, InputError> {
        Self::check(inputs, &*sim, localization.is_some())?;
        let mut feed = Self::inline(inputs, params.clone(), Localization::Oracle);
        let perceiver = inputs.objects.percept().map(|from| Perceiver::new(from, params));
        let localization = localization.filter(|_| inputs.ego == EgoInput::NdtEkf);
        if perceiver.is_some() || localization.is_some() {
            feed.perception = match perceiver {
                Some(_) => Perception::Threaded,
                None => feed.perception,
            };
            if localization.is_some() {
                feed.localization = Localization::Threaded;
            }
            let thread = PerceptionThread::spawn(perceiver, localization, Some(sim))
                .map_err(|e| InputError::Thread(e.to_string()))?;
            feed.thread = Some(thread);
        }
        Ok(feed)
    }

    /// The oracle feed (ground-truth objects and ego).
    pub fn truth(source: &dyn SensorSource) -> Result<Self, InputError> {
        let inputs = AutonomyInputs::default();
        Self::check(inputs, source, false)?;
        Ok(Self {
            inputs,
            perception: Perception::Oracle,
            localization: Localization::Oracle,
            thread: None,
            twist: TwistEstimator::default(),
            t_s: 0.0,
        })
    }

    /// Refuses inputs `source` cannot give.
    fn check(inputs: AutonomyInputs, source: &dyn SensorSource, localizer: bool) -> Result<(), InputError> {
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
        if inputs.ego == EgoInput::NdtEkf && !localizer {
            return Err(InputError::NoLocalization);
        }
        Ok(())
    }

    /// What the autonomy is fed.
    pub fn inputs(&self) -> AutonomyInputs {
        self.inputs
    }

    /// Whether the objects and the ego estimate still come (the perception
    /// thread can die).
    pub fn alive(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.alive())
    }

    /// The perception thread's latest output (`None` when perceiving
    /// inline or not at all).
    pub fn perceived(&self) -> Option<crate::perception_thread::Perceived> {
        match (&self.perception, &self.thread) {
            (Perception::Threaded, Some(t)) => Some(t.latest()),
            _ => None,
        }
    }

    /// The latest LiDAR scan's thinned obstacle returns (`None` without
    /// LiDAR perception or before its first scan).
    pub fn points(&self) -> Option<std::sync::Arc<crate::perceiver::ScanPoints>> {
        let p = match (&self.perception, &self.thread) {
            (Perception::Inline(p), _) => std::sync::Arc::new(p.points().clone()),
            (Perception::Threaded, Some(t)) => t.latest().points,
            _ => return None,
        };
        (!p.points.is_empty() || p.returns > 0).then_some(p)
    }

    /// Takes in what the sensors of `source` gave this step; `measured` is
    /// the vehicle interface's state at the end of the step. Detections
    /// and scans are perceived from the ego state of the step's end (the
    /// truth, or the estimate after this step's localization; before the
    /// first estimate nothing is perceived); the step's odometry and IMU
    /// samples give the twist that deskews the scans and feeds the EKF.
    pub fn observe(&mut self, frame: &SensorFrame, source: &dyn SensorSource, measured: &EgoState) {
        self.t_s = frame.t_s;
        let twist = self.twist.update(frame.odometry.as_ref(), &frame.imu);
        let seen_from = match &mut self.localization {
            Localization::Oracle => Some(source.simulated_ego().unwrap_or(*measured)),
            Localization::Inline(l) => {
                l.observe_parts(frame.t_s, twist, frame.gnss.as_ref(), &frame.lidar);
                l.ego(measured)
            }
            // The thread localizes, then perceives from its estimate.
            Localization::Threaded => None,
        };
        match &mut self.perception {
            Perception::Oracle => {}
            Perception::Untracked(latest) => {
                if let Some(d) = &frame.detections {
                    *latest = Some(d.clone());
                }
            }
            Perception::Inline(p) => {
                if let Some(ego) = seen_from {
                    p.observe(frame.detections.as_ref(), &frame.lidar, &ego, twist);
                }
            }
            Perception::Threaded => {}
        }
        // Every step, so that the sweeps the world put into the queue meet
        // the ego state of their step.
        if let Some(t) = &self.thread {
            let step = crate::perception_thread::StepInput {
                t_s: frame.t_s,
                detections: frame.detections.as_ref(),
                scans: &frame.lidar,
                gnss: frame.gnss.as_ref(),
                ego: seen_from.unwrap_or(*measured),
                truth: source.simulated_ego(),
                twist,
            };
            t.submit(step);
        }
    }

    /// Compares the ego estimate with the simulator's `truth` at the end of
    /// a step (inline localization only; evaluation, never an input).
    pub fn record_truth(&mut self, truth: &EgoState) {
        if let Localization::Inline(l) = &mut self.localization {
            l.record(self.t_s, truth);
        }
    }

    /// The localization's accuracy against the truth so far (inline
    /// localization with [`InputFeed::record_truth`] called each step; on
    /// the thread against the simulated world's ego, refreshed once a
    /// second).
    pub fn localization_report(&self) -> Option<crate::localize::LocalizationReport> {
        match (&self.localization, &self.thread) {
            (Localization::Inline(l), _) => Some(l.report()),
            (Localization::Threaded, Some(t)) => t.localization_report(),
            _ => None,
        }
    }

    /// The localizer's latest estimate (`None` on the truth, or before the
    /// first estimate).
    pub fn estimate(&self) -> Option<Estimate> {
        match (&self.localization, &self.thread) {
            (Localization::Inline(l), _) => l.estimate(),
            (Localization::Threaded, Some(t)) => t.estimate(),
            _ => None,
        }
    }

    /// Time since the localizer last used an NDT match, up to the latest
    /// step taken in (the perception thread's lag included), s; `None` on
    /// the truth and before the first estimate.
    pub fn localization_age_s(&self) -> Option<f64> {
        self.estimate().map(|e| (self.t_s - e.last_match_t_s).max(0.0))
    }

    /// The objects the autonomy sees now; `ego` is the ego state it plans
    /// from (detections are relative to it).
    pub fn objects(&self, source: &dyn SensorSource, ego: &EgoState) -> Vec<Object> {
        match (&self.perception, &self.thread) {
            (Perception::Oracle, _) => source.truth_objects().unwrap_or_default(),
            (Perception::Untracked(f), _) => f
                .as_ref()
                .map(|f| objects_from_detections(f, ego.pose))
                .unwrap_or_default(),
            (Perception::Inline(p), _) => p.objects(),
            (Perception::Threaded, Some(t)) => t.objects(),
            (Perception::Threaded, None) => Vec::new(),
        }
    }

    /// The ego state the autonomy sees now; `measured` is what the vehicle
    /// interface reports. `None` while the localizer has no estimate (at
    /// start, before its first match): nothing may drive then.
    pub fn ego(&self, source: &dyn SensorSource, measured: &EgoState) -> Option<EgoState> {
        match &self.localization {
            Localization::Oracle => Some(source.simulated_ego().unwrap_or(*measured)),
            Localization::Inline(_) | Localization::Threaded => self
                .estimate()
                .filter(|e| e.state != LocalizerState::Uninitialised)
                .map(|e| e.ego_at(self.t_s, measured)),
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

    /// `ndt-ekf` is not an oracle, and a feed without a localizer (no
    /// map) refuses it instead of quietly handing the planner the truth.
    #[test]
    fn ndt_ekf_is_not_an_oracle_and_needs_a_localizer() {
        let i: AutonomyInputs = serde_json::from_str(r#"{"objects": "detector", "ego": "ndt-ekf"}"#).unwrap();
        assert!(!i.is_oracle());
        assert_eq!(i.tag(), "objects=detector;ego=ndt-ekf");
        assert!(matches!(
            InputFeed::new(i, params(), &DetectorOnly, None),
            Err(InputError::NoLocalization)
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
            InputFeed::new(AutonomyInputs::default(), params(), &DetectorOnly, None).is_err(),
            "no truth here"
        );
        let mut feed = InputFeed::new(inputs, params(), &DetectorOnly, None).unwrap();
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
            feed.observe(&frame, &DetectorOnly, &ego);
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
