//! `vehicle`: the Tandem vehicle agent.
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use tandem_vehicle::agent::{self, AgentOptions};
use tandem_vehicle::config::VehicleConfig;

#[derive(Parser)]
#[command(name = "vehicle", version, about = "Tandem vehicle agent")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the agent (on the embedded simulated vehicle when no hardware is configured).
    Run {
        /// Vehicle configuration.
        #[arg(long, default_value = "config/vehicle.toml")]
        config: PathBuf,
        /// Override a configuration field: `section.field=value` (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        overrides: Vec<String>,
        /// Vehicle id (overrides agent.id).
        #[arg(long)]
        id: Option<String>,
        /// Zenoh JSON5 configuration (overrides agent.zenoh_config).
        #[arg(long)]
        zenoh_config: Option<PathBuf>,
        /// Zenoh listen endpoint, e.g. `udp/127.0.0.1:7447` (repeatable; replaces the file's).
        #[arg(long)]
        listen: Vec<String>,
        /// Zenoh connect endpoint (repeatable; replaces the file's).
        #[arg(long)]
        connect: Vec<String>,
        /// Exit once the end of the route is reached and the vehicle stopped.
        #[arg(long)]
        exit_at_goal: bool,
        /// Exit after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Seed of the grant tokens (default: random).
        #[arg(long)]
        seed: Option<u64>,
        /// Also write the run summary as JSON to this file.
        #[arg(long)]
        summary_json: Option<PathBuf>,
    },
    /// Load a Lanelet2 map and print its lanelets and default route.
    CheckMap {
        /// OSM file.
        map: PathBuf,
    },
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info,zenoh=warn".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().cmd {
        Cmd::Run {
            config,
            mut overrides,
            id,
            zenoh_config,
            listen,
            connect,
            exit_at_goal,
            duration_s,
            seed,
            summary_json,
        } => {
            if let Some(id) = id {
                overrides.push(format!("agent.id=\"{id}\""));
            }
            let mut cfg = VehicleConfig::load(&config, &overrides)?;
            if let Some(z) = zenoh_config {
                cfg.agent.zenoh_config = z;
            }
            let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
            let summary = rt.block_on(agent::run(AgentOptions {
                config: cfg,
                listen,
                connect,
                exit_at_goal,
                duration_s,
                seed,
            }))?;
            let json = serde_json::to_string(&summary)?;
            println!("SUMMARY {json}");
            if let Some(p) = summary_json {
                std::fs::write(&p, &json).with_context(|| format!("writing {}", p.display()))?;
            }
            Ok(())
        }
        Cmd::CheckMap { map } => {
            let m = tandem_common::lanelet2::LaneletMap::load(&map, None)?;
            let route = m.longest_route();
            let path = m.reference_path(&route)?;
            println!(
                "{}: {} lanelets, {} areas, {} regulatory elements; longest route {:?} ({:.1} m)",
                map.display(),
                m.lanelets.len(),
                m.area_count,
                m.regulatory_element_count,
                route,
                path.length()
            );
            Ok(())
        }
    }
}
