//! Ego-motion compensation (deskew): a rotating LiDAR fires each column from
//! where the car was at that instant, so a scan taken while driving is
//! smeared along the motion (1 m over one 10 Hz revolution at 10 m/s).
//! Every return is moved into the sensor frame at the scan's last column,
//! with the ego's twist over the scan (rear-axle speed and yaw rate, held
//! constant over the 0.1 s) and the sensor's mounting on the vehicle.
//!
//! Inputs: the scan (ranges, beam elevations, column times, mount height),
//! the twist, the mount position. The twist is measured by the car's own
//! sensors ([`TwistEstimator`]): the rear wheels' speeds (no steering
//! geometry in them) and the IMU's yaw rate, averaged over the step, so the
//! deskew does not depend on the ego state's source. The scan's per-column poses are the
//! simulator's truth and are not read. Output: an organised `PointCloud`
//! (rows = beams, columns = azimuth steps), ring and per-point time set,
//! non-returns at the origin. Limits: constant twist over the revolution;
//! the sensor is taken as level (no pitch or roll).
use tandem_pointcloud::{Point, PointCloud};
use tandem_types::{ImuSample, LidarScan, OdometrySample};

/// The ego's motion over a scan.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Rear-axle forward speed, m/s.
    pub speed_mps: f64,
    /// Yaw rate, rad/s, positive left.
    pub yaw_rate_radps: f64,
}

/// The ego's twist from its wheel odometry and IMU: the mean of the rear
/// wheels' speeds of the latest odometry sample, and the mean gyro yaw rate
/// of the latest step's IMU samples. Each part is held until a newer
/// sample comes (odometry runs at 50 Hz, the IMU at 200 Hz, a step is
/// 10 ms). Limits: the gyro's bias is not estimated (in simulation
/// 0.002 rad/s, which moves a return at 30 m by 6 mm over a 0.1 s scan);
/// the IMU is taken as level.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TwistEstimator {
    twist: Twist,
}

impl TwistEstimator {
    /// Takes in one step's samples and returns the twist now.
    pub fn update(&mut self, odometry: Option<&OdometrySample>, imu: &[ImuSample]) -> Twist {
        if let Some(o) = odometry {
            self.twist.speed_mps = 0.5 * (o.wheel_speeds_mps[2] + o.wheel_speeds_mps[3]);
        }
        if !imu.is_empty() {
            self.twist.yaw_rate_radps = imu.iter().map(|s| s.angular_rate_radps[2]).sum::<f64>() / imu.len() as f64;
        }
        self.twist
    }

    /// The twist of the latest samples.
    pub fn twist(&self) -> Twist {
        self.twist
    }
}

/// Where the sensor sits on the vehicle, in the rear-axle frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Mount {
    /// Ahead of the rear axle, metres.
    pub x_m: f64,
    /// Left of the centre line, metres.
    pub y_m: f64,
}

/// The vehicle frame at `dt` s later, seen from now: (dx, dy, dyaw).
fn advance(t: Twist, dt: f64) -> (f64, f64, f64) {
    let th = t.yaw_rate_radps * dt;
    if t.yaw_rate_radps.abs() < 1e-9 {
        return (t.speed_mps * dt, 0.0, 0.0);
    }
    let r = t.speed_mps / t.yaw_rate_radps;
    (r * th.sin(), r * (1.0 - th.cos()), th)
}

/// The scan's returns in the sensor frame at its last column's firing time.
/// `twist: None` takes every return as seen from there (no compensation).
pub fn deskew(scan: &LidarScan, twist: Option<Twist>, mount: Mount) -> PointCloud {
    let last = scan.columns.saturating_sub(1);
    let mut points = vec![Point::default(); scan.beams * scan.columns];
    for c in 0..scan.columns {
        let dt = (last - c) as f64 * scan.column_period_s;
        // The end's vehicle frame seen from column c's, inverted below.
        let (dx, dy, dth) = twist.map(|t| advance(t, dt)).unwrap_or((0.0, 0.0, 0.0));
        let (cos, sin) = (dth.cos(), dth.sin());
        for b in 0..scan.beams {
            let Some([x, y, z]) = scan.point(b, c) else {
                continue;
            };
            // Sensor → vehicle at column c → vehicle at the end → sensor.
            let (vx, vy) = (x + mount.x_m - dx, y + mount.y_m - dy);
            let (ex, ey) = (cos * vx + sin * vy, -sin * vx + cos * vy);
            points[b * scan.columns + c] = Point {
                x: (ex - mount.x_m) as f32,
                y: (ey - mount.y_m) as f32,
                z: z as f32,
                intensity: 0.0,
                ring: b as u16,
                time_s: (c as f64 * scan.column_period_s) as f32,
            };
        }
    }
    PointCloud {
        points,
        width: scan.columns,
        height: scan.beams,
    }
}

/// Time of the scan's last column, seconds (the deskewed cloud's time).
pub fn end_time_s(scan: &LidarScan) -> f64 {
    scan.t_start_s + scan.columns.saturating_sub(1) as f64 * scan.column_period_s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_twist_is_the_rear_wheels_and_the_gyro_held_between_samples() {
        let mut e = TwistEstimator::default();
        let odo = OdometrySample {
            t_s: 0.0,
            // The outer front wheel turns fastest in a left turn: not read.
            wheel_speeds_mps: [5.3, 5.9, 4.9, 5.1],
            steering_rad: 0.1,
        };
        let imu = |wz| ImuSample {
            t_s: 0.0,
            specific_force_mps2: [0.0, 0.0, 9.81],
            angular_rate_radps: [0.01, -0.02, wz],
        };
        let t = e.update(Some(&odo), &[imu(0.30), imu(0.34)]);
        assert!(
            (t.speed_mps - 5.0).abs() < 1e-12 && (t.yaw_rate_radps - 0.32).abs() < 1e-12,
            "{t:?}"
        );
        // A step without samples keeps both; one with only the IMU keeps the speed.
        assert_eq!(e.update(None, &[]), t);
        let t2 = e.update(None, &[imu(0.1)]);
        assert_eq!((t2.speed_mps, t2.yaw_rate_radps), (5.0, 0.1));
        assert_eq!(e.twist(), t2);
    }

    #[test]
    fn advancing_on_an_arc_and_straight() {
        let (x, y, th) = advance(
            Twist {
                speed_mps: 10.0,
                yaw_rate_radps: 0.0,
            },
            0.1,
        );
        assert!((x - 1.0).abs() < 1e-12 && y == 0.0 && th == 0.0);
        // A quarter circle of radius 5 m.
        let q = std::f64::consts::FRAC_PI_2;
        let (x, y, th) = advance(
            Twist {
                speed_mps: 5.0 * q,
                yaw_rate_radps: q,
            },
            1.0,
        );
        assert!((x - 5.0).abs() < 1e-9 && (y - 5.0).abs() < 1e-9 && (th - q).abs() < 1e-12);
    }
}
