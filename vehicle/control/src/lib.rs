//! Tracking control: turns a reference path and speed into actuator targets.
//!
//! Two controllers: pure pursuit for steering plus a speed PI along the
//! route (the foundation's), and the tracker of planned trajectories that
//! drives between the planner's replans.
pub mod path_tracker;
pub mod speed_pi;
pub mod trajectory_tracker;

pub use path_tracker::{PathTracker, TrackerParams};
pub use speed_pi::{SpeedPi, SpeedPiParams};
pub use trajectory_tracker::{TrajectoryTracker, TrajectoryTrackerParams};

pub use tandem_types::ActuatorCommand;
