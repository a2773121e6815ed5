//! The virtual operator: a simulated human driver at the tower, so demos and
//! tests drive remotely without a person. It steers towards a look-ahead
//! point on the route (pure pursuit, a classic driver model), at a lateral
//! offset if asked, and works the pedals proportionally to the speed error.
//! It sees only what the tower receives (the vehicle's state messages).
use super::{DriverInput, InputSource};
use tandem_common::geometry::{Polyline, Pose2, Vec2};
use tandem_common::msg::VehicleState;
use tandem_common::tracking::{PurePursuit, PurePursuitParams};

/// Virtual-operator parameters (`[virtual_operator]` in `config/tower.toml`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VirtualOperatorParams {
    /// Speed the operator drives at, m/s.
    pub speed_mps: f64,
    /// Lateral offset from the lane centre, metres, positive left.
    pub lateral_offset_m: f64,
    /// Pedal gain, (m/s²) per (m/s) of speed error.
    pub pedal_gain_per_s: f64,
    /// Largest acceleration asked for, m/s².
    pub max_accel_mps2: f64,
    /// Largest deceleration asked for (positive), m/s².
    pub max_decel_mps2: f64,
    /// Steering model.
    pub pursuit: PurePursuitParams,
}

/// The virtual operator.
#[derive(Debug, Clone)]
pub struct VirtualOperator {
    params: VirtualOperatorParams,
    path: Polyline,
    pursuit: PurePursuit,
}

impl VirtualOperator {
    /// Drives along `path`.
    pub fn new(params: VirtualOperatorParams, path: Polyline) -> Self {
        Self {
            params,
            pursuit: PurePursuit::new(params.pursuit),
            path,
        }
    }
}

impl InputSource for VirtualOperator {
    fn name(&self) -> &'static str {
        "virtual-operator"
    }

    fn sample(&mut self, _t_s: f64, state: Option<&VehicleState>) -> DriverInput {
        let Some(s) = state else {
            return DriverInput {
                accel_mps2: -self.params.max_decel_mps2.min(1.0),
                ..Default::default()
            };
        };
        let pose = s.pose.unwrap_or_default();
        let pose = Pose2 {
            p: Vec2::new(pose.x_m, pose.y_m),
            yaw: pose.yaw_rad,
        };
        let out = self
            .pursuit
            .steer(&self.path, pose, s.speed_mps, self.params.lateral_offset_m);
        // Slow down towards the end of the route like a driver would.
        let target = self
            .params
            .speed_mps
            .min((2.0 * 1.0 * (out.remaining_m - 1.0).max(0.0)).sqrt());
        let accel = (self.params.pedal_gain_per_s * (target - s.speed_mps))
            .clamp(-self.params.max_decel_mps2, self.params.max_accel_mps2);
        DriverInput {
            steering_rad: out.steering_rad,
            accel_mps2: accel,
            ..Default::default()
        }
    }
}
