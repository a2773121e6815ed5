//! Simulated sensors, each sampled at its own rate with its own seeded
//! noise stream: [LiDAR](lidar), [GNSS](gnss), [IMU](imu), [wheel
//! odometry](odometry) and the [simulated object detector](detector); and
//! the synthetic [camera] images for the video stream.
pub mod camera;
pub mod detector;
pub mod gnss;
pub mod imu;
pub mod lidar;
pub mod odometry;

pub use detector::{Detection, DetectionFrame, DetectorParams, PerClass, SimulatedObjectDetector};
pub use gnss::{FixQuality, Gnss, GnssDegradedZone, GnssFix, GnssParams};
pub use imu::{Imu, ImuParams, ImuSample};
pub use lidar::{Lidar, LidarParams, LidarScan, LidarSink, LidarSweep, SceneObject, SceneShape};
pub use odometry::{Odometry, OdometryParams, OdometrySample};

/// All sensor parameters (`[sim.sensors]`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct SensorParams {
    /// Rotating LiDAR.
    pub lidar: LidarParams,
    /// GNSS receiver.
    pub gnss: GnssParams,
    /// IMU.
    pub imu: ImuParams,
    /// Wheel odometry.
    pub odometry: OdometryParams,
    /// Simulated object detector.
    pub detector: DetectorParams,
}
