//! `tandem-link --profile NAME`: the vehicle and the tower, each in its own
//! network namespace, over an emulated link (`config/links/NAME.toml`), the
//! virtual operator driving; prints the link counters every second and the
//! run's report at the end. Needs root, /dev/net/tun and `ip netns`.
use clap::Parser;
use tandem_tests::netem::profile::LinkProfile;
use tandem_tests::netem::run::run_case;
use tandem_tests::{log_dir, repo_root};

#[derive(Parser)]
#[command(name = "tandem-link", about = "Vehicle and tower over an emulated link")]
struct Cli {
    /// Link profile in config/links/ (lan, 5g-good, 5g-edge, lte-driving, congested, handover, outage) or a path.
    #[arg(long, default_value = "5g-good")]
    profile: String,
    /// Run length, s.
    #[arg(long, default_value_t = 30.0)]
    duration_s: f64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Some(why) = tandem_tests::netem::netns::unavailable() {
        anyhow::bail!("link emulation unavailable here: {why}");
    }
    let p = LinkProfile::load(&repo_root(), &cli.profile)?;
    println!("{}: {}", p.name, p.description);
    let logs = log_dir("tandem-link");
    let r = run_case(&p, cli.duration_s, "run", &logs, |t, up, down| {
        println!(
            "t {t:5.1} s  up: {} delivered, lost {}/{}/{} (outage/random/queue)  down: {} delivered, lost {}/{}/{}",
            up["delivered"],
            up["lost_outage"],
            up["lost_random"],
            up["lost_queue"],
            down["delivered"],
            down["lost_outage"],
            down["lost_random"],
            down["lost_queue"]
        );
    })?;
    let v = &r.vehicle;
    println!(
        "vehicle: {} commands applied, latency p50 {} / p99 {} / max {} ms, {} SafeStops, mode changes {}",
        v["commands_applied"],
        v["command_latency_p50_ms"],
        v["command_latency_p99_ms"],
        v["command_latency_max_ms"],
        v["safe_stops"].as_array().map(|a| a.len()).unwrap_or(0),
        v["mode_changes"]
    );
    println!("REPORT {}", serde_json::to_string(&r)?);
    Ok(())
}
