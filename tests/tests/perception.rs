//! Perception in the real agent: `vehicle run` with its default `objects =
//! "lidar"` perceives on its own thread and publishes the tracked objects, their
//! covariances and the planner's predictions on the objects key at 10 Hz,
//! labelled as not an oracle, and the thinned obstacle returns of its scans
//! on the points key (most on its map, placed with the NDT + EKF estimate,
//! and labelled so); a headless tower receives both and keeps the
//! bird's-eye view as a PNG with the walkers and the returns drawn; a run
//! on the simulator's truth labels it as the oracle and sends no points.
use std::time::{Duration, Instant};
use tandem_common::keys;
use tandem_common::msg::{ObjectClass, ObstaclePoints, TrackedObjects};
use tandem_tests::*;

/// The objects messages of `vid` over `secs` seconds, and the points
/// messages that came meanwhile.
async fn objects_of(
    ep: &Endpoints,
    vid: &str,
    extra: &[&str],
    secs: u64,
) -> (Vec<TrackedObjects>, Vec<ObstaclePoints>, Proc) {
    let logs = log_dir(&format!("perception-{vid}"));
    let mut args = vec!["--scenario", "crossing", "--pedestrians", "2"];
    args.extend_from_slice(extra);
    let veh = spawn_vehicle(ep, vid, &args, &logs).unwrap();
    let client = Client::connect(ep).await.unwrap();
    client
        .wait_status(vid, Duration::from_secs(20), |_| true)
        .await
        .unwrap();
    let mut sub = client
        .subscribe::<TrackedObjects>(keys::objects(vid).key)
        .await
        .unwrap();
    let mut points = client.subscribe::<ObstaclePoints>(keys::points(vid).key).await.unwrap();
    let start = Instant::now();
    let mut got = Vec::new();
    while start.elapsed() < Duration::from_secs(secs) {
        if let Ok(Some((m, _))) = tokio::time::timeout(Duration::from_millis(500), sub.recv()).await {
            got.push(m);
        }
    }
    let mut pts = Vec::new();
    while let Ok((p, _)) = points.try_recv() {
        pts.push(p);
    }
    (got, pts, veh)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_agent_publishes_lidar_tracks_with_predictions_and_labels_the_oracle() {
    let ep = Endpoints::new();
    // The default inputs: LiDAR perception.
    let (got, pts, veh) = objects_of(&ep, "veh-o", &[], 5).await;
    // 2 Hz for 5 s.
    assert!(pts.len() >= 5, "{} points messages in 5 s", pts.len());
    // Localized on its map: most returns (the street's facades, poles,
    // trees) lie on it, placed with the estimate; the walkers do not.
    for p in &pts {
        assert_eq!(p.on_map.len(), p.dx_cm.len(), "one label per point");
        let on = p.on_map.iter().filter(|b| **b).count();
        assert!(
            on * 2 > p.on_map.len() && on < p.on_map.len(),
            "{on} of {} on the map",
            p.on_map.len()
        );
    }
    // 10 Hz for 5 s; generous for a loaded debug build.
    assert!(got.len() >= 20, "{} objects messages in 5 s", got.len());
    let times: Vec<f64> = got.iter().map(|m| m.t_s).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "in order");
    for m in &got {
        assert_eq!(m.inputs, "objects=lidar;ego=ndt-ekf");
        assert!(!m.oracle, "LiDAR tracks are not the oracle");
    }
    let objects: Vec<_> = got.iter().flat_map(|m| m.objects.iter()).collect();
    assert!(!objects.is_empty(), "no object tracked in 5 s");
    for o in &objects {
        assert!(o.id > 2_000_000, "id {} is not a track's", o.id);
        assert!(o.cov_xx > 0.0 && o.cov_yy > 0.0 && o.cov_xx * o.cov_yy > o.cov_xy * o.cov_xy);
    }
    assert!(
        objects.iter().any(|o| o.class == ObjectClass::Pedestrian as i32),
        "the detector merge names the walkers"
    );
    let predicted: Vec<_> = objects.iter().filter(|o| !o.prediction.is_empty()).collect();
    assert!(!predicted.is_empty(), "the planner predicts the tracked walkers");
    for o in &predicted {
        assert_eq!(o.prediction.len(), 36, "N + 1 steps");
        assert!(
            o.prediction.windows(2).all(|w| w[1].cov_xx >= w[0].cov_xx),
            "uncertainty grows"
        );
    }
    assert!(got.iter().any(|m| m.prediction_dt_s > 0.0));

    // The tower's bird's-eye view of the same vehicle.
    let logs = log_dir("perception-tower");
    std::fs::create_dir_all(&logs).unwrap();
    let png = logs.join("bev.png");
    let args = ["--headless", "--duration-s", "4", "--bev-png", png.to_str().unwrap()];
    let mut tower = spawn_tower(&ep, "rct-bev", &args, &logs).unwrap();
    assert!(
        tower.wait_exit(Duration::from_secs(30)).is_some(),
        "the tower exits after its duration"
    );
    let summary = tower.summary().expect("tower summary");
    assert!(summary["objects_received"].as_u64().unwrap() >= 15, "{summary}");
    assert_eq!(summary["objects_oracle"].as_u64(), Some(0), "{summary}");
    assert_eq!(summary["objects_decode_errors"].as_u64(), Some(0), "{summary}");
    // 2 Hz for 4 s.
    assert!(summary["points_received"].as_u64().unwrap() >= 4, "{summary}");
    assert_eq!(summary["points_decode_errors"].as_u64(), Some(0), "{summary}");
    assert!(summary["bev_written"].as_u64().unwrap() >= 2, "{summary}");
    let img = image::open(&png).expect("the view is a PNG").to_rgb8();
    assert_eq!(img.dimensions(), (900, 900));
    // Walkers are drawn in the pedestrian green of tandem_tower::bev.
    let green = img.pixels().filter(|p| p.0 == [44, 160, 44]).count();
    assert!(green > 20, "{green} walker pixels in {}", png.display());
    // The walkers' returns in tandem_tower::bev::POINT_COLOUR, the street's
    // (on the vehicle's map) in MAP_POINT_COLOUR.
    let dots = img.pixels().filter(|p| p.0 == [20, 20, 120]).count();
    assert!(dots > 10, "{dots} point pixels in {}", png.display());
    let on_map = img.pixels().filter(|p| p.0 == [165, 150, 135]).count();
    assert!(on_map > 100, "{on_map} map point pixels in {}", png.display());
    drop(veh);

    let (truth, pts, _veh) = objects_of(&Endpoints::new(), "veh-t", &["--set", "autonomy.objects=sim-truth"], 2).await;
    assert!(pts.is_empty(), "no points without LiDAR perception");
    assert!(truth.len() >= 5, "{} objects messages in 2 s", truth.len());
    for m in &truth {
        assert!(
            m.oracle && m.inputs.contains("objects=sim-truth(oracle)"),
            "{}",
            m.inputs
        );
        assert!(m.objects.iter().all(|o| o.id < 1_000_000 && o.cov_xx == 0.0));
    }
}
