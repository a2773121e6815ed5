//! End-to-end remote driving: the real `vehicle` and `tower` binaries as
//! processes on loopback, each test with its own ports.
use std::time::{Duration, Instant};
use tandem_common::msg::{Mode, Status};
use tandem_tests::*;

fn mode(s: &Status) -> i32 {
    s.state.as_ref().map(|s| s.mode).unwrap_or(0)
}
fn speed(s: &Status) -> f64 {
    s.state.as_ref().map(|s| s.speed_mps).unwrap_or(0.0)
}
fn holder(s: &Status) -> String {
    s.state.as_ref().map(|s| s.grant_holder.clone()).unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tower_discovers_vehicle_in_under_2_s() {
    let (ep, logs, _veh, _client) = vehicle_with_client("discovery", "veh-d").await.unwrap();
    let mut tower = spawn_tower(&ep, "rct-d", &["--duration-s", "3"], &logs).unwrap();
    let seen = tower.wait_for_log("vehicle discovered", Duration::from_secs(5));
    assert!(
        tower.wait_exit(Duration::from_secs(10)).is_some_and(|s| s.success()),
        "{}",
        tower.stderr()
    );
    let after = seen.expect("tower never discovered the vehicle");
    let summary = tower.summary().expect("tower summary");
    let in_process_ms = summary["discovery_ms"].as_f64().unwrap();
    assert!(
        in_process_ms < 2000.0,
        "discovery took {in_process_ms} ms after session start"
    );
    assert!(
        after < Duration::from_secs(2),
        "discovery seen {after:?} after process start"
    );
    assert!(
        tower.stdout().contains("veh-d: Autonomous"),
        "status line: {}",
        tower.stdout()
    );
    // The vehicle drives with T-MPC++ by default; the tower shows its class
    // ("free": no obstacle to pass on the empty track).
    assert_eq!(summary["planner"], "tmpc", "{summary}");
    assert!(
        summary["plan_classes"].as_object().is_some_and(|m| !m.is_empty()),
        "plan classes shown: {summary}"
    );
    assert!(tower.stdout().contains("plan tmpc "), "status line: {}", tower.stdout());
    assert!(
        summary["rtt_samples"].as_u64().unwrap() >= 1,
        "round-trip probes: {summary}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn granted_tower_steers_the_vehicle() {
    let ep = Endpoints::new();
    let logs = log_dir("steer");
    let _veh = spawn_vehicle(&ep, "veh-s", &[], &logs).unwrap();
    let script = logs.join("steer.txt");
    std::fs::write(&script, "# t_s steering_rad accel_mps2\n0 0.20 1.0\n1.5 0.20 0.0\n").unwrap();
    let _tower = spawn_tower(
        &ep,
        "rct-s",
        &["--input", "script", "--script", script.to_str().unwrap()],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-s", Duration::from_secs(20), |s| {
            mode(s) == Mode::Remote as i32 && holder(s) == "rct-s"
        })
        .await
        .unwrap();
    // Steering rate limit 0.6 rad/s: 0.2 rad is reached well within 3 s.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let s = client.status("veh-s").await.unwrap();
    let st = s.state.clone().unwrap();
    assert_eq!(st.mode, Mode::Remote as i32);
    assert!((st.steering_rad - 0.20).abs() < 0.01, "steering {}", st.steering_rad);
    assert!(st.speed_mps > 0.5, "speed {}", st.speed_mps);
    let expected_yaw_rate = st.speed_mps * st.steering_rad.tan() / 2.70;
    assert!(
        (st.yaw_rate_radps - expected_yaw_rate).abs() < 0.05,
        "yaw rate {} vs {}",
        st.yaw_rate_radps,
        expected_yaw_rate
    );
    let d = s.diagnostics.unwrap();
    assert!(d.commands_applied > 100, "applied {}", d.commands_applied);
    assert_eq!(rejected_total(&d), 0, "{:?}", d.rejected_commands);
}

fn rejected_total(d: &tandem_common::msg::Diagnostics) -> u64 {
    d.rejected_commands.iter().map(|c| c.count).sum()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_tower_means_safe_stop_then_a_restarted_tower_drives_again() {
    let ep = Endpoints::new();
    let logs = log_dir("kill");
    let _veh = spawn_vehicle(&ep, "veh-k", &[], &logs).unwrap();
    let mut tower = spawn_tower(
        &ep,
        "rct-k",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    let mut states = client.states("veh-k").await.unwrap();
    let s = client
        .wait_status("veh-k", Duration::from_secs(20), |s| {
            mode(s) == Mode::Remote as i32 && speed(s) > 2.0
        })
        .await
        .unwrap();
    let deadman_ms = s.deadman_ms as f64;
    while states.try_recv().is_ok() {}
    let killed = Instant::now();
    tower.kill9();

    let mut safe_stop_at = None;
    while let Ok(Some((st, at))) = tokio::time::timeout(Duration::from_secs(3), states.recv()).await {
        if st.mode == Mode::SafeStop as i32 {
            safe_stop_at = Some(at);
            break;
        }
    }
    let seen = safe_stop_at
        .expect("no SafeStop within 3 s of the kill")
        .duration_since(killed);
    eprintln!("kill → SafeStop seen after {:.1} ms", seen.as_secs_f64() * 1000.0);
    // The last command left at most one command period before the kill;
    // state is published every 20 ms. So kill → SafeStop seen ≤ deadman + 100 ms.
    assert!(
        seen.as_secs_f64() * 1000.0 <= deadman_ms + 100.0,
        "SafeStop seen {seen:?} after the kill"
    );

    let s = client
        .wait_status("veh-k", Duration::from_secs(10), |s| s.standstill_t_s > 0.0)
        .await
        .expect("standstill after SafeStop");
    // The deadman counts from the last applied command's send time.
    let from_last_cmd_ms = (s.safe_stop_t_s - s.last_command_sent_t_s) * 1000.0;
    assert!(
        from_last_cmd_ms >= deadman_ms - 1.0 && from_last_cmd_ms <= deadman_ms + 100.0,
        "last command sent → SafeStop {from_last_cmd_ms} ms"
    );
    assert!(s.last_command_sent_t_s <= s.last_command_t_s, "sent before it arrived");
    let stop_s = s.standstill_t_s - s.safe_stop_t_s;
    // From ≤ 4.5 m/s at 3 m/s² plus actuator and loop slack.
    assert!(stop_s < 2.5, "SafeStop → standstill {stop_s} s");
    let s = client
        .wait_status("veh-k", Duration::from_secs(2), |s| speed(s) == 0.0)
        .await
        .expect("speed zero");
    // Where the car truly is (the simulated world's), and where it thinks it is.
    let truth = |s: &tandem_common::msg::Status| {
        let st = s.state.clone().unwrap();
        (st.localization.unwrap().sim_truth_pose.unwrap(), st.pose.unwrap())
    };
    let (t0, e0) = truth(&s);
    tokio::time::sleep(Duration::from_secs(1)).await;
    let s = client.status("veh-k").await.unwrap();
    let st = s.state.clone().unwrap();
    assert_eq!(st.mode, Mode::SafeStop as i32, "holds SafeStop");
    assert_eq!(st.speed_mps, 0.0);
    let (t1, e1) = truth(&s);
    assert!((t1.x_m - t0.x_m).hypot(t1.y_m - t0.y_m) < 1e-6, "stationary");
    // NDT keeps matching the standing car: the estimate moves by its noise only.
    assert!(
        (e1.x_m - e0.x_m).hypot(e1.y_m - e0.y_m) < 0.05,
        "the estimate stands too"
    );

    let _tower2 = spawn_tower(
        &ep,
        "rct-k",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs.join("restart"),
    )
    .unwrap();
    client
        .wait_status("veh-k", Duration::from_secs(10), |s| {
            mode(s) == Mode::Remote as i32 && speed(s) > 0.5
        })
        .await
        .expect("restarted tower drives again");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn second_tower_without_the_grant_cannot_move_the_vehicle() {
    let ep = Endpoints::new();
    let logs = log_dir("second");
    let _veh = spawn_vehicle(&ep, "veh-2", &[], &logs).unwrap();
    let _a = spawn_tower(
        &ep,
        "rct-a",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-2", Duration::from_secs(20), |s| {
            holder(s) == "rct-a" && speed(s) > 1.0
        })
        .await
        .unwrap();
    // rct-b asks for control (refused) and rct-c sends hard-right commands anyway.
    let script = logs.join("hard-right.txt");
    std::fs::write(&script, "0 -0.45 2.0\n").unwrap();
    let mut b = spawn_tower(
        &ep,
        "rct-b",
        &[
            "--input",
            "script",
            "--script",
            script.to_str().unwrap(),
            "--duration-s",
            "6",
        ],
        &logs,
    )
    .unwrap();
    let _c = spawn_tower(
        &ep,
        "rct-c",
        &[
            "--input",
            "script",
            "--script",
            script.to_str().unwrap(),
            "--send-without-grant",
        ],
        &logs,
    )
    .unwrap();
    let before = client.status("veh-2").await.unwrap();
    let s = client
        .wait_status("veh-2", Duration::from_secs(10), |s| {
            rejected(s, "not_grant_holder") > rejected(&before, "not_grant_holder") + 100
        })
        .await
        .expect("rct-c's commands rejected and counted");
    let st = s.state.clone().unwrap();
    assert_eq!(holder(&s), "rct-a");
    assert_eq!(st.mode, Mode::Remote as i32);
    assert!(
        st.steering_rad > -0.3,
        "the unauthorised hard-right never reached the wheels: {}",
        st.steering_rad
    );
    assert!(b.wait_exit(Duration::from_secs(10)).is_some());
    let sb = b.summary().expect("rct-b summary");
    assert_eq!(sb["grants"].as_u64(), Some(0), "{sb}");
    assert!(
        sb["refusals"]
            .as_object()
            .unwrap()
            .keys()
            .any(|k| k.contains("held by rct-a")),
        "{sb}"
    );
    assert_eq!(sb["commands_sent"].as_u64(), Some(0));
    let g = s.diagnostics.unwrap().grant_refusals;
    assert!(g.iter().any(|c| c.name == "held_by_other" && c.count >= 1), "{g:?}");
}

/// Two towers started with the same id: the second is told so at start-up
/// and refuses to run; the first drives on.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_tower_with_the_same_id_is_refused_at_start_up() {
    let ep = Endpoints::new();
    let logs = log_dir("same-id");
    let _veh = spawn_vehicle(&ep, "veh-i", &[], &logs).unwrap();
    let _a = spawn_tower(
        &ep,
        "rct-same",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-i", Duration::from_secs(20), |s| {
            holder(s) == "rct-same" && speed(s) > 1.0
        })
        .await
        .unwrap();
    let mut b = spawn_tower(
        &ep,
        "rct-same",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs.join("second"),
    )
    .unwrap();
    let status = b.wait_exit(Duration::from_secs(15)).expect("the second tower exits");
    assert!(!status.success(), "the second tower must not run");
    let err = b.stderr();
    assert!(
        err.contains("another tower with id \"rct-same\""),
        "{}",
        &err[err.len().saturating_sub(2000)..]
    );
    let s = client.status("veh-i").await.unwrap();
    assert_eq!(holder(&s), "rct-same");
    assert_eq!(mode(&s), Mode::Remote as i32, "the first drives on");
    let g = s.diagnostics.unwrap().grant_refusals;
    assert!(
        !g.iter().any(|c| c.name == "bad_token" && c.count > 0),
        "the second never even asked: {g:?}"
    );
}
