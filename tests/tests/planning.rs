//! The planner in the real agent: `vehicle run` publishes T-MPC++'s plans on
//! the plan key at the replanning rate while it drives among pedestrians.
use std::time::{Duration, Instant};
use tandem_common::keys;
use tandem_common::msg::PlanSet;
use tandem_tests::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_agent_publishes_tmpc_plans_at_the_replanning_rate() {
    let ep = Endpoints::new();
    let logs = log_dir("planning");
    let _veh = spawn_vehicle(&ep, "veh-p", &["--scenario", "crossing", "--pedestrians", "2"], &logs).unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-p", Duration::from_secs(20), |_| true)
        .await
        .unwrap();
    let mut plans = client.subscribe::<PlanSet>(keys::plan("veh-p").key).await.unwrap();
    let start = Instant::now();
    let mut got = Vec::new();
    while start.elapsed() < Duration::from_secs(4) {
        if let Ok(Some((p, _))) = tokio::time::timeout(Duration::from_millis(500), plans.recv()).await {
            got.push(p);
        }
    }
    // 10 Hz for 4 s; generous for a loaded debug build.
    assert!(got.len() >= 15, "{} plans in 4 s", got.len());
    for p in &got {
        assert_eq!(p.planner, "tmpc");
        let c = p.chosen.as_ref().expect("chosen trajectory");
        assert_eq!(c.poses.len(), 36, "N + 1 states");
        assert_eq!(c.speeds_mps.len(), 36);
        assert!((p.dt_s - 0.2).abs() < 1e-9);
        assert!(p.planner_ms > 0.0);
        assert!(p.braking || !c.class_label.is_empty());
    }
    let times: Vec<f64> = got.iter().map(|p| p.t0_s).collect();
    assert!(times.windows(2).all(|w| w[1] > w[0]), "plans in order");
    assert!(got.iter().any(|p| !p.alternatives.is_empty()), "alternatives published");
}
