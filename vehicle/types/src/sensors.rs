//! Sensor data as it reaches the vehicle's software: LiDAR revolutions, GNSS
//! fixes, IMU and wheel-odometry samples and object-detector frames, and the
//! [`SensorSource`] that produces them over time (the simulated world, or
//! sensor drivers on a car).
//!
//! Simulated data carries ground-truth side channels for evaluation only
//! (`LidarScan::labels`, `Detection::truth_id`); nothing that drives may read
//! them, and real drivers leave them empty.
use crate::{EgoState, Object, ObjectClass, VehicleMotion};
use tandem_common::geometry::{wrap_angle, Pose2};

/// What the sensors produced over one step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorFrame {
    /// Time at the end of the step, seconds.
    pub t_s: f64,
    /// LiDAR revolutions completed in this step.
    pub lidar: Vec<LidarScan>,
    /// GNSS fix, if one was due.
    pub gnss: Option<GnssFix>,
    /// IMU samples due in this step.
    pub imu: Vec<ImuSample>,
    /// Wheel odometry, if due.
    pub odometry: Option<OdometrySample>,
    /// Object-detector frame, if due.
    pub detections: Option<DetectionFrame>,
}

/// Where the vehicle's sensor data comes from: the simulated world, or the
/// sensor drivers of a car. The vehicle core steps it once per control cycle.
pub trait SensorSource: Send + std::fmt::Debug {
    /// Advances `dt_s`, over which the vehicle moved as `motion` says, and
    /// returns what the sensors produced. A simulated world moves its ego by
    /// `motion` (actuator targets to apply, or measured motion to follow);
    /// sensor drivers on a car have no use for it.
    fn sense(&mut self, dt_s: f64, motion: VehicleMotion) -> SensorFrame;

    /// The ego state this source simulates (a simulated world's ground
    /// truth), `None` for real sensors: there the vehicle interface's
    /// measured motion is the ego state.
    fn simulated_ego(&self) -> Option<EgoState>;

    /// Ground truth of the objects around the vehicle, when the source has it
    /// (only a simulator does): the oracle input of the autonomy.
    fn truth_objects(&self) -> Option<Vec<Object>>;

    /// Short name for logs (`sim`, …).
    fn name(&self) -> String;
}

/// One detected box.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Detection {
    /// Class label.
    pub class: ObjectClass,
    /// Box centre x, y, z in the vehicle frame, metres.
    pub centre_m: [f64; 3],
    /// Length, width, height, metres.
    pub size_m: [f64; 3],
    /// Yaw in the vehicle frame, radians.
    pub yaw_rad: f64,
    /// Confidence 0..1.
    pub score: f64,
    /// Ground-truth object, `None` for a false positive (for evaluation only).
    pub truth_id: Option<u32>,
}

/// A frame of detections.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DetectionFrame {
    /// Frame time, seconds.
    pub t_s: f64,
    /// Detections.
    pub detections: Vec<Detection>,
}

/// Quality of a fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum FixQuality {
    /// Open sky.
    Nominal,
    /// Inside a degraded zone.
    Degraded,
}

/// One fix in the local frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct GnssFix {
    /// Measurement time, seconds.
    pub t_s: f64,
    /// Antenna position east/north, metres.
    pub x_m: f64,
    /// North, metres.
    pub y_m: f64,
    /// Reported 1σ horizontal accuracy, metres.
    pub std_m: f64,
    /// Quality.
    pub quality: FixQuality,
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ImuSample {
    /// Sample time, seconds.
    pub t_s: f64,
    /// Specific force x, y, z, m/s² (z reads +g at rest).
    pub specific_force_mps2: [f64; 3],
    /// Angular rate about x, y, z, rad/s.
    pub angular_rate_radps: [f64; 3],
}

/// One odometry sample.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct OdometrySample {
    /// Sample time, seconds.
    pub t_s: f64,
    /// Wheel speeds front-left, front-right, rear-left, rear-right, m/s.
    pub wheel_speeds_mps: [f64; 4],
    /// Measured road-wheel angle, radians.
    pub steering_rad: f64,
}

/// One revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarScan {
    /// Firing time of column 0, seconds.
    pub t_start_s: f64,
    /// Time between columns, seconds.
    pub column_period_s: f64,
    /// Beams (rows).
    pub beams: usize,
    /// Columns.
    pub columns: usize,
    /// Beam elevations, radians, lowest first.
    pub elevations_rad: Vec<f64>,
    /// Ranges, metres, row-major `[beam][column]`; 0 means no return.
    pub ranges_m: Vec<f32>,
    /// Hit object id per return (0: ground or no return).
    pub labels: Vec<u32>,
    /// Sensor pose in the plane at each column's firing time.
    pub column_poses: Vec<Pose2>,
    /// Mount height, metres.
    pub mount_z_m: f64,
}

impl LidarScan {
    /// Azimuth of column `c` in the sensor frame, radians.
    pub fn azimuth_rad(&self, c: usize) -> f64 {
        wrap_angle(c as f64 * std::f64::consts::TAU / self.columns as f64)
    }

    /// Point of return (`beam`, `column`) in that column's sensor frame, if any.
    pub fn point(&self, beam: usize, column: usize) -> Option<[f64; 3]> {
        let r = self.ranges_m[beam * self.columns + column] as f64;
        if r <= 0.0 {
            return None;
        }
        let (el, az) = (self.elevations_rad[beam], self.azimuth_rad(column));
        Some([r * el.cos() * az.cos(), r * el.cos() * az.sin(), r * el.sin()])
    }

    /// Point of a return in the world frame, with the pose of its own column
    /// (motion compensated).
    pub fn world_point(&self, beam: usize, column: usize) -> Option<[f64; 3]> {
        let [x, y, z] = self.point(beam, column)?;
        Some(transform(self.column_poses[column], self.mount_z_m, [x, y, z]))
    }

    /// Number of returns.
    pub fn returns(&self) -> usize {
        self.ranges_m.iter().filter(|r| **r > 0.0).count()
    }
}

/// A point `[x, y, z]` of a sensor at `pose` (in the plane), mounted `z0` m
/// high, in the world frame.
pub fn transform(pose: Pose2, z0: f64, [x, y, z]: [f64; 3]) -> [f64; 3] {
    let (c, s) = (pose.yaw.cos(), pose.yaw.sin());
    [pose.p.x + c * x - s * y, pose.p.y + s * x + c * y, z0 + z]
}
