//! The single-scan stages on real scans nobody here produced
//! (`../shared/data/lidar`): a KITTI frame with six labelled cars and
//! Autoware's ground-segmentation test scan. The bounds guard the levels
//! measured when the stages were written (`BENCHMARKS.md`, "Perception");
//! the targets (6/6 cars) are reported there, not assumed here.
#![cfg_attr(not(shared_lidar), allow(unused))]
use std::path::{Path, PathBuf};
use tandem_perception::eval::{
    ground_check, match_boxes, TruthBox, CHECK_ABOVE_M, CHECK_CELL_M, CHECK_MIN_POINTS, CHECK_ON_M, HIT_CENTRE_M,
    HIT_IOU,
};
use tandem_perception::{perceive_scan, PerceptionParams, Rect, SizeClass};

fn params(sensor_height_m: f32) -> PerceptionParams {
    let text = include_str!("../../../config/vehicle.toml");
    let mut doc: toml::Table = toml::from_str(text).expect("config/vehicle.toml parses");
    let mut p: PerceptionParams = doc
        .remove("perception")
        .expect("[perception]")
        .try_into()
        .expect("[perception] fits");
    p.ground.sensor_height_m = sensor_height_m;
    p
}

fn data(name: &str) -> PathBuf {
    #[cfg(shared_lidar)]
    return Path::new(env!("TANDEM_SHARED_LIDAR")).join(name);
    #[cfg(not(shared_lidar))]
    return PathBuf::from(name);
}

/// The KITTI frame's labelled boxes (LiDAR frame), parsed with serde_json.
fn kitti_boxes() -> Vec<TruthBox> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("kitti_000008_boxes.json")).unwrap()).unwrap();
    v["boxes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| TruthBox {
            label: b["label"].as_str().unwrap().to_string(),
            rect: Rect {
                center: [b["center"][0].as_f64().unwrap(), b["center"][1].as_f64().unwrap()],
                length: b["size_lwh"][0].as_f64().unwrap(),
                width: b["size_lwh"][1].as_f64().unwrap(),
                yaw: b["yaw"].as_f64().unwrap(),
            },
        })
        .collect()
}

/// At least 4 of the 6 labelled cars found as vehicle-sized boxes (centre
/// within 1 m, bird's-eye IoU ≥ 0.5), with a yaw error of at most 20° for
/// those found; the scan's 17,238 points all read as returns.
#[test]
#[cfg_attr(
    not(shared_lidar),
    ignore = "needs ../shared/data/lidar (or $TANDEM_SHARED_DATA/lidar)"
)]
fn kitti_cars_are_found_by_clusters_and_l_shapes() {
    let cloud = tandem_pointcloud::read(&data("kitti_000008.bin"), None).unwrap();
    assert_eq!(cloud.len(), 17_238);
    assert_eq!(cloud.returns().count(), 17_238);
    // KITTI's Velodyne is mounted 1.73 m up (the config's default).
    let scan = perceive_scan(&cloud, &params(1.73)).unwrap();
    let truth = kitti_boxes();
    assert_eq!(truth.len(), 6);
    let matches = match_boxes(&scan.objects, &truth, SizeClass::Vehicle);
    let hits: Vec<_> = matches.iter().filter(|m| m.hit(HIT_CENTRE_M, HIT_IOU)).collect();
    assert!(hits.len() >= 4, "{matches:#?}");
    assert!(hits.iter().all(|m| m.yaw_error_deg <= 20.0), "{matches:#?}");
}

/// On Autoware's test scan (sensor about 1.9 m up, seen from its ground
/// points): at least 95 % of the returns more than 0.3 m above the local
/// ground (lowest return of each 1 m cell) are kept and at least 85 % of
/// those within 0.15 m of it removed; the 64×1024 organisation survives.
#[test]
#[cfg_attr(
    not(shared_lidar),
    ignore = "needs ../shared/data/lidar (or $TANDEM_SHARED_DATA/lidar)"
)]
fn autoware_scan_ground_is_removed_and_obstacles_kept() {
    let cloud = tandem_pointcloud::read(&data("autoware_ground_test.pcd"), None).unwrap();
    assert_eq!((cloud.width, cloud.height), (1024, 64));
    assert_eq!(cloud.returns().count(), 48_048);
    let scan = perceive_scan(&cloud, &params(1.9)).unwrap();
    let c = ground_check(
        &cloud,
        &scan.labels,
        CHECK_CELL_M,
        CHECK_ABOVE_M,
        CHECK_ON_M,
        CHECK_MIN_POINTS,
    );
    assert!(c.kept_share() >= 0.95, "{c:?}");
    assert!(c.removed_share() >= 0.85, "{c:?}");
}
