//! The agent's `can` vehicle backend end to end: `vehicle ecu-emulator`
//! (the Movebox box in front of the simulated car's dynamics) runs as its
//! own process on a UDP multicast CAN bus; `vehicle run` with
//! `vehicle.backend = "can"` takes the ego's speed, steering and mode from
//! the box's status frames on that bus and sends its commands there; a tower
//! takes control and drives. The car moves only through the bus: the
//! emulator reports the commands it applied and the distance it drove, and
//! when it stops, the agent loses the status stream and stops the vehicle.
use std::time::Duration;
use tandem_common::msg::{Mode, Status};
use tandem_tests::{bin_path, free_port, log_dir, spawn_tower, spawn_vehicle, Client, Endpoints, Proc};

fn mode(s: &Status) -> i32 {
    s.state.as_ref().map(|st| st.mode).unwrap_or_default()
}

fn speed(s: &Status) -> f64 {
    s.state.as_ref().map(|st| st.speed_mps).unwrap_or_default()
}

fn holder(s: &Status) -> String {
    s.state.as_ref().map(|st| st.grant_holder.clone()).unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tower_drives_a_car_behind_a_can_bus_and_losing_the_bus_stops_it() {
    let ep = Endpoints::new();
    let logs = log_dir("can-backend");
    let port = free_port();
    let mut ecu = Proc::spawn(
        "ecu",
        &bin_path("vehicle").unwrap(),
        &[
            "ecu-emulator".into(),
            "--bus".into(),
            format!("udp:{port}"),
            "--duration-s".into(),
            "90".into(),
        ],
        &logs,
    )
    .unwrap();
    assert!(
        ecu.wait_for_log("ECU emulator running", Duration::from_secs(20))
            .is_some(),
        "ECU emulator did not start: {}",
        ecu.stderr()
    );
    // TTL 0: the datagrams never leave this host.
    let bus = format!(
        "dbw.bus={{ kind = \"udp\", group = \"239.74.163.2\", port = {port}, interface = \"127.0.0.1\", ttl = 0 }}"
    );
    let veh = spawn_vehicle(
        &ep,
        "veh-c",
        &["--set", "vehicle.backend=\"can\"", "--set", &bus],
        &logs,
    )
    .unwrap();
    assert!(
        veh.wait_for_log("vehicle backend: can", Duration::from_secs(30))
            .is_some(),
        "the agent does not say it drives over CAN: {}",
        veh.stderr()
    );
    let _tower = spawn_tower(
        &ep,
        "rct-c",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-c", Duration::from_secs(30), |s| {
            mode(s) == Mode::Remote as i32 && holder(s) == "rct-c"
        })
        .await
        .expect("the tower takes control");
    let s = client
        .wait_status("veh-c", Duration::from_secs(20), |s| speed(s) > 0.8)
        .await
        .expect("the car drives: its measured speed comes from the status frames");
    assert_eq!(mode(&s), Mode::Remote as i32);
    tokio::time::sleep(Duration::from_secs(2)).await;

    // The box goes silent: the agent's driver times out and stops the car.
    ecu.terminate();
    assert!(
        ecu.wait_exit(Duration::from_secs(5)).is_some(),
        "the emulator exits on SIGTERM"
    );
    let report = ecu
        .summary()
        .unwrap_or_else(|| panic!("no SUMMARY from the emulator: {}", ecu.stdout()));
    let num = |k: &str| report[k].as_f64().unwrap_or_else(|| panic!("{k} in {report}"));
    assert!(
        num("frames_received") > 100.0,
        "the agent's command frames reached the box: {report}"
    );
    assert!(num("autonomous_cycles") > 100.0, "the box applied them: {report}");
    assert!(num("distance_m") > 1.0, "the emulated car drove: {report}");
    assert_eq!(report["ecu"]["checksum_errors"].as_u64(), Some(0), "{report}");
    let s = client
        .wait_status("veh-c", Duration::from_secs(5), |s| mode(s) == Mode::SafeStop as i32)
        .await
        .expect("losing the status stream stops the vehicle");
    assert_eq!(holder(&s), "", "nobody keeps a grant on a vehicle it cannot drive");
}
