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
fn missing_map_and_bad_endpoint_are_reported() {
    let (ok, err) = run("vehicle", &["run", "--set", "world.map=\"nowhere.osm\""]);
    assert!(!ok && err.contains("nowhere.osm"), "{err}");
    let (ok, err) = run("vehicle", &["run", "--listen", "bogus"]);
    assert!(!ok && err.contains("bogus"), "{err}");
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
