//! Remote assistance end to end: the real `vehicle` on `blocked-lane`, a
//! tower whose virtual operator answers the vehicle's request, passes the
//! construction zone on the opposing lane and hands back, and a second
//! tower that only watches.
use serde_json::Value;
use std::time::Duration;
use tandem_tests::*;

/// The blocked-lane story with the given vehicle arguments: the vehicle's
/// summary, the driving tower's and the watching tower's.
fn blocked_lane(name: &str, vehicle_extra: &[&str]) -> (Value, Value, Value, String, std::path::PathBuf) {
    let ep = Endpoints::new();
    let logs = log_dir(name);
    let mut args = vec!["--scenario", "blocked-lane", "--exit-at-goal", "--duration-s", "150"];
    args.extend_from_slice(vehicle_extra);
    let mut veh = spawn_vehicle(&ep, "veh-a", &args, &logs).unwrap();
    let route = [
        "--set",
        "virtual_operator.map=\"maps/tandem_town.osm\"",
        "--set",
        "virtual_operator.route=[2001, 2002, 2003, 2004]",
    ];
    let mut driver_args = vec!["--input", "virtual-operator", "--vehicle", "veh-a", "--headless"];
    driver_args.extend_from_slice(&route);
    let mut driver = spawn_tower(&ep, "rct-a", &driver_args, &logs).unwrap();
    // The watcher records what its operator hears (no media: the alerts only).
    let sound = logs.join("watch").join("sound");
    let record = sound.display().to_string();
    let mut watcher = spawn_tower(
        &ep,
        "rct-w",
        &["--vehicle", "veh-a", "--headless", "--record", &record],
        &logs.join("watch"),
    )
    .unwrap();
    let exit = veh.wait_exit(Duration::from_secs(170));
    for t in [&mut driver, &mut watcher] {
        t.interrupt();
        t.wait_exit(Duration::from_secs(10));
    }
    assert!(exit.is_some_and(|s| s.success()), "vehicle: {}", veh.stderr());
    let v = veh.summary().expect("vehicle summary");
    let d = driver
        .summary()
        .unwrap_or_else(|| panic!("driver summary: {}", driver.stderr()));
    let w = watcher
        .summary()
        .unwrap_or_else(|| panic!("watcher summary: {}", watcher.stderr()));
    (v, d, w, watcher.stdout(), sound.join("cabin.wav"))
}

/// What every run must show: a request within `stuck_after_s` + 1 s of
/// the standstill, answered by the driving tower (the watcher sees it
/// taken, its bell rings and its sound output chimes once), the whole story
/// in the mode log, handed back, the goal reached.
fn check_story(v: &Value, d: &Value, w: &Value, watcher_out: &str, watcher_wav: &std::path::Path) -> Value {
    let records = v["assistance"].as_array().expect("assistance records");
    assert_eq!(records.len(), 1, "one request: {records:?}");
    let r = records[0].clone();
    let raised = r["raised_t_s"].as_f64().unwrap();
    if let Some(still) = r["standstill_t_s"].as_f64() {
        assert!(
            raised - still <= 10.0 + 1.0,
            "asked {:.1} s after standing",
            raised - still
        );
    }
    assert_eq!(r["accepted_by"], "rct-a", "{r}");
    assert_eq!(r["closing"], "handed_back", "{r}");
    let accepted = r["accepted_t_s"].as_f64().unwrap();
    let first = r["first_command_t_s"].as_f64().expect("a remote command applied");
    // The operator's reaction time (1.5 s) and a little.
    assert!(
        accepted - raised > 1.4 && accepted - raised < 4.0,
        "accepted {:.2} s after",
        accepted - raised
    );
    assert!(first >= accepted && first - accepted < 0.5, "{r}");
    let moving = r["moving_again_t_s"].as_f64().expect("autonomy moved again");
    assert!(moving - r["closed_t_s"].as_f64().unwrap() < 3.0, "{r}");
    let modes: Vec<&str> = v["mode_changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap())
        .collect();
    let story = [
        "Autonomous -> AssistanceRequested (assistance needed",
        "AssistanceRequested -> Remote (granted)",
        "Remote -> Autonomous (released to autonomy)",
    ];
    assert_eq!(modes.len(), 3, "{modes:?}");
    for (m, want) in modes.iter().zip(story) {
        assert!(m.contains(want), "{modes:?}");
    }
    assert_eq!(v["goal_reached"], true, "{v}");
    let seen = |s: &Value| {
        s["assistance"]
            .as_array()
            .and_then(|a| a.first().cloned())
            .expect("seen")
    };
    let (ds, ws) = (seen(d), seen(w));
    assert_eq!(ds["accepted_by"], "rct-a");
    assert_eq!(ws["accepted_by"], "rct-a", "the watcher saw it taken: {ws}");
    assert!(ws["shown_after_ms"].as_f64().unwrap() < 1000.0, "{ws}");
    assert!(
        watcher_out.contains("\u{7}[veh-a] ASSISTANCE REQUESTED #1"),
        "the bell and the line: {watcher_out}"
    );
    assert!(watcher_out.contains("assistance #1 taken by rct-a"), "{watcher_out}");
    let tower_cfg = tandem_tower::config::TowerConfig::load(&repo_root().join("config/tower.toml"), &[]).unwrap();
    let samples: Vec<i16> = hound::WavReader::open(watcher_wav)
        .unwrap_or_else(|e| panic!("{}: {e}", watcher_wav.display()))
        .into_samples::<i16>()
        .collect::<Result<_, _>>()
        .expect("a finished recording");
    let chimes = tandem_tower::media::audio_out::find_chimes(&samples, &tower_cfg.media.alert);
    assert_eq!(
        chimes.len(),
        1,
        "one request, one chime: at {chimes:?} s of {:.1} s",
        samples.len() as f64 / 48e3
    );
    assert_eq!(d["grants"], 1, "{d}");
    assert_eq!(w["grants"], 0, "the watcher never drives: {w}");
    r
}

/// On the simulator's objects (`autonomy.objects = "sim-truth"`, an ORACLE
/// for perception; the ego is still NDT + EKF): the whole story and no
/// contact at all.
#[test]
fn blocked_lane_with_oracle_objects_is_passed_remotely_and_handed_back_without_contact() {
    let (v, d, w, out, wav) = blocked_lane("assist-oracle", &["--set", "autonomy.objects=sim-truth"]);
    assert!(v["inputs"].as_str().unwrap().contains("ORACLE"), "{}", v["inputs"]);
    check_story(&v, &d, &w, &out, &wav);
    assert_eq!(v["collisions"].as_array().unwrap().len(), 0, "{}", v["collisions"]);
}

/// On the system's own perception and localization (LiDAR, NDT + EKF: the
/// defaults): the same story, and no contact either.
#[test]
fn blocked_lane_on_lidar_perception_is_passed_remotely_and_handed_back_without_contact() {
    let (v, d, w, out, wav) = blocked_lane("assist-lidar", &[]);
    assert!(!v["inputs"].as_str().unwrap().contains("ORACLE"), "{}", v["inputs"]);
    check_story(&v, &d, &w, &out, &wav);
    assert_eq!(v["collisions"].as_array().unwrap().len(), 0, "{}", v["collisions"]);
}
