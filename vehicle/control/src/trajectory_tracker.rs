//! Tracks a planned trajectory between replans: the plan's steering and
//! acceleration as feed-forward, read `preview_s` ahead to cover the
//! actuator lag, plus proportional feedback on speed, lateral and heading
//! error to the plan.
use super::ActuatorCommand;
use tandem_common::geometry::{wrap_angle, Pose2, Vec2};
use tandem_types::ix;
use tandem_types::Trajectory;

/// `[planning.tracking]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectoryTrackerParams {
    /// Feed-forward look-ahead in time, s.
    pub preview_s: f64,
    /// Speed-error gain, (m/s²)/(m/s).
    pub k_speed_per_s: f64,
    /// Lateral-error gain, rad/m.
    pub k_lateral_rad_per_m: f64,
    /// Heading-error gain, rad/rad.
    pub k_heading: f64,
    /// Road-wheel angle limit, rad: the drive-by-wire box's
    /// `dbw.ecu_emulator.max_steering_rad`, filled in by
    /// the agent's `VehicleConfig::load`.
    #[serde(skip_deserializing, default = "tandem_common::config::set_at_load")]
    pub max_steering_rad: f64,
    /// Acceleration limit of the output (feedback included), m/s².
    pub max_accel_mps2: f64,
    /// Deceleration limit of the output, m/s².
    pub max_decel_mps2: f64,
}

/// The trajectory tracker (stateless).
#[derive(Debug, Clone, Copy)]
pub struct TrajectoryTracker {
    params: TrajectoryTrackerParams,
}

impl TrajectoryTracker {
    /// New tracker.
    pub fn new(params: TrajectoryTrackerParams) -> Self {
        Self { params }
    }

    /// Actuator targets at time `t_s` for the rear-axle `pose` at `speed_mps`.
    pub fn command(&self, traj: &Trajectory, t_s: f64, pose: Pose2, speed_mps: f64) -> ActuatorCommand {
        let p = &self.params;
        let now = traj.state_at(t_s);
        let ahead = traj.state_at(t_s + p.preview_s);
        let u = traj.input_at(t_s + p.preview_s);
        let d = pose.p.minus(Vec2::new(now[0], now[1]));
        let left = Vec2::new(-now[ix::PSI].sin(), now[ix::PSI].cos());
        let lateral = d.dot(left);
        let heading = wrap_angle(pose.yaw - now[ix::PSI]);
        let steering = ahead[ix::DELTA] - p.k_lateral_rad_per_m * lateral - p.k_heading * heading;
        let accel = u[0] + p.k_speed_per_s * (ahead[ix::V] - speed_mps);
        if !(steering.is_finite() && accel.is_finite()) {
            // A broken plan never reaches the actuators: brake straight.
            return ActuatorCommand {
                steering_rad: 0.0,
                accel_mps2: -p.max_decel_mps2,
            };
        }
        ActuatorCommand {
            steering_rad: steering.clamp(-p.max_steering_rad, p.max_steering_rad),
            accel_mps2: accel.clamp(-p.max_decel_mps2, p.max_accel_mps2),
        }
    }
}
