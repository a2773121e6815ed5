//! The dependency rules of the workspace (`ARCHITECTURE.md`, "Crates"),
//! checked on the real dependency graph that cargo resolves:
//!
//! 1. No algorithm crate (types, sim, planning, control, dbw, pointcloud,
//!    perception, detector-onnx) links zenoh,
//!    tokio, GStreamer or WebRTC, directly or through another crate, with
//!    the features cargo resolves when that crate is built on its own.
//! 2. Planning, control and dbw never link the simulator; the simulator
//!    links no algorithm crate.
//! 3. No algorithm crate links the agent, the media crate or the tower.
//! 4. Only the agent, the tower, the vehicle media crate, the end-to-end
//!    tests and common (behind its features) declare zenoh, tokio or
//!    GStreamer at all.
//! 5. The graph of workspace crates is acyclic, dev-dependencies included
//!    (cargo itself rejects only cycles of normal dependencies).
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

const ALGORITHMS: [&str; 9] = [
    "tandem-types",
    "tandem-sim",
    "tandem-planning",
    "tandem-control",
    "tandem-dbw",
    "tandem-pointcloud",
    "tandem-perception",
    "tandem-localization",
    "tandem-detector-onnx",
];
/// Algorithm crates the agent does not wire in yet.
const NOT_WIRED: [&str; 1] = ["tandem-detector-onnx"];
const IO: [&str; 6] = ["zenoh", "tokio", "gstreamer", "gstreamer-app", "webrtc", "rtc"];
const WIRING: [&str; 4] = ["tandem-vehicle", "tandem-vehicle-media", "tandem-tower", "tandem-tests"];

fn cargo(args: &[&str]) -> String {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new(env!("CARGO"))
        .args(args)
        .current_dir(&root)
        .output()
        .expect("run cargo");
    assert!(
        out.status.success(),
        "cargo {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("utf-8")
}

/// Every package `krate` links (normal and build dependencies, transitively),
/// with the features resolved for building `krate` alone.
fn closure(krate: &str) -> BTreeSet<String> {
    cargo(&[
        "tree",
        "--offline",
        "--locked",
        "-p",
        krate,
        "-e",
        "normal,build",
        "--prefix",
        "none",
        "--format",
        "{p}",
    ])
    .lines()
    .filter_map(|l| l.split_whitespace().next())
    .map(str::to_owned)
    .collect()
}

#[test]
fn algorithm_crates_link_no_io_no_simulator_and_no_wiring() {
    for krate in ALGORITHMS {
        let deps = closure(krate);
        assert!(
            deps.contains(krate),
            "cargo tree of {krate} lists {krate} itself: {deps:?}"
        );
        for bad in IO.iter().chain(WIRING.iter()) {
            assert!(!deps.contains(*bad), "{krate} links {bad} (rule 1/3)");
        }
        if krate != "tandem-sim" && krate != "tandem-types" {
            assert!(!deps.contains("tandem-sim"), "{krate} links the simulator (rule 2)");
        }
        if krate == "tandem-sim" {
            for bad in [
                "tandem-planning",
                "tandem-control",
                "tandem-dbw",
                "tandem-perception",
                "tandem-localization",
            ] {
                assert!(!deps.contains(bad), "the simulator links {bad} (rule 2)");
            }
        }
    }
    // The rule can fail: the agent does link all of them.
    let agent = closure("tandem-vehicle");
    for krate in ALGORITHMS
        .iter()
        .filter(|k| !NOT_WIRED.contains(k))
        .chain(["zenoh", "tokio"].iter())
    {
        assert!(agent.contains(*krate), "the agent links {krate}");
    }
    for krate in NOT_WIRED {
        assert!(
            !agent.contains(krate),
            "{krate} is wired in now: drop it from NOT_WIRED"
        );
    }
}

/// Workspace packages with their declared dependencies on other packages
/// (normal, build and dev), from `cargo metadata`.
fn declared() -> BTreeMap<String, Vec<(String, bool)>> {
    let meta: Value =
        serde_json::from_str(&cargo(&["metadata", "--offline", "--no-deps", "--format-version", "1"])).unwrap();
    meta["packages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let deps = p["dependencies"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| (d["name"].as_str().unwrap().to_owned(), d["optional"].as_bool().unwrap()))
                .collect();
            (p["name"].as_str().unwrap().to_owned(), deps)
        })
        .collect()
}

#[test]
fn only_wiring_crates_declare_io_and_the_crate_graph_is_acyclic() {
    let graph = declared();
    assert!(graph.len() >= 10, "workspace packages: {:?}", graph.keys());
    for (krate, deps) in &graph {
        for (dep, optional) in deps {
            if IO.contains(&dep.as_str()) {
                let allowed = WIRING.contains(&krate.as_str()) || (krate == "tandem-common" && *optional);
                assert!(allowed, "{krate} declares {dep} (rule 4)");
            }
        }
    }
    // Depth-first search for a cycle among workspace crates.
    fn visit<'a>(
        n: &'a str,
        graph: &'a BTreeMap<String, Vec<(String, bool)>>,
        path: &mut Vec<&'a str>,
        done: &mut BTreeSet<&'a str>,
    ) {
        if done.contains(n) {
            return;
        }
        assert!(!path.contains(&n), "dependency cycle: {path:?} -> {n} (rule 5)");
        path.push(n);
        for (d, _) in &graph[n] {
            if graph.contains_key(d) {
                visit(d, graph, path, done);
            }
        }
        path.pop();
        done.insert(n);
    }
    let mut done = BTreeSet::new();
    for n in graph.keys() {
        visit(n, &graph, &mut Vec::new(), &mut done);
    }
}
