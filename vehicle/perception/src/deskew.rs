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

/// The move of a return fired `dt` s before the scan's end into the sensor
/// frame at the end: sensor → vehicle then → vehicle at the end → sensor.
#[derive(Debug, Clone, Copy)]
struct ToEnd {
    dx: f64,
    dy: f64,
    cos: f64,
    sin: f64,
    mount: Mount,
}

impl ToEnd {
    fn new(twist: Option<Twist>, dt: f64, mount: Mount) -> Self {
        // The end's vehicle frame seen from the firing one, inverted in `apply`.
        let (dx, dy, dth) = twist.map(|t| advance(t, dt)).unwrap_or((0.0, 0.0, 0.0));
        ToEnd {
            dx,
            dy,
            cos: dth.cos(),
            sin: dth.sin(),
            mount,
        }
    }

    fn apply(&self, x: f64, y: f64) -> (f32, f32) {
        let (vx, vy) = (x + self.mount.x_m - self.dx, y + self.mount.y_m - self.dy);
        let (ex, ey) = (self.cos * vx + self.sin * vy, -self.sin * vx + self.cos * vy);
        ((ex - self.mount.x_m) as f32, (ey - self.mount.y_m) as f32)
    }
}

/// The scan's returns in the sensor frame at its last column's firing time.
/// `twist: None` takes every return as seen from there (no compensation).
pub fn deskew(scan: &LidarScan, twist: Option<Twist>, mount: Mount) -> PointCloud {
    let last = scan.columns.saturating_sub(1);
    let mut points = vec![Point::default(); scan.beams * scan.columns];
    for c in 0..scan.columns {
        let to_end = ToEnd::new(twist, (last - c) as f64 * scan.column_period_s, mount);
        for b in 0..scan.beams {
            let Some([x, y, z]) = scan.point(b, c) else {
                continue;
            };
            let (x, y) = to_end.apply(x, y);
            points[b * scan.columns + c] = Point {
                x,
                y,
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

/// [`deskew`] for a cloud as a LiDAR driver gives it: each return carries
/// its firing time (`time_s`, from the scan's start), and every return is
/// moved into the sensor frame at `end_time_s` (on the same clock). The
/// organisation, rings, intensities and times stay; non-returns stay where
/// they are. The move is computed once per time: returns of one firing (a
/// column of an organised cloud, a run of an unorganised one) share it.
pub fn deskew_cloud(cloud: &PointCloud, end_time_s: f64, twist: Twist, mount: Mount) -> PointCloud {
    // The last move of each column (row-major: a column's returns are a
    // row apart); an unorganised cloud keeps one.
    let width = if cloud.height > 1 { cloud.width.max(1) } else { 1 };
    let mut memo: Vec<Option<(f32, ToEnd)>> = vec![None; width];
    let points = cloud
        .points
        .iter()
        .enumerate()
        .map(|(i, q)| {
            if !q.is_return() {
                return *q;
            }
            let slot = &mut memo[i % width];
            let m = match *slot {
                Some((t, m)) if t == q.time_s => m,
                _ => {
                    let m = ToEnd::new(Some(twist), end_time_s - q.time_s as f64, mount);
                    *slot = Some((q.time_s, m));
                    m
                }
            };
            let (x, y) = m.apply(q.x as f64, q.y as f64);
            Point { x, y, ..*q }
        })
        .collect();
    PointCloud { points, ..*cloud }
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

    /// A range image deskewed in one go, and the same returns uncompensated
    /// (each in its own firing frame, with its time, as a driver gives
    /// them) then deskewed as a cloud, agree to f32 rounding; at 10 m/s in
    /// a turn the uncompensated returns lie up to about a metre off.
    #[test]
    fn a_drivers_cloud_deskews_as_the_range_image_does() {
        let (beams, columns) = (4, 64);
        let scan = LidarScan {
            t_start_s: 0.0,
            column_period_s: 0.1 / columns as f64,
            beams,
            columns,
            elevations_rad: vec![-0.2, -0.1, 0.0, 0.1],
            ranges_m: (0..beams * columns)
                .map(|i| if i % 7 == 3 { 0.0 } else { 5.0 + (i % 13) as f32 })
                .collect(),
            labels: vec![0; beams * columns],
            column_poses: vec![Default::default(); columns],
            mount_z_m: 1.8,
        };
        let (twist, mount) = (
            Twist {
                speed_mps: 10.0,
                yaw_rate_radps: 0.3,
            },
            Mount { x_m: 1.2, y_m: 0.1 },
        );
        let reference = deskew(&scan, Some(twist), mount);
        let raw = deskew(&scan, None, mount);
        let cloud = deskew_cloud(&raw, end_time_s(&scan), twist, mount);
        assert_eq!((cloud.width, cloud.height), (columns, beams));
        let (mut worst, mut smear) = (0.0f32, 0.0f32);
        for ((a, b), r) in cloud.points.iter().zip(&reference.points).zip(&raw.points) {
            assert_eq!(
                (a.is_return(), a.ring, a.time_s, a.z),
                (b.is_return(), b.ring, b.time_s, b.z)
            );
            worst = worst.max((a.x - b.x).hypot(a.y - b.y));
            smear = smear.max((r.x - b.x).hypot(r.y - b.y));
        }
        assert!(worst < 1e-5, "deskewed clouds differ by {worst} m");
        assert!(smear > 0.5, "the uncompensated returns are only {smear} m off");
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
