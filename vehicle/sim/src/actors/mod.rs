//! Road users other than the ego vehicle: [pedestrians](pedestrian) moved by
//! the social-force model and [cyclists](cyclist) as kinematic bicycles
//! following paths. Static obstacles are in [`crate::obstacles`].
pub mod cyclist;
pub mod pedestrian;

pub use cyclist::{Cyclist, CyclistParams};
pub use pedestrian::{Pedestrian, SocialForceParams};

use crate::collision::Footprint;
use tandem_common::geometry::{Pose2, Vec2};

/// Class of a simulated object, as a detector would label it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActorClass {
    /// A pedestrian.
    Pedestrian,
    /// A cyclist with the bicycle.
    Cyclist,
    /// A parked or stopped car.
    Car,
    /// A construction-zone barrier.
    Barrier,
    /// A traffic cone.
    Cone,
    /// A wall or building face.
    Wall,
}

impl ActorClass {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            ActorClass::Pedestrian => "pedestrian",
            ActorClass::Cyclist => "cyclist",
            ActorClass::Car => "car",
            ActorClass::Barrier => "barrier",
            ActorClass::Cone => "cone",
            ActorClass::Wall => "wall",
        }
    }
}

/// Ground truth of one object at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObjectTruth {
    /// Unique id within the world (actors and obstacles share one id space).
    pub id: u32,
    /// Class.
    pub class: ActorClass,
    /// Pose of the footprint centre.
    pub pose: Pose2,
    /// Velocity over ground, m/s.
    pub velocity: Vec2,
    /// Footprint in the horizontal plane.
    pub footprint: Footprint,
    /// Height, metres.
    pub height_m: f64,
}
