//! Objects around the vehicle: what the autonomy plans around, whoever
//! produced them (the simulator's ground truth, a detector, a tracker).
use tandem_common::geometry::{Pose2, Vec2};

/// Class of an object, as a detector labels it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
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
    /// Something perception found but could not class (a LiDAR cluster no
    /// detection matched); planned around as a static obstacle.
    Unknown,
}

impl ObjectClass {
    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectClass::Pedestrian => "pedestrian",
            ObjectClass::Cyclist => "cyclist",
            ObjectClass::Car => "car",
            ObjectClass::Barrier => "barrier",
            ObjectClass::Cone => "cone",
            ObjectClass::Wall => "wall",
            ObjectClass::Unknown => "unknown",
        }
    }

    /// Road users that move on their own (the others are static).
    pub fn is_dynamic(self) -> bool {
        matches!(self, ObjectClass::Pedestrian | ObjectClass::Cyclist)
    }
}

/// A footprint centred on its pose.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Footprint {
    /// A disc.
    Disc {
        /// Radius, metres.
        radius_m: f64,
    },
    /// A rectangle aligned with the pose's heading.
    Box {
        /// Half length along the heading, metres.
        half_length_m: f64,
        /// Half width across it, metres.
        half_width_m: f64,
    },
}

impl Footprint {
    /// Radius of the smallest disc around the centre that holds the footprint.
    pub fn bounding_radius_m(&self) -> f64 {
        match *self {
            Footprint::Disc { radius_m } => radius_m,
            Footprint::Box {
                half_length_m,
                half_width_m,
            } => half_length_m.hypot(half_width_m),
        }
    }
}

/// How well a perceived object's state is known: its track's posterior.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Uncertainty {
    /// Position covariance (xx, xy, yy), m².
    pub position_cov: [f64; 3],
    /// Velocity covariance (xx, xy, yy), (m/s)².
    pub velocity_cov: [f64; 3],
}

/// One object at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Object {
    /// Id, stable while the object is seen (actors and obstacles share one id space).
    pub id: u32,
    /// Class.
    pub class: ObjectClass,
    /// Pose of the footprint centre.
    pub pose: Pose2,
    /// Velocity over ground, m/s.
    pub velocity: Vec2,
    /// Footprint in the horizontal plane.
    pub footprint: Footprint,
    /// Height, metres.
    pub height_m: f64,
    /// The estimate's uncertainty; `None` for the simulator's ground truth
    /// (exact) and for untracked detections (unknown).
    pub uncertainty: Option<Uncertainty>,
}
