//! Road users other than the ego vehicle: [pedestrians](pedestrian) moved by
//! the social-force model and [cyclists](cyclist) as kinematic bicycles
//! following paths. Static obstacles are in [`crate::obstacles`].
pub mod cyclist;
pub mod pedestrian;

pub use cyclist::{Cyclist, CyclistParams};
pub use pedestrian::{Pedestrian, SocialForceParams};

/// Ground truth of one object at one instant.
pub use tandem_types::Object as ObjectTruth;
/// Class of a simulated object, as a detector would label it.
pub use tandem_types::ObjectClass as ActorClass;
