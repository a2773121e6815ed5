//! Keyboard driving through a real pseudo-terminal: the tower in raw mode,
//! keys typed as a terminal would send them.
use std::time::Duration;
use tandem_common::msg::Mode;
use tandem_tests::*;

const UP: &str = "\x1b[A";
const LEFT: &str = "\x1b[D";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyboard_takes_control_drives_brakes_and_hands_back() {
    let (ep, logs, _veh, client) = vehicle_with_client("keyboard", "veh-kb").await.unwrap();
    let mut tower = spawn_tower_in_terminal(&ep, "rct-kb", &["--input", "keyboard"], &logs).unwrap();
    assert!(
        tower.wait_for_stdout("keys:", Duration::from_secs(10)).is_some(),
        "help line: {}",
        tower.stdout()
    );
    assert!(
        tower.wait_for_stdout("veh-kb: ", Duration::from_secs(10)).is_some(),
        "status line: {}",
        tower.stdout()
    );

    tower.type_keys("g").unwrap();
    client
        .wait_status("veh-kb", Duration::from_secs(5), |s| {
            s.state
                .as_ref()
                .is_some_and(|st| st.mode == Mode::Remote as i32 && st.grant_holder == "rct-kb")
        })
        .await
        .expect("g takes control");

    // Three pedal steps (1.5 m/s²) and five steering steps left (0.10 rad).
    tower.type_keys(&UP.repeat(3)).unwrap();
    tower.type_keys(&LEFT.repeat(5)).unwrap();
    let s = client
        .wait_status("veh-kb", Duration::from_secs(5), |s| {
            s.state
                .as_ref()
                .is_some_and(|st| (st.steering_rad - 0.10).abs() < 0.005 && st.accel_mps2 > 1.0)
        })
        .await
        .expect("arrow keys steer and accelerate");
    assert_eq!(s.state.unwrap().mode, Mode::Remote as i32);

    tower.type_keys(" ").unwrap();
    client
        .wait_status("veh-kb", Duration::from_secs(5), |s| {
            s.state.as_ref().is_some_and(|st| st.speed_mps == 0.0)
        })
        .await
        .expect("space brakes to standstill");

    tower.type_keys("r").unwrap();
    client
        .wait_status("veh-kb", Duration::from_secs(5), |s| {
            s.state
                .as_ref()
                .is_some_and(|st| st.mode == Mode::Autonomous as i32 && st.grant_holder.is_empty())
        })
        .await
        .expect("r hands back to autonomy");

    tower.type_keys("q").unwrap();
    let status = tower.wait_exit(Duration::from_secs(5)).expect("q quits");
    assert!(status.success(), "{}", tower.stdout());
    assert!(tower.stdout().contains("SUMMARY "), "{}", tower.stdout());
}
