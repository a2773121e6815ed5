//! The simulated ego vehicle: actuators with limits and lags feeding one of
//! two selectable dynamics models, the [kinematic bicycle](kinematic) and the
//! nonlinear [single-track model with Fiala tyres](single_track).
//!
//! The reported pose is always the rear axle's, the reference point of the
//! path tracker and the planner.
pub mod actuators;
pub mod kinematic;
pub mod single_track;

pub use actuators::{ActuatorParams, Actuators};
pub use single_track::{SingleTrack, SingleTrackParams};
use tandem_common::geometry::Pose2;
use tandem_types::ActuatorCommand;

/// Which dynamics model drives the ego vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EgoModel {
    /// Kinematic bicycle (no slip).
    Kinematic,
    /// Single-track with Fiala tyres and a friction circle per axle.
    SingleTrack,
}

/// Body dimensions and limits (`[sim.ego]` in `config/vehicle.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct EgoParams {
    /// Dynamics model.
    pub model: EgoModel,
    /// Wheelbase, metres.
    pub wheelbase_m: f64,
    /// Body length, metres.
    pub length_m: f64,
    /// Body width without mirrors, metres.
    pub width_m: f64,
    /// Body height, metres.
    pub height_m: f64,
    /// Rear bumper to rear axle, metres.
    pub rear_overhang_m: f64,
    /// Track width (wheel centre to wheel centre), metres.
    pub track_m: f64,
    /// Top speed, m/s.
    pub max_speed_mps: f64,
    /// Actuators.
    pub actuators: ActuatorParams,
    /// Single-track model parameters (used when `model = "single_track"`).
    pub single_track: SingleTrackParams,
}

impl EgoParams {
    /// Offset from the rear axle to the body centre along the heading, metres.
    pub fn body_centre_offset_m(&self) -> f64 {
        0.5 * self.length_m - self.rear_overhang_m
    }
}

pub use tandem_types::EgoState;

#[derive(Debug, Clone)]
enum Dynamics {
    Kinematic,
    SingleTrack(SingleTrack),
}

/// The simulated ego vehicle.
#[derive(Debug, Clone)]
pub struct Ego {
    params: EgoParams,
    actuators: Actuators,
    dynamics: Dynamics,
    state: EgoState,
}

impl Ego {
    /// Starts at `pose` (rear axle) at `speed_mps`, wheels straight.
    pub fn new(params: EgoParams, pose: Pose2, speed_mps: f64) -> Self {
        let state = EgoState {
            pose,
            speed_mps,
            ..Default::default()
        };
        let dynamics = match params.model {
            EgoModel::Kinematic => Dynamics::Kinematic,
            EgoModel::SingleTrack => Dynamics::SingleTrack(SingleTrack::new(
                params.single_track,
                params.wheelbase_m,
                params.max_speed_mps,
                &state,
            )),
        };
        Self {
            params,
            actuators: Actuators::default(),
            dynamics,
            state,
        }
    }

    /// Current ground truth.
    pub fn state(&self) -> &EgoState {
        &self.state
    }

    /// Parameters.
    pub fn params(&self) -> &EgoParams {
        &self.params
    }

    /// Takes the motion measured elsewhere (a real car behind a bus) as the
    /// ego's: the dynamics are bypassed from then on.
    pub fn follow(&mut self, state: EgoState) {
        self.state = state;
    }

    /// Advances by `dt_s` under the actuator targets `cmd`.
    pub fn step(&mut self, dt_s: f64, cmd: ActuatorCommand) {
        self.actuators.step(&self.params.actuators, dt_s, cmd);
        let Actuators {
            steering_rad,
            accel_mps2,
        } = self.actuators;
        match &mut self.dynamics {
            Dynamics::Kinematic => kinematic::step(
                &mut self.state,
                self.params.wheelbase_m,
                self.params.max_speed_mps,
                dt_s,
                steering_rad,
                accel_mps2,
            ),
            Dynamics::SingleTrack(m) => {
                m.step(dt_s, steering_rad, accel_mps2);
                self.state = m.ego_state();
            }
        }
    }
}
