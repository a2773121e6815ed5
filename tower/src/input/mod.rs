//! Where the operator's driving comes from: the keyboard, a script of timed
//! commands, or the virtual operator (a simulated human driver that follows
//! the route, for unattended demos and tests).
pub mod keyboard;
pub mod script;
pub mod virtual_operator;

use tandem_common::msg::{AssistanceRequest, Gear, VehicleState};

/// What the operator asks the vehicle to do right now.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriverInput {
    /// Road-wheel angle, radians, positive left.
    pub steering_rad: f64,
    /// Acceleration, m/s²; negative brakes.
    pub accel_mps2: f64,
    /// Gear.
    pub gear: Gear,
}

impl Default for DriverInput {
    fn default() -> Self {
        Self {
            steering_rad: 0.0,
            accel_mps2: 0.0,
            gear: Gear::Drive,
        }
    }
}

/// Requests an input source can make besides driving (keyboard keys).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorRequest {
    /// Take control of the vehicle.
    Acquire,
    /// Take control answering the vehicle's open assistance request.
    AcceptAssistance,
    /// Hand control back to autonomy (the vehicle may refuse: then keep driving).
    ReleaseToAutonomy,
    /// Stop and hold: release without autonomy (answering the open
    /// request first when not driving).
    StopAndHold,
    /// Leave the station.
    Quit,
}

/// A source of driver input, sampled at the command rate.
pub trait InputSource: Send {
    /// Short name for logs.
    fn name(&self) -> &'static str;
    /// Input at `t_s` seconds since control was granted, given the latest
    /// vehicle state (None before the first state arrives).
    fn sample(&mut self, t_s: f64, state: Option<&VehicleState>) -> DriverInput;
    /// Pending operator requests.
    fn requests(&mut self) -> Vec<OperatorRequest> {
        Vec::new()
    }
    /// True when the source has nothing more to say (end of a script).
    fn finished(&self, _t_s: f64) -> bool {
        false
    }
    /// The driven vehicle's latest assistance request (any status), every
    /// command cycle while there is one.
    fn assistance(&mut self, _request: &AssistanceRequest) {}
    /// Control was granted (`true`) or ended (`false`).
    fn control_changed(&mut self, _held: bool) {}
    /// The vehicle refused to take back control, saying why.
    fn release_refused(&mut self, _reason: &str) {}
}
