//! Every shipped link profile loads (the trace-driven one needs the shared
//! mahimahi traces) and behaves as its name says in the model.
use tandem_tests::netem::model::Verdict;
use tandem_tests::netem::profile::{LinkProfile, SHIPPED};
use tandem_tests::repo_root;

#[test]
fn all_profiles_load_and_their_models_run() {
    for name in SHIPPED {
        let p = LinkProfile::load(&repo_root(), name).unwrap_or_else(|e| panic!("{name}: {e:#}"));
        let missing = p.missing_traces();
        if !missing.is_empty() {
            // Reported, and the trace-driven profile gets its own ignored test below.
            eprintln!("{name}: traces absent, model not run: {missing:?}");
            continue;
        }
        assert_eq!(p.name, name);
        let (mut up, _) = p.models(1).unwrap();
        // 50 Hz of 200-byte packets for 30 s.
        let mut delivered = 0;
        for k in 0..1500 {
            if let Verdict::Deliver(_) = up.on_packet(k as f64 * 0.02, 200) {
                delivered += 1;
            }
        }
        let expect = match name {
            // The uplink is cut 12 s of the 30 (downlink-outage cuts the other way).
            "outage" | "uplink-outage" => 1500 - 50 * 12 - 30,
            _ => 1300,
        };
        assert!(delivered >= expect, "{name}: {delivered} of 1500 delivered");
    }
}

#[test]
#[cfg_attr(
    not(shared_traces),
    ignore = "needs the mahimahi traces in ../shared/data/traces (or $TANDEM_SHARED_DATA)"
)]
fn the_trace_driven_profile_finds_its_traces_and_paces_by_them() {
    let p = LinkProfile::load(&repo_root(), "lte-driving").unwrap();
    assert!(p.missing_traces().is_empty(), "{:?}", p.missing_traces());
    let (mut up, _) = p.models(1).unwrap();
    // A burst of 1000 full packets at once leaves at the trace's pace.
    let mut last = 0.0;
    for _ in 0..100 {
        if let Verdict::Deliver(t) = up.on_packet(0.0, 1500) {
            last = f64::max(last, t);
        }
    }
    assert!(last > 0.03, "100 packets out within {last} s: not paced by the trace");
}

#[test]
#[cfg_attr(
    not(shared_traces),
    ignore = "needs the mahimahi traces in ../shared/data/traces (or $TANDEM_SHARED_DATA)"
)]
fn the_latency_target_is_delay_jitter_bound_and_5_ms_plus_a_traces_wait() {
    let target = |name: &str| {
        LinkProfile::load(&repo_root(), name)
            .unwrap()
            .command_latency_target_ms(20.0)
            .unwrap()
    };
    // 10 ms + 3 × 1 ms + 5 ms.
    assert_eq!(target("5g-good"), 18.0);
    // 30 + 3 × 5 + 5 ms, plus the downlink trace's p99 gap between
    // opportunities over its first 20 s (tens of ms in an LTE trace).
    let lte = target("lte-driving");
    assert!(lte > 60.0 && lte < 200.0, "{lte}");
}

#[test]
fn the_jitter_distribution_is_chosen_per_direction_and_a_bad_one_is_named() {
    let dir = std::env::temp_dir().join(format!("tandem-jitter-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let lan = std::fs::read_to_string(repo_root().join("config/links/lan.toml")).unwrap();
    let with = |shape: &str| {
        lan.replacen(
            "jitter_ms = 0.0",
            &format!("jitter_ms = 5.0\njitter_distribution = \"{shape}\""),
            1,
        )
    };
    let good = dir.join("pareto.toml");
    std::fs::write(&good, with("pareto_normal")).unwrap();
    let p = LinkProfile::load(&repo_root(), good.to_str().unwrap()).unwrap();
    assert_eq!(
        p.up.jitter_distribution,
        tandem_tests::netem::model::JitterDistribution::ParetoNormal
    );
    assert_eq!(p.down.jitter_distribution, Default::default(), "normal unless said");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, with("gamma")).unwrap();
    let e = format!(
        "{:#}",
        LinkProfile::load(&repo_root(), bad.to_str().unwrap()).unwrap_err()
    );
    assert!(e.contains("bad.toml") && e.contains("jitter_distribution"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The one-direction outage profiles cut only their direction, at the
/// scheduled times.
#[test]
fn one_direction_outages_cut_only_their_direction() {
    let count = |d: &mut tandem_tests::netem::model::Direction| {
        (0..1500)
            .filter(|k| matches!(d.on_packet(*k as f64 * 0.02, 200), Verdict::Deliver(_)))
            .count()
    };
    for (name, up_cut) in [("uplink-outage", true), ("downlink-outage", false)] {
        let p = LinkProfile::load(&repo_root(), name).unwrap();
        assert_eq!(p.name, name);
        let (mut up, mut down) = p.models(1).unwrap();
        assert_eq!(up.in_outage(6.0), up_cut, "{name}");
        assert_eq!(down.in_outage(6.0), !up_cut, "{name}");
        assert!(!up.in_outage(4.0) && !down.in_outage(4.0), "{name}");
        let (u, d) = (count(&mut up), count(&mut down));
        // 12 s of 30 are dark in the cut direction: 600 of 1500 packets.
        let (cut, open) = if up_cut { (u, d) } else { (d, u) };
        assert!(
            (1500 - 600 - 30..=1500 - 600).contains(&cut),
            "{name}: {cut} delivered in the cut direction"
        );
        assert!(open >= 1450, "{name}: {open} delivered in the open direction");
    }
}
