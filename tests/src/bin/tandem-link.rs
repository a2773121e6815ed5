//! `tandem-link --profile NAME`: the vehicle and the tower, each in its own
//! network namespace, over an emulated link (`config/links/NAME.toml`), the
//! virtual operator driving and (with `--video`) the cameras streaming;
//! prints the link counters, the tower's status line and both processes'
//! memory every second, and the run's report at the end. Needs root,
//! /dev/net/tun and `ip netns`.
use clap::Parser;
use tandem_tests::netem::profile::LinkProfile;
use tandem_tests::netem::run::{run_case, Streams};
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
    /// Also stream the vehicle's cameras and cabin audio to the tower.
    #[arg(long)]
    video: bool,
    /// Only say whether this machine can emulate links (and what is
    /// missing), then exit.
    #[arg(long)]
    check: bool,
    /// A `--set KEY=VALUE` override for the tower (repeatable), e.g.
    /// `station.command_executor=shared`.
    #[arg(long = "tower-set", value_name = "KEY=VALUE")]
    tower_set: Vec<String>,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    let unavailable = tandem_tests::netem::netns::unavailable();
    if cli.check {
        match &unavailable {
            None => println!("link emulation available: root, /dev/net/tun and ip netns"),
            Some(why) => println!("link emulation unavailable here, the suite will be skipped: {why}"),
        }
        return Ok(());
    }
    if let Some(why) = unavailable {
        anyhow::bail!("link emulation unavailable here: {why}");
    }
    let p = LinkProfile::load(&repo_root(), &cli.profile)?;
    println!("{}: {}", p.name, p.description);
    let logs = log_dir("tandem-link");
    let streams = if cli.video {
        Streams::Video(Vec::new())
    } else {
        Streams::Control
    };
    let r = run_case(&p, cli.duration_s, "run", streams, &cli.tower_set, &logs, |k| {
        let (up, down) = (k.up, k.down);
        println!(
            "t {:5.1} s  link up: {} delivered, lost {}/{}/{} (outage/random/queue)  down: {} delivered, lost {}/{}/{}  RSS vehicle {:.0} MiB, tower {:.0} MiB",
            k.t_s,
            up["delivered"],
            up["lost_outage"],
            up["lost_random"],
            up["lost_queue"],
            down["delivered"],
            down["lost_outage"],
            down["lost_random"],
            down["lost_queue"],
            k.rss_mib.0,
            k.rss_mib.1
        );
        if let Some(s) = k.tower_status {
            println!("          {}", s.trim());
        }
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
    if let Some(cams) = r.media["cameras"].as_array() {
        for c in cams {
            println!(
                "video {}: {} frames decoded at {:.1} fps, {:.0} kbit/s mean, longest freeze {:.0} ms, latency p50 {} ms",
                c["name"].as_str().unwrap_or("?"),
                c["frames_decoded"],
                c["fps_received"].as_f64().unwrap_or(f64::NAN),
                c["mean_kbps"].as_f64().unwrap_or(f64::NAN),
                c["longest_gap_ms"].as_f64().unwrap_or(f64::NAN),
                c["latency_p50_ms"]
            );
        }
    }
    println!("REPORT {}", serde_json::to_string(&r)?);
    Ok(())
}
