//! The network-degradation suite (first cases): the real `vehicle` and
//! `tower` in their own namespaces over an emulated link, the virtual
//! operator driving; each case writes `reports/netem/<profile>.json`.
use tandem_tests::netem::profile::LinkProfile;
use tandem_tests::netem::run::{run_case, CaseReport};
use tandem_tests::{log_dir, repo_root};

fn case(name: &str, secs: f64, tag: &str) -> CaseReport {
    let p = LinkProfile::load(&repo_root(), name).unwrap();
    let logs = log_dir(&format!("netem-{name}"));
    let r = run_case(&p, secs, tag, &logs, |_, _, _| {}).unwrap();
    let dir = repo_root().join("reports/netem");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join(format!("{name}.json")),
        serde_json::to_string_pretty(&r).unwrap(),
    )
    .unwrap();
    eprintln!(
        "{name}: vehicle {}\ntower {}\nup {} down {}",
        r.vehicle, r.tower, r.up, r.down
    );
    r
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

/// The vehicle's SafeStops, less one caused by the tower leaving as the case
/// ends (in its last 0.3 s).
fn safe_stops(v: &serde_json::Value) -> Vec<serde_json::Value> {
    let end = f(v, "duration_s");
    v["safe_stops"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| f(s, "safe_stop_t_s") < end - 0.3)
        .cloned()
        .collect()
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn five_g_good_drives_without_safe_stop() {
    let r = case("5g-good", 15.0, &format!("g{}", std::process::id() % 10000));
    let v = &r.vehicle;
    let applied = v["commands_applied"].as_u64().unwrap();
    let sent = r.tower["commands_sent"].as_u64().unwrap();
    assert!(applied > 400, "{applied} commands applied");
    // Nothing stale, duplicated or out of order was applied: the vehicle
    // refuses those, so every applied command was fresh and in sequence, and
    // everything sent is applied, refused with a reason, or lost on the link.
    let rejected: u64 = v["commands_rejected"]
        .as_object()
        .unwrap()
        .values()
        .map(|x| x.as_u64().unwrap())
        .sum();
    assert!(
        applied + rejected <= sent,
        "applied {applied} + rejected {rejected} > sent {sent}"
    );
    assert!(safe_stops(v).is_empty(), "SafeStop during 5g-good: {v}");
    // The target is one-way p99 ≤ delay + jitter bound (3σ) + 5 ms
    // = 18 ms. On this shared 2-vCPU VM, with the rest of `make test`
    // running beside it, scheduling alone adds tens of ms at p99, so the
    // test holds a generous bound that still catches a queueing fault, and
    // the quiet-machine figure (`make link`) goes to BENCHMARKS.md.
    let (p50, p99) = (f(v, "command_latency_p50_ms"), f(v, "command_latency_p99_ms"));
    assert!(
        (9.0..=18.0).contains(&p50),
        "p50 {p50} ms: the link's 10 ms, little more"
    );
    assert!(p99 <= 100.0, "p99 {p99} ms");
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn outages_end_in_safe_stop_and_control_resumes() {
    let r = case("outage", 30.0, &format!("u{}", std::process::id() % 10000));
    let v = &r.vehicle;
    let stops = safe_stops(v);
    // Two outages (2 s and 10 s), both longer than the 500 ms deadman.
    let deadman: Vec<&serde_json::Value> = stops.iter().filter(|s| s["reason"] == "deadman").collect();
    assert_eq!(deadman.len(), 2, "{stops:?}");
    for s in &deadman {
        let gap = f(s, "safe_stop_t_s") - f(s, "last_command_t_s");
        assert!(
            (0.5..=0.6).contains(&gap),
            "SafeStop {gap:.3} s after the last command: {s}"
        );
        assert!(f(s, "standstill_t_s") > 0.0, "never stood still: {s}");
    }
    // Control resumes within 2 s of the link's return (outage length after
    // the last command that arrived).
    let changes: Vec<(f64, String)> = v["mode_changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let s = m.as_str().unwrap();
            (s.split('s').next().unwrap().parse().unwrap(), s.to_owned())
        })
        .collect();
    for (s, outage_s) in deadman.iter().zip([2.0, 10.0]) {
        let back = f(s, "last_command_t_s") + outage_s;
        let resumed = changes
            .iter()
            .find(|(t, c)| *t > f(s, "safe_stop_t_s") && c.contains("-> Remote"))
            .map(|(t, _)| *t);
        let resumed = resumed.unwrap_or_else(|| panic!("no Remote after {s}: {changes:?}"));
        assert!(
            resumed - back <= 2.0,
            "control back {:.2} s after the link",
            resumed - back
        );
    }
    assert!(f(&r.up, "lost_outage") > 0.0);
}
