//! A bad configuration stops the binaries at start with an error that names
//! the file and the field.
use std::process::Command;
use tandem_tests::{bin_path, repo_root};

fn run(bin: &str, args: &[&str]) -> (bool, String) {
    let out = Command::new(bin_path(bin).unwrap())
        .args(args)
        .current_dir(repo_root())
        .output()
        .unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn bad_fields_are_named_with_their_file() {
    let cases: [(&str, &[&str], &str); 4] = [
        (
            "vehicle",
            &["run", "--set", "core.deadman.deadman_ms=\"abc\""],
            "core.deadman.deadman_ms",
        ),
        (
            "vehicle",
            &["run", "--set", "core.deadman.degrade_after_ms=900"],
            "core.deadman.degrade_after_ms",
        ),
        ("vehicle", &["run", "--set", "core.limits.typo=1"], "typo"),
        ("tower", &["run", "--set", "station.id=\"a b\""], "station.id"),
    ];
    for (bin, args, field) in cases {
        let (ok, err) = run(bin, args);
        assert!(!ok, "{bin} {args:?} should fail");
        let file = format!("config/{bin}.toml");
        assert!(err.contains(&file) && err.contains(field), "{bin} {args:?}: {err}");
    }
}

#[test]
fn missing_scenario_map_and_bad_endpoint_are_reported() {
    let (ok, err) = run("vehicle", &["run", "--set", "world.scenario=\"nowhere.toml\""]);
    assert!(!ok && err.contains("nowhere.toml"), "{err}");
    let (ok, err) = run("vehicle", &["run", "--scenario", "no-such-scenario"]);
    assert!(!ok && err.contains("scenarios/no-such-scenario.toml"), "{err}");
    let (ok, err) = run("vehicle", &["run", "--listen", "bogus"]);
    assert!(!ok && err.contains("bogus"), "{err}");
}

#[test]
fn bad_scenario_fields_and_missing_maps_name_the_file() {
    let dir = std::env::temp_dir().join(format!("tandem-scenario-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let crossing = std::fs::read_to_string(repo_root().join("config/scenarios/crossing.toml")).unwrap();
    let map = repo_root().join("config/maps/tandem_town.osm");
    let cases = [
        (
            "speed.toml",
            crossing
                .replace("reference_speed_mps = 2.0", "reference_speed_mps = -1.0")
                .replace("../maps/tandem_town.osm", map.to_str().unwrap()),
            "reference_speed_mps",
        ),
        (
            "range.toml",
            crossing
                .replace("speed_mps = [0.96, 1.92]", "speed_mps = [1.92, 0.96]")
                .replace("../maps/tandem_town.osm", map.to_str().unwrap()),
            "pedestrians[0].speed_mps",
        ),
        (
            "typo.toml",
            crossing.replace("timeout_s = 40.0", "timeout = 40.0"),
            "timeout",
        ),
        (
            "map.toml",
            crossing.replace("tandem_town.osm", "missing_town.osm"),
            "missing_town.osm",
        ),
    ];
    for (file, text, what) in cases {
        let path = dir.join(file);
        std::fs::write(&path, text).unwrap();
        for cmd in ["run", "simulate"] {
            let (ok, err) = run("vehicle", &[cmd, "--scenario", path.to_str().unwrap()]);
            assert!(!ok, "{file} should be refused by {cmd}");
            assert!(err.contains(file) && err.contains(what), "{cmd} {file}: {err}");
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn check_map_prints_lanelets_and_route() {
    let out = Command::new(bin_path("vehicle").unwrap())
        .args(["check-map", "config/maps/tandem_test_track.osm"])
        .current_dir(repo_root())
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("3 lanelets") && s.contains("[1001, 1002, 1003]"), "{s}");
}
