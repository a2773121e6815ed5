//! Our Euclidean clustering against PCL's, on real scans nobody here
//! produced (`../shared/data/lidar`): the obstacle returns of each scan
//! (ground removed by our filter at the configured parameters) clustered by
//! `pcl::EuclideanClusterExtraction` (PCL 1.13's `pcl_cluster_extraction`,
//! Debian's `pcl-tools`) and by `tandem_perception::cluster::euclidean_clusters`
//! with the same tolerance and size limits (Autoware's 0.7 m, 10, 3000)
//! give the same clusters, point for point. Timing is in
//! `tandem-bench perception`, not here.
#![cfg_attr(not(all(pcl, shared_lidar)), allow(unused))]
use tandem_perception::cluster::euclidean_clusters;
use tandem_tests::pcl;

/// Clusters both ways and asserts they are the same sets of points; returns
/// the cluster count.
fn same_clusters_as_pcl(name: &str, sensor_height_m: f32) -> usize {
    let params = pcl::perception_params().unwrap();
    let points = pcl::obstacle_points(&tandem_tests::shared_lidar(name), &params, sensor_height_m).unwrap();
    assert!(points.len() > 1000, "{name}: only {} obstacle returns", points.len());
    let c = &params.cluster;
    let dir = std::env::temp_dir().join(format!("tandem-pcl-{}-{name}", std::process::id()));
    let theirs = pcl::clusters(&points, c.tolerance_m, c.min_points, c.max_points, &dir).unwrap();
    let ours = euclidean_clusters(&points, c.tolerance_m, c.min_points, c.max_points);
    assert!(
        ours.len() >= 5,
        "{name}: {} clusters is too few to compare anything",
        ours.len()
    );
    let only_ours = ours.iter().filter(|k| !theirs.clusters.contains(k)).count();
    let only_theirs = theirs.clusters.iter().filter(|k| !ours.contains(k)).count();
    assert_eq!(
        (only_ours, only_theirs),
        (0, 0),
        "{name}: {} clusters here, {} in PCL; {only_ours} only here, {only_theirs} only in PCL (files in {})",
        ours.len(),
        theirs.clusters.len(),
        dir.display()
    );
    assert_eq!(ours, theirs.clusters);
    let _ = std::fs::remove_dir_all(&dir);
    ours.len()
}

/// KITTI 000008 (17,238 returns, six labelled cars): the same clusters as
/// PCL's, point for point.
#[test]
#[cfg_attr(
    not(all(pcl, shared_lidar)),
    ignore = "needs pcl_cluster_extraction (Debian package pcl-tools) and ../shared/data/lidar"
)]
fn kitti_scan_clusters_are_pcls() {
    let n = same_clusters_as_pcl("kitti_000008.bin", 1.73);
    eprintln!("kitti_000008: {n} clusters, the same as PCL's");
}

/// Autoware's 64×1024 ground-filter test scan: the same clusters as PCL's,
/// point for point.
#[test]
#[cfg_attr(
    not(all(pcl, shared_lidar)),
    ignore = "needs pcl_cluster_extraction (Debian package pcl-tools) and ../shared/data/lidar"
)]
fn autoware_scan_clusters_are_pcls() {
    let n = same_clusters_as_pcl("autoware_ground_test.pcd", 1.9);
    eprintln!("autoware_ground_test: {n} clusters, the same as PCL's");
}
