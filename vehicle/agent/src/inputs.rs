//! What the autonomy is fed: the objects it plans around and the ego state
//! it plans from and tracks with (`[autonomy]` in `config/vehicle.toml`).
//!
//! Today both come from the simulator's ground truth, an oracle: exact
//! poses, velocities and footprints. The choice is named `sim-truth` in the
//! configuration, logged at start and written into every experiment report,
//! so no figure measured on it passes for the system's. The perception and
//! localization issues add the real sources (tracked LiDAR objects, NDT + EKF)
//! as further variants.
use tandem_sim::SimWorld;
use tandem_types::{EgoState, Object};

/// Where the autonomy's objects come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObjectInput {
    /// The simulator's ground truth of every object (an oracle).
    SimTruth,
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
    /// The objects the autonomy sees now.
    pub fn objects(&self, world: &SimWorld) -> Vec<Object> {
        match self.objects {
            ObjectInput::SimTruth => world.objects(),
        }
    }

    /// The ego state the autonomy sees now.
    pub fn ego(&self, world: &SimWorld) -> EgoState {
        match self.ego {
            EgoInput::SimTruth => *world.ego(),
        }
    }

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
    }
}
