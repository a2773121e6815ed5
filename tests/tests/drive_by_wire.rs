//! Drive-by-wire through the real binaries: the vehicle agent mirrors its
//! CAN traffic onto a UDP multicast bus (python-can's format) and accepts
//! frames from it; `vehicle can dump` and `vehicle can send` are the other
//! processes on that bus.
use std::time::Duration;
use tandem_common::msg::{Mode, Status};
use tandem_tests::{bin_path, free_port, log_dir, spawn_tower, spawn_vehicle, Client, Endpoints, Proc};

fn mode(s: &Status) -> i32 {
    s.state.as_ref().map(|st| st.mode).unwrap_or_default()
}

fn holder(s: &Status) -> String {
    s.state.as_ref().map(|st| st.grant_holder.clone()).unwrap_or_default()
}

fn udp_bus(port: u16) -> String {
    // TTL 0: the datagrams never leave this host.
    format!("dbw.bus={{ kind = \"udp\", group = \"239.74.163.2\", port = {port}, interface = \"127.0.0.1\", ttl = 0 }}")
}

fn can_tool(name: &str, args: &[String], logs: &std::path::Path) -> Proc {
    let mut a = vec!["can".to_string()];
    a.extend(args.iter().cloned());
    Proc::spawn(name, &bin_path("vehicle").unwrap(), &a, logs).unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn driver_override_on_the_bus_takes_the_vehicle_from_the_tower() {
    let ep = Endpoints::new();
    let logs = log_dir("dbw-override");
    let port = free_port();
    let bus = format!("udp:{port}");
    let veh = spawn_vehicle(&ep, "veh-d", &["--set", &udp_bus(port)], &logs).unwrap();
    let _tower = spawn_tower(
        &ep,
        "rct-d",
        &["--input", "virtual-operator", "--acquire-after-s", "0"],
        &logs,
    )
    .unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-d", Duration::from_secs(20), |s| {
            mode(s) == Mode::Remote as i32 && holder(s) == "rct-d"
        })
        .await
        .unwrap();
    // Another process on the bus sees the agent's traffic, decoded.
    let mut dump = can_tool(
        "dump",
        &[
            "dump".into(),
            "--bus".into(),
            bus.clone(),
            "--duration-s".into(),
            "4".into(),
        ],
        &logs,
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The emulated safety driver grabs the wheel for 1.5 s.
    let mut send = can_tool(
        "send",
        &[
            "send".into(),
            "SIM_DRIVER_INPUT".into(),
            "OVERRIDE=1".into(),
            "--bus".into(),
            bus.clone(),
            "--repeat".into(),
            "150".into(),
            "--period-ms".into(),
            "10".into(),
        ],
        &logs,
    );
    let s = client
        .wait_status("veh-d", Duration::from_secs(5), |s| mode(s) == Mode::Manual as i32)
        .await
        .unwrap();
    assert_eq!(holder(&s), "", "the tower lost the grant");
    // While Manual, the tower's attempts to take control are refused.
    tokio::time::sleep(Duration::from_millis(800)).await;
    let s = client.status("veh-d").await.unwrap();
    assert_eq!(mode(&s), Mode::Manual as i32);
    let d = s.diagnostics.clone().unwrap();
    let dbw = |n: &str| d.dbw.iter().find(|c| c.name == n).map(|c| c.count).unwrap_or(0);
    assert_eq!(dbw("box.mode.driveroverride"), 1, "{:?}", d.dbw);
    assert_eq!(dbw("driver.checksum_errors"), 0, "{:?}", d.dbw);
    send.wait_exit(Duration::from_secs(10)).expect("can send finishes");
    // Released: SafeStop, standing, until someone resumes.
    let s = client
        .wait_status("veh-d", Duration::from_secs(5), |s| mode(s) == Mode::SafeStop as i32)
        .await
        .unwrap();
    assert!(
        s.mode_changes.iter().any(|m| m.reason == "driver released"),
        "{:?}",
        s.mode_changes
    );
    dump.wait_exit(Duration::from_secs(10)).expect("can dump finishes");
    let out = dump.stdout();
    for needle in [
        "MB_STEER_CMD",
        "MB_LONG_CMD",
        "MB_STATUS",
        "MB_WHEEL_SPEEDS",
        "SIM_DRIVER_INPUT",
        "CONTROL_MODE=2",
    ] {
        assert!(
            out.contains(needle),
            "dump lacks {needle}:\n{}",
            &out[..out.len().min(3000)]
        );
    }
    assert!(!out.contains("CHECKSUM MISMATCH"), "{out}");
    drop(veh);
}

#[test]
fn can_send_refuses_out_of_range_values_and_names_the_signal() {
    let out = std::process::Command::new(bin_path("vehicle").unwrap())
        .args(["can", "send", "MB_STEER_CMD", "STEER_ANGLE_TARGET=20", "--bus", "udp:1"])
        .current_dir(tandem_tests::repo_root())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("STEER_ANGLE_TARGET"), "{err}");
}

#[test]
fn vehicle_run_drives_the_crossing_through_the_ecu_emulator_like_the_direct_path() {
    let logs = log_dir("dbw-crossing");
    let mut procs = Vec::new();
    for (name, enabled) in [("direct", "false"), ("dbw", "true")] {
        let ep = Endpoints::new();
        let args = [
            "--scenario",
            "crossing",
            "--pedestrians",
            "0",
            "--exit-at-goal",
            "--duration-s",
            "45",
            "--set",
            &format!("dbw.enabled={enabled}"),
        ];
        procs.push((name, spawn_vehicle(&ep, &format!("veh-{name}"), &args, &logs).unwrap()));
    }
    let mut sums = Vec::new();
    for (name, p) in &mut procs {
        p.wait_exit(Duration::from_secs(60))
            .expect("the agent exits at the goal");
        let s = p.summary().unwrap_or_else(|| panic!("{name}: no SUMMARY"));
        assert_eq!(s["goal_reached"], true, "{name}: {s}");
        assert!(s["collisions"].as_array().unwrap().is_empty(), "{name}: {s}");
        sums.push(s);
    }
    let num = |s: &serde_json::Value, k: &str| s[k].as_f64().unwrap();
    let (direct, dbw) = (&sums[0], &sums[1]);
    assert!(
        (num(direct, "duration_s") - num(dbw, "duration_s")).abs() < 1.5,
        "direct {direct}\ndbw {dbw}"
    );
    assert!((num(direct, "distance_m") - num(dbw, "distance_m")).abs() < 1.0);
    assert!(
        direct["dbw"].as_object().unwrap().is_empty(),
        "no drive-by-wire on the direct path"
    );
    let c = |k: &str| dbw["dbw"][k].as_u64().unwrap_or(0);
    assert!(c("driver.frames_sent") > 3000, "{dbw}");
    assert!(c("ecu.accepted") > 3000, "{dbw}");
    for bad in [
        "driver.checksum_errors",
        "ecu.checksum_errors",
        "ecu.counter_errors",
        "ecu.timeouts",
    ] {
        assert_eq!(c(bad), 0, "{bad}: {dbw}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_on_the_bus_is_counted_and_the_vehicle_drives_on() {
    let ep = Endpoints::new();
    let logs = log_dir("dbw-garbage");
    let port = free_port();
    let _veh = spawn_vehicle(&ep, "veh-g", &["--set", &udp_bus(port)], &logs).unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-g", Duration::from_secs(20), |s| {
            s.state.as_ref().is_some_and(|st| st.speed_mps > 1.0)
        })
        .await
        .unwrap();
    // Datagrams that are not python-can messages, to the bus port on
    // loopback (the agent's bus socket receives unicast there too).
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    for junk in [&b"\x93\x01\x02"[..], b"", b"not msgpack at all", &[0xFF; 300]] {
        sock.send_to(junk, ("127.0.0.1", port)).unwrap();
    }
    let s = client
        .wait_status("veh-g", Duration::from_secs(5), |s| {
            s.diagnostics.as_ref().is_some_and(|d| {
                d.decode_errors
                    .iter()
                    .any(|c| c.name.starts_with("dbw-bus") && c.count >= 3)
            })
        })
        .await
        .unwrap();
    assert_eq!(mode(&s), Mode::Autonomous as i32, "{:?}", s.mode_changes);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let s = client.status("veh-g").await.unwrap();
    assert!(s.state.unwrap().speed_mps > 1.0, "still driving");
}
