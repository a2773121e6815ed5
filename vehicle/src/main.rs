//! `vehicle`: the Tandem vehicle agent.
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use tandem_common::cli::{init_logging, ConfigArgs};
use tandem_vehicle::agent::{self, AgentOptions};
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::simulate;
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
    /// Run a scenario headless in simulated time, as fast as possible, and
    /// print a JSON report (collisions, minimum distances, real-time factor).
    Simulate {
        #[command(flatten)]
        common: ConfigArgs,
        /// Scenario name in config/scenarios/ or a path (default: the configured one).
        #[arg(long)]
        scenario: Option<String>,
        /// Number of pedestrians of the scenario's first group.
        #[arg(long)]
        pedestrians: Option<usize>,
        /// Simulation seed (default: the scenario's).
        #[arg(long)]
        sim_seed: Option<u64>,
        /// Stop after this many simulated seconds (default: the scenario's time-out).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Measure the simulator instead: real-time factors of crossing and
        /// urban-crowd without and with LiDAR, and the LiDAR scan time.
        #[arg(long)]
        bench: bool,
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
        Cmd::Simulate {
            common,
            scenario,
            pedestrians,
            sim_seed,
            duration_s,
            bench,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            if bench {
                return bench_sim(&path, &common.overrides);
            }
            let opts = WorldOptions {
                scenario,
                pedestrians,
                seed: sim_seed,
                overrides: Vec::new(),
            };
            let report = simulate::run(&cfg, &opts, duration_s.unwrap_or(f64::INFINITY))?;
            let json = serde_json::to_string_pretty(&report)?;
            println!("{json}");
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

/// `vehicle simulate --bench`: the simulator figures of BENCHMARKS.md.
fn bench_sim(path: &std::path::Path, overrides: &[String]) -> anyhow::Result<()> {
    let load = |extra: &[&str]| -> anyhow::Result<VehicleConfig> {
        let mut o = overrides.to_vec();
        o.extend(extra.iter().map(|s| s.to_string()));
        Ok(VehicleConfig::load(path, &o)?)
    };
    let cases: [(&str, Option<usize>, &[&str]); 6] = [
        ("crossing", Some(4), &["sim.sensors.lidar.enabled=false"]),
        ("crossing", Some(4), &["sim.sensors.lidar.beams=32"]),
        ("crossing", Some(4), &["sim.sensors.lidar.beams=64"]),
        ("urban-crowd", None, &["sim.sensors.lidar.enabled=false"]),
        ("urban-crowd", None, &["sim.sensors.lidar.beams=32"]),
        ("urban-crowd", None, &["sim.sensors.lidar.beams=64"]),
    ];
    let bar = indicatif::ProgressBar::new(cases.len() as u64 + 1);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} ({elapsed})").expect("valid template"),
    );
    let mut lines = Vec::new();
    for (name, peds, extra) in cases {
        bar.set_message(format!("{name} {extra:?}"));
        let cfg = load(extra)?;
        let opts = WorldOptions {
            scenario: Some(name.into()),
            pedestrians: peds,
            ..Default::default()
        };
        // Five runs of the whole scenario; the median counts (shared VMs are noisy).
        let mut runs: Vec<simulate::SimReport> = (0..5)
            .map(|_| simulate::run(&cfg, &opts, f64::INFINITY))
            .collect::<Result<_, _>>()?;
        runs.sort_by(|a, b| a.real_time_factor.total_cmp(&b.real_time_factor));
        let r = &runs[2];
        lines.push(format!(
            "| {} | {} | {} | {:.1} | {:.3} | {:.0}x |",
            r.scenario, r.objects, r.lidar, r.sim_time_s, r.wall_time_s, r.real_time_factor
        ));
        bar.inc(1);
    }
    bar.set_message("LiDAR 64x1024 scans");
    let cfg = load(&["sim.sensors.lidar.beams=64", "sim.sensors.lidar.columns=1024"])?;
    let opts = WorldOptions {
        scenario: Some("urban-crowd".into()),
        ..Default::default()
    };
    let (p50, p95, max, returns) = simulate::lidar_scan_times(&cfg, &opts, 100)?;
    bar.finish_and_clear();
    println!("| scenario | objects | LiDAR | simulated s | wall s | real-time factor |");
    println!("|---|---|---|---|---|---|");
    for l in lines {
        println!("{l}");
    }
    println!();
    println!(
        "LiDAR 64x1024 ray cast, one core, urban-crowd at t = 0, 100 revolutions: p50 {p50:.2} ms, p95 {p95:.2} ms, max {max:.2} ms ({returns} returns per scan)"
    );
    Ok(())
}
