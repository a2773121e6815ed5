//! Our NDT against PCL's, on real scans nobody here produced
//! (`../shared/data/lidar`): each scan is its own map, and 12 scans per
//! file are a random half of its returns with 2 cm noise, moved by a known
//! random transform (±0.5 m, ±3° yaw) and downsampled as the agent does.
//! PCL 1.13's `pcl_ndt3d` (`pcl::NormalDistributionsTransform`) and
//! `tandem_localization::NdtMatcher`, from the same identity guess with the
//! same resolution, step size, outlier ratio and iteration limit, end
//! within 2 cm and 0.1° of each other on every one of the 24 pairs.
//!
//! Termination is set tight on both sides (ours: a step under 1e-3; PCL:
//! a step translation under 1 mm), because PCL 1.13 compares the squared
//! step translation with its epsilon: at Autoware's 0.01 it stops after the
//! first 0.1 step. Timing is in `tandem-bench ndt`, not here.
#![cfg_attr(not(all(pcl_ndt, shared_lidar)), allow(unused))]
use tandem_localization::{NdtMap, NdtMatcher};
use tandem_tests::pcl_ndt::{self, PclNdtParams};

/// Registers every case both ways; returns the worst (m, °) disagreement.
fn agrees_with_pcl(file: &str, seed: u64) -> (f64, f64) {
    let params = pcl_ndt::localization_params().unwrap();
    let cloud = tandem_pointcloud::read(&tandem_tests::shared_lidar(file), None).unwrap();
    let cases = pcl_ndt::cases_from_scan(file, &cloud, 12, seed, params.scan_leaf_m);
    let mut ndt = params.ndt;
    ndt.max_iterations = 100;
    ndt.transformation_epsilon_m = 1e-3;
    let pcl_params = PclNdtParams {
        resolution_m: params.map.resolution_m,
        step_size: ndt.step_size_m,
        epsilon: 1e-6,
        iterations: ndt.max_iterations,
    };
    let map = NdtMap::build(&pcl_ndt::as_f64(&cases[0].map), params.map).unwrap();
    let matcher = NdtMatcher::new(map, ndt).unwrap();
    let dir = std::env::temp_dir().join(format!("tandem-pcl-ndt-{}-{file}", std::process::id()));
    let mut worst = (0.0f64, 0.0f64);
    for case in &cases {
        let ours = matcher
            .align(&pcl_ndt::as_f64(&case.scan), &nalgebra::Isometry3::identity())
            .unwrap();
        let theirs = pcl_ndt::ndt(&case.map, Some(&case.scan), &pcl_params, &dir).unwrap();
        let (dt, da) = pcl_ndt::pose_error(&ours.pose, &theirs.pose);
        let (et, ea) = pcl_ndt::pose_error(&ours.pose, &case.truth);
        let (pt, pa) = pcl_ndt::pose_error(&theirs.pose, &case.truth);
        eprintln!(
            "{}: {} scan points; ours vs PCL {:.4} m {:.4}°; to truth: ours {:.4} m {:.3}° ({} iterations), PCL {:.4} m {:.3}°",
            case.name,
            case.scan.len(),
            dt,
            da.to_degrees(),
            et,
            ea.to_degrees(),
            ours.iterations,
            pt,
            pa.to_degrees()
        );
        assert!(
            dt <= 0.02 && da.to_degrees() <= 0.1,
            "{}: ours and PCL's differ by {dt:.4} m and {:.4}° (files in {})",
            case.name,
            da.to_degrees(),
            dir.display()
        );
        worst = (worst.0.max(dt), worst.1.max(da.to_degrees()));
    }
    let _ = std::fs::remove_dir_all(&dir);
    worst
}

/// Autoware's dense 64×1024 scan: 12 pairs, every one within 2 cm / 0.1° of PCL.
#[test]
#[cfg_attr(
    not(all(pcl_ndt, shared_lidar)),
    ignore = "needs pcl_ndt3d (Debian package pcl-tools) and ../shared/data/lidar"
)]
fn autoware_scan_registers_as_pcl_does() {
    let w = agrees_with_pcl("autoware_ground_test.pcd", 11);
    eprintln!(
        "autoware_ground_test: worst disagreement with PCL {:.4} m, {:.4}°",
        w.0, w.1
    );
}

/// KITTI 000008: 12 pairs, every one within 2 cm / 0.1° of PCL.
#[test]
#[cfg_attr(
    not(all(pcl_ndt, shared_lidar)),
    ignore = "needs pcl_ndt3d (Debian package pcl-tools) and ../shared/data/lidar"
)]
fn kitti_scan_registers_as_pcl_does() {
    let w = agrees_with_pcl("kitti_000008.bin", 12);
    eprintln!("kitti_000008: worst disagreement with PCL {:.4} m, {:.4}°", w.0, w.1);
}
