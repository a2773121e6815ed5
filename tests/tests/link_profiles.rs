//! Every shipped link profile loads (the trace-driven one needs the shared
//! mahimahi traces) and behaves as its name says in the model.
use tandem_tests::netem::model::Verdict;
use tandem_tests::netem::profile::LinkProfile;
use tandem_tests::repo_root;

#[test]
fn all_profiles_load_and_their_models_run() {
    for name in [
        "lan",
        "5g-good",
        "5g-edge",
        "lte-driving",
        "congested",
        "handover",
        "outage",
    ] {
        let p = match LinkProfile::load(&repo_root(), name) {
            Ok(p) => p,
            Err(e) if name == "lte-driving" && !repo_root().join("../shared/data/traces").exists() => {
                eprintln!("lte-driving needs ../shared/data/traces: {e}");
                continue;
            }
            Err(e) => panic!("{name}: {e:#}"),
        };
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
            "outage" => 1500 - 50 * 12 - 30,
            _ => 1300,
        };
        assert!(delivered >= expect, "{name}: {delivered} of 1500 delivered");
    }
}
