//! Localization in the loop, in simulated time: the scenario's map made by
//! a mapping drive (`vehicle map build`), then the path tracker driving
//! `urban-crowd` on the NDT + EKF estimate, through the urban canyon where
//! GNSS is metres off and absent for a stretch. Checks the targets
//! against the truth (lateral RMS ≤ 0.10 m, max ≤ 0.30 m, yaw RMS ≤ 0.5°,
//! no loss), and that the GNSS + odometry baseline of the same run drifts
//! visibly where NDT does not.
use std::path::Path;
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::world::{World, WorldOptions};

fn config(overrides: &[&str]) -> VehicleConfig {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/vehicle.toml");
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    VehicleConfig::load(&path, &o).unwrap()
}

fn urban_crowd(seed: Option<u64>) -> WorldOptions {
    WorldOptions {
        scenario: Some("urban-crowd".into()),
        pedestrians: None,
        seed,
        overrides: Vec::new(),
    }
}

/// Evaluation seed 1001 (the parameters were tuned on 101–103).
#[test]
fn ndt_ekf_drives_the_urban_canyon_within_the_targets() {
    let cfg = config(&["autonomy.ego=ndt-ekf"]);
    let r = tandem_vehicle::simulate::run(&cfg, &urban_crowd(Some(1001)), f64::INFINITY, None).unwrap();
    assert_eq!(r.ego, "ndt-ekf");
    assert!(r.goal_reached, "the goal was not reached in {:.1} s", r.sim_time_s);
    let l = r.localization.expect("a localization report");
    eprintln!("{}", serde_json::to_string_pretty(&l).unwrap());
    assert!(
        l.ndt_ekf.lateral_rms_m <= 0.10,
        "lateral RMS {}",
        l.ndt_ekf.lateral_rms_m
    );
    assert!(
        l.ndt_ekf.lateral_max_m <= 0.30,
        "lateral max {}",
        l.ndt_ekf.lateral_max_m
    );
    assert!(l.ndt_ekf.yaw_rms_deg <= 0.5, "yaw RMS {}", l.ndt_ekf.yaw_rms_deg);
    // Only the first step, before the first scan.
    assert!(l.ndt_ekf.lost_s <= 0.2, "lost for {} s", l.ndt_ekf.lost_s);
    assert_eq!(l.scans.losses, 0);
    assert_eq!(l.scans.initialisations, 1);
    assert!(l.scans.used as f64 >= 0.95 * l.scans.scans as f64, "{:?}", l.scans);
    // Without NDT the canyon shows.
    let gnss = l.gnss_odometry.expect("the baseline runs in `vehicle simulate`");
    assert!(
        gnss.lateral_max_m > 0.5 && gnss.lateral_max_m > 5.0 * l.ndt_ekf.lateral_max_m,
        "GNSS + odometry lateral max {} m against NDT's {} m",
        gnss.lateral_max_m,
        l.ndt_ekf.lateral_max_m
    );
}

/// The truth path still says it is an oracle, and has no localization.
#[test]
fn the_truth_run_is_labelled_an_oracle() {
    let cfg = config(&["sim.sensors.lidar.enabled=false", "autonomy.ego=sim-truth"]);
    let r = tandem_vehicle::simulate::run(&cfg, &urban_crowd(None), 5.0, None).unwrap();
    assert!(r.ego.contains("ORACLE"), "{}", r.ego);
    assert!(r.localization.is_none());
}

/// The map of a mapping drive: written as binary PCD, read back whole,
/// with the street's structure in it (points metres up on the facades) and
/// nothing of the pedestrians; `map check` reads it.
#[test]
fn map_build_writes_a_map_that_reads_back() {
    let cfg = config(&[]);
    let world = World::load(&cfg.world, cfg.sim, &urban_crowd(None)).unwrap();
    let dir = std::env::temp_dir().join(format!("tandem-map-{}", std::process::id()));
    let out = dir.join("urban-crowd.pcd");
    let opts = tandem_vehicle::map_build::MapBuildOptions {
        out: out.clone(),
        leaf_m: 0.2,
        speed_mps: 5.0,
        max_range_m: 60.0,
    };
    let r = tandem_vehicle::map_build::build(world, &opts).unwrap();
    assert!(r.points > 100_000, "{r:?}");
    assert!(
        r.dynamic_returns > 0,
        "pedestrians and cyclists were seen and left out: {r:?}"
    );
    let text = std::fs::read(&out).unwrap();
    assert!(String::from_utf8_lossy(&text[..400]).contains("\nDATA binary\n"));
    let cloud = tandem_pointcloud::read(&out, None).unwrap();
    assert_eq!(cloud.len(), r.points);
    let tall = cloud.returns().filter(|p| p.z > 5.0).count();
    assert!(tall > 1000, "{tall} points above 5 m: no facades");
    let c = tandem_vehicle::map_build::check(&out, &cfg.localization.map).unwrap();
    assert_eq!(c.returns, r.points);
    assert!(c.ndt_voxels > 1000 && c.max_m[2] > 5.0, "{c:?}");
    assert!(r.png.is_file());
    let _ = std::fs::remove_dir_all(&dir);
}
