//! What the autonomy is fed: the objects it plans around and the ego state
//! it plans from and tracks with (`[autonomy]` in `config/vehicle.toml`).
//!
//! Objects come from the simulator's ground truth (`sim-truth`, an oracle:
//! exact poses, velocities and footprints) or from the simulated object
//! detector (`sim-detector`: noisy boxes with misses and false positives,
//! untracked, so every object stands still to the planner and its id lasts
//! one frame). The ego state comes from the simulator's ground truth. The
//! choice is logged at start and written into every experiment report, and
//! an oracle says so, so no figure measured on it passes for the system's.
//! The perception and localization issues add the real sources (tracked
//! LiDAR objects, NDT + EKF) as further variants.
use tandem_common::geometry::{Pose2, Vec2};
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
}

/// Where the autonomy's ego state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EgoInput {
    /// The simulator's ground truth of the ego vehicle (an oracle).
    SimTruth,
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
}

/// The autonomy's inputs over a sensor source: what it is fed, with what the
/// sensors last gave (the detector's latest frame).
#[derive(Debug, Clone)]
pub struct InputFeed {
    inputs: AutonomyInputs,
    detections: Option<DetectionFrame>,
}

/// Ids of detector objects start here, apart from the simulator's.
const DETECTION_ID0: u32 = 1_000_000;

impl InputFeed {
    /// The feed of `inputs` over `source`; refused when `source` cannot give
    /// one of them.
    pub fn new(inputs: AutonomyInputs, source: &dyn SensorSource) -> Result<Self, InputError> {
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
        Ok(Self {
            inputs,
            detections: None,
        })
    }

    /// What the autonomy is fed.
    pub fn inputs(&self) -> AutonomyInputs {
        self.inputs
    }

    /// Takes in what the sensors gave this step.
    pub fn observe(&mut self, frame: &SensorFrame) {
        if let Some(d) = &frame.detections {
            self.detections = Some(d.clone());
        }
    }

    /// The objects the autonomy sees now; `ego` is the ego state it plans
    /// from (detections are relative to it).
    pub fn objects(&self, source: &dyn SensorSource, ego: &EgoState) -> Vec<Object> {
        match self.inputs.objects {
            ObjectInput::SimTruth => source.truth_objects().unwrap_or_default(),
            ObjectInput::SimDetector => self
                .detections
                .as_ref()
                .map(|f| objects_from_detections(f, ego.pose))
                .unwrap_or_default(),
        }
    }

    /// The ego state the autonomy sees now; `measured` is what the vehicle
    /// interface reports.
    pub fn ego(&self, source: &dyn SensorSource, measured: &EgoState) -> EgoState {
        match self.inputs.ego {
            EgoInput::SimTruth => source.simulated_ego().unwrap_or(*measured),
        }
    }
}

/// The boxes of a detector frame taken at `ego` (rear axle) as objects in
/// the world frame: standing still, ids by position in the frame.
pub fn objects_from_detections(frame: &DetectionFrame, ego: Pose2) -> Vec<Object> {
    let (c, s) = (ego.yaw.cos(), ego.yaw.sin());
    frame
        .detections
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let [x, y, _] = d.centre_m;
            Object {
                id: DETECTION_ID0 + i as u32,
                class: d.class,
                pose: Pose2 {
                    p: Vec2::new(ego.p.x + c * x - s * y, ego.p.y + s * x + c * y),
                    yaw: ego.yaw + d.yaw_rad,
                },
                velocity: Vec2::new(0.0, 0.0),
                footprint: Footprint::Box {
                    half_length_m: 0.5 * d.size_m[0],
                    half_width_m: 0.5 * d.size_m[1],
                },
                height_m: d.size_m[2],
            }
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
}
