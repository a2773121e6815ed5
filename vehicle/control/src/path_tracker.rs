//! Autonomous path tracking: pure-pursuit steering along the reference path
//! and a speed PI towards the reference speed, slowing down to stop at the
//! end of the path.
use super::{ActuatorCommand, SpeedPi, SpeedPiParams};
use tandem_common::geometry::{Polyline, Pose2};
use tandem_common::tracking::{PurePursuit, PurePursuitParams};

/// Path-tracker parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct TrackerParams {
    /// Reference speed, m/s.
    pub speed_mps: f64,
    /// Comfortable deceleration used to stop at the goal, m/s².
    pub stop_decel_mps2: f64,
    /// Distance to the end of the path counted as arrived, metres.
    pub goal_tolerance_m: f64,
    /// Pure-pursuit steering. The file gives the look-ahead only; the
    /// wheelbase (`sim.ego.wheelbase_m`) and the steering limit (the box's,
    /// `dbw.ecu_emulator.max_steering_rad`) are filled in by
    /// the agent's `VehicleConfig::load`.
    #[serde(deserialize_with = "pursuit_look_ahead")]
    pub pursuit: PurePursuitParams,
    /// Speed PI.
    pub speed: SpeedPiParams,
}

/// `[core.autonomy.pursuit]` as written in the file.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct PursuitLookAhead {
    lookahead_min_m: f64,
    lookahead_gain_s: f64,
}

fn pursuit_look_ahead<'de, D: serde::Deserializer<'de>>(d: D) -> Result<PurePursuitParams, D::Error> {
    let l = <PursuitLookAhead as serde::Deserialize>::deserialize(d)?;
    Ok(PurePursuitParams {
        wheelbase_m: tandem_common::config::set_at_load(),
        lookahead_min_m: l.lookahead_min_m,
        lookahead_gain_s: l.lookahead_gain_s,
        max_steering_rad: tandem_common::config::set_at_load(),
    })
}

/// One tracking step's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerOutput {
    /// Actuator targets.
    pub command: ActuatorCommand,
    /// Arc length along the path, metres.
    pub progress_m: f64,
    /// Lateral error, metres.
    pub lateral_error_m: f64,
    /// True when the end of the path is within the goal tolerance.
    pub at_goal: bool,
}

/// Pure pursuit plus speed PI.
#[derive(Debug, Clone)]
pub struct PathTracker {
    params: TrackerParams,
    pursuit: PurePursuit,
    speed: SpeedPi,
}

impl PathTracker {
    /// New tracker.
    pub fn new(params: TrackerParams) -> Self {
        Self {
            params,
            pursuit: PurePursuit::new(params.pursuit),
            speed: SpeedPi::new(params.speed),
        }
    }

    /// Parameters.
    pub fn params(&self) -> &TrackerParams {
        &self.params
    }

    /// Clears controller memory (after a mode change).
    pub fn reset(&mut self) {
        self.speed.reset();
        self.pursuit = PurePursuit::new(self.params.pursuit);
    }

    /// Actuator targets after `dt_s` from `pose` at `speed_mps`.
    pub fn step(&mut self, dt_s: f64, path: &Polyline, pose: Pose2, speed_mps: f64) -> TrackerOutput {
        let out = self.pursuit.steer(path, pose, speed_mps, 0.0);
        let remaining = (out.remaining_m - self.params.goal_tolerance_m).max(0.0);
        let stop_speed = (2.0 * self.params.stop_decel_mps2 * remaining).sqrt();
        let target = self.params.speed_mps.min(stop_speed);
        let at_goal = out.remaining_m <= self.params.goal_tolerance_m;
        let accel = if at_goal {
            -self.params.stop_decel_mps2
        } else {
            self.speed.step(dt_s, target, speed_mps)
        };
        TrackerOutput {
            command: ActuatorCommand {
                steering_rad: out.steering_rad,
                accel_mps2: accel,
            },
            progress_m: out.progress_m,
            lateral_error_m: out.lateral_error_m,
            at_goal,
        }
    }
}
