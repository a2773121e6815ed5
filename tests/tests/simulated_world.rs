//! The simulated world through the real binaries: `vehicle simulate` runs
//! scenarios headless and reports; `vehicle run --scenario` drives one in
//! real time with Zenoh up and reports collisions and distances.
use std::process::Command;
use std::time::Duration;
use tandem_tests::{bin_path, log_dir, repo_root, spawn_vehicle, Endpoints};

fn simulate(args: &[&str]) -> serde_json::Value {
    let out = Command::new(bin_path("vehicle").unwrap())
        .arg("simulate")
        .args(args)
        .current_dir(repo_root())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("a JSON report")
}

#[test]
fn simulate_reports_the_crossing_runs() {
    let none = simulate(&["--scenario", "crossing", "--pedestrians", "0"]);
    assert_eq!(none["objects"], 0);
    assert_eq!(none["goal_reached"], true);
    let t = none["sim_time_s"].as_f64().unwrap();
    assert!(
        (17.0..25.0).contains(&t),
        "no-pedestrian run took {t} s (paper: 19.4 s)"
    );
    assert!(none["collisions"].as_array().unwrap().is_empty());
    assert!(none["lidar_scans"].as_u64().unwrap() >= 170, "{}", none["lidar_scans"]);
    let four = simulate(&["--scenario", "crossing", "--pedestrians", "4", "--duration-s", "10"]);
    assert_eq!(four["objects"], 4);
    assert!(four["min_distance_m"]["pedestrian"].as_f64().is_some());
    let again = simulate(&["--scenario", "crossing", "--pedestrians", "4", "--duration-s", "10"]);
    assert_eq!(four["min_distance_m"], again["min_distance_m"], "same seed, same run");
    let other = simulate(&[
        "--scenario",
        "crossing",
        "--pedestrians",
        "4",
        "--duration-s",
        "10",
        "--sim-seed",
        "99",
    ]);
    assert_ne!(
        four["min_distance_m"], other["min_distance_m"],
        "another seed, another run"
    );
}

#[test]
fn the_agent_runs_a_scenario_and_reports_distances() {
    let ep = Endpoints::new();
    let logs = log_dir("agent-scenario");
    let mut veh = spawn_vehicle(&ep, "veh-s", &["--scenario", "urban-crowd", "--duration-s", "3"], &logs).unwrap();
    veh.wait_exit(Duration::from_secs(30))
        .expect("the agent exits after 3 s");
    let s = veh.summary().expect("a SUMMARY line");
    assert_eq!(s["scenario"], "urban-crowd");
    assert_eq!(s["sim_seed"], 23);
    for class in ["pedestrian", "cyclist", "car"] {
        let d = s["min_distance_m"][class].as_f64();
        assert!(d.is_some_and(|d| d >= 0.0), "{class}: {s}");
    }
    assert!(s["distance_m"].as_f64().unwrap() > 1.0, "{s}");
}
