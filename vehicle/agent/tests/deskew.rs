//! Deskew against the simulated LiDAR: a scan taken at 10 m/s, moved into
//! the sensor frame at its last column with the ego's twist, agrees with the
//! same scene scanned standing at the end pose; uncompensated it is smeared
//! by the metre driven during the revolution.
use std::path::Path;
use tandem_common::geometry::{Pose2, Vec2};
use tandem_perception::deskew::{deskew, Mount, Twist};
use tandem_sim::sensors::{Lidar, LidarParams, LidarScan, SceneObject, SceneShape};
use tandem_vehicle::config::VehicleConfig;

/// The configured LiDAR (`[sim.sensors.lidar]`), noise and dropouts off so
/// the comparison is exact.
fn params() -> LidarParams {
    let cfg = VehicleConfig::load(Path::new("../../config/vehicle.toml"), &[]).unwrap();
    LidarParams {
        range_noise_m: 0.0,
        dropout_probability: 0.0,
        ..cfg.sim.sensors.lidar
    }
}

/// A wall across the road 20 m ahead and a 2 m cube 8 m ahead, 3 m left.
fn scene() -> Vec<SceneObject> {
    let block = |id, x: f64, y: f64, hx: f64, hy: f64| SceneObject {
        id,
        shape: SceneShape::Box {
            pose: Pose2 {
                p: Vec2::new(x, y),
                yaw: 0.0,
            },
            half_extents_m: [hx, hy],
            height_m: 2.0,
        },
    };
    vec![block(1, 20.5, 0.0, 0.5, 30.0), block(2, 8.0, 3.0, 1.0, 1.0)]
}

/// One revolution with the rear axle moving from `from` to `to` along x.
fn sweep(from: f64, to: f64) -> LidarScan {
    let mut l = Lidar::new(params(), 3, 0.0);
    let at = |f: f64| Pose2 {
        p: Vec2::new(from + (to - from) * f, 0.0),
        yaw: 0.0,
    };
    let mut scans = Vec::new();
    for k in 0..10 {
        let (t0, t1) = (k as f64 * 0.01 - 1e-9, (k + 1) as f64 * 0.01 - 1e-9);
        scans.extend(l.fire(t0, t1, at(k as f64 / 10.0), at((k + 1) as f64 / 10.0), &scene()));
    }
    assert_eq!(scans.len(), 1);
    scans.pop().unwrap()
}

/// x of the wall's returns straight ahead (|y| < 4 m, x > 15 m, off the
/// ground) in the scan-end sensor frame: (spread, mean).
fn wall(cloud: &tandem_pointcloud::PointCloud) -> (f64, f64) {
    let xs: Vec<f64> = cloud
        .returns()
        .filter(|p| p.x > 15.0 && p.y.abs() < 4.0 && p.z > -1.5)
        .map(|p| p.x as f64)
        .collect();
    assert!(xs.len() > 200, "{} wall returns", xs.len());
    let (lo, hi) = xs.iter().fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    (hi - lo, xs.iter().sum::<f64>() / xs.len() as f64)
}

#[test]
fn a_scan_at_10_mps_deskewed_matches_the_scene_scanned_standing() {
    let p = params();
    let mount = Mount {
        x_m: p.mount_x_m,
        y_m: p.mount_y_m,
    };
    let moving = sweep(0.0, 1.0);
    let standing = sweep(1.0, 1.0);
    let twist = Twist {
        speed_mps: 10.0,
        yaw_rate_radps: 0.0,
    };
    let fixed = deskew(&moving, Some(twist), mount);
    let naive = deskew(&moving, None, mount);
    let still = deskew(&standing, None, mount);
    let (s_fixed, m_fixed) = wall(&fixed);
    let (s_naive, _) = wall(&naive);
    let (s_still, m_still) = wall(&still);
    // Standing at x = 1 m: the wall face is flat at 20 − 1 − mount_x.
    let face_x = 19.0 - p.mount_x_m;
    assert!(s_still < 0.01 && (m_still - face_x).abs() < 0.01, "{s_still} {m_still}");
    assert!(s_fixed < 0.02, "deskewed wall spread {s_fixed} m");
    assert!((m_fixed - m_still).abs() < 0.01, "{m_fixed} vs {m_still}");
    assert!(s_naive > 0.5, "uncompensated spread {s_naive} m");
    // The cube's near face (y from 2 to 4 m, x = 7 m, i.e. 6 − mount_x ahead
    // of the end sensor pose) lines up too.
    let face: Vec<f64> = fixed
        .returns()
        .filter(|p| p.y > 2.2 && p.y < 3.8 && p.x > 2.0 && p.x < 6.0 && p.z > -1.5)
        .map(|p| p.x as f64)
        .collect();
    assert!(!face.is_empty());
    assert!(face.iter().all(|x| (x - (6.0 - p.mount_x_m)).abs() < 0.03), "{face:?}");
}

/// The twist the perception deskews with comes from the simulated wheel
/// odometry and IMU, not from the ego's truth: driving the test track's
/// straights and curves, it stays within the sensors' noise and bias of the
/// true rear-axle speed and yaw rate.
#[test]
fn the_measured_twist_follows_the_true_one_around_the_track() {
    use tandem_perception::deskew::TwistEstimator;
    use tandem_vehicle::headless::drive;
    use tandem_vehicle::world::{World, WorldOptions};
    let cfg = VehicleConfig::load(
        Path::new("../../config/vehicle.toml"),
        &["sim.sensors.lidar.enabled=false".into()],
    )
    .unwrap();
    let opts = WorldOptions {
        scenario: Some("track".into()),
        pedestrians: None,
        seed: None,
        overrides: Vec::new(),
    };
    let mut sim = World::load(&cfg.world, cfg.sim, &opts).unwrap().sim;
    let mut est = TwistEstimator::default();
    let (mut worst_speed, mut worst_rate, mut max_rate, mut n) = (0.0f64, 0.0f64, 0.0f64, 0);
    drive(&mut sim, cfg.core.autonomy, 0.01, 40.0, |w, o| {
        let t = est.update(o.sensors.odometry.as_ref(), &o.sensors.imu);
        let truth = w.ego();
        // After the first odometry sample and away from the start's jerk.
        if o.sensors.t_s > 1.0 {
            worst_speed = worst_speed.max((t.speed_mps - truth.speed_mps).abs());
            worst_rate = worst_rate.max((t.yaw_rate_radps - truth.yaw_rate_radps).abs());
            max_rate = max_rate.max(truth.yaw_rate_radps.abs());
            n += 1;
        }
    });
    assert!(n > 2000, "{n} steps");
    assert!(max_rate > 0.1, "the drive has curves ({max_rate} rad/s)");
    // Odometry: 0.02 m/s noise, 0.2 % scale, up to one 20 ms sample old at
    // up to ~2 m/s² (~0.04 m/s); gyro: 0.002 rad/s bias, 0.001 noise, and
    // the yaw rate changing within a 10 ms step.
    assert!(worst_speed < 0.15, "speed off by up to {worst_speed} m/s");
    assert!(worst_rate < 0.02, "yaw rate off by up to {worst_rate} rad/s");
}
