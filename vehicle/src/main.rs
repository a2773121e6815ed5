//! `vehicle`: the Tandem vehicle agent.
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use tandem_common::cli::{init_logging, ConfigArgs};
use tandem_vehicle::agent::{self, AgentOptions};
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::world::WorldOptions;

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
        #[command(flatten)]
        common: ConfigArgs,
        /// Exit once the end of the route is reached and the vehicle stopped.
        #[arg(long)]
        exit_at_goal: bool,
        /// Exit after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Seed of the grant tokens (default: random).
        #[arg(long)]
        seed: Option<u64>,
        /// Scenario: a name in config/scenarios/ (crossing, blocked-lane,
        /// urban-crowd, track) or a path to a scenario file.
        #[arg(long)]
        scenario: Option<String>,
        /// Number of pedestrians of the scenario's first group.
        #[arg(long)]
        pedestrians: Option<usize>,
        /// Simulation seed (default: the scenario's).
        #[arg(long)]
        sim_seed: Option<u64>,
    },
    /// Load a Lanelet2 map and print its lanelets and default route.
    CheckMap {
        /// OSM file.
        map: PathBuf,
        /// Print one JSON object instead: counts, projection origin and each
        /// lanelet's centreline length in metres.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> anyhow::Result<()> {
    init_logging();
    match Cli::parse().cmd {
        Cmd::Run {
            common,
            exit_at_goal,
            duration_s,
            seed,
            scenario,
            pedestrians,
            sim_seed,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let mut cfg = VehicleConfig::load(&path, &common.overrides_with_id("agent.id"))?;
            if let Some(z) = &common.zenoh_config {
                cfg.agent.zenoh_config = z.clone();
            }
            let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
            let summary = rt.block_on(agent::run(AgentOptions {
                config: cfg,
                listen: common.listen.clone(),
                connect: common.connect.clone(),
                exit_at_goal,
                duration_s,
                seed,
                world: WorldOptions {
                    scenario,
                    pedestrians,
                    seed: sim_seed,
                    overrides: Vec::new(),
                },
            }))?;
            let json = serde_json::to_string(&summary)?;
            println!("SUMMARY {json}");
            if let Some(p) = &common.summary_json {
                std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
            }
            Ok(())
        }
        Cmd::CheckMap { map, json } => {
            let m = tandem_common::lanelet2::LaneletMap::load(&map, None)?;
            if json {
                let lengths: serde_json::Map<String, serde_json::Value> = m
                    .lanelets
                    .values()
                    .map(|l| {
                        let len: f64 = l.centerline().windows(2).map(|w| w[0].dist(w[1])).sum();
                        (l.id.to_string(), serde_json::Value::from(len))
                    })
                    .collect();
                let out = serde_json::json!({
                    "lanelets": m.lanelets.len(),
                    "areas": m.area_count,
                    "regulatory_elements": m.regulatory_element_count,
                    "origin": m.origin.map(|o| serde_json::json!({"lat_deg": o.lat_deg, "lon_deg": o.lon_deg})),
                    "centerline_lengths_m": lengths,
                });
                println!("{out}");
                return Ok(());
            }
            let (route, path) = m.route_or_longest(&[])?;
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
