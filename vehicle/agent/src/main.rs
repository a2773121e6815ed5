//! `vehicle`: the Tandem vehicle agent.
use anyhow::Context;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use tandem_common::cli::{init_logging, ConfigArgs};
use tandem_vehicle::agent::{self, AgentOptions};
use tandem_vehicle::config::VehicleConfig;
use tandem_vehicle::world::WorldOptions;
use tandem_vehicle::{experiment, simulate};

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
        #[command(flatten)]
        world: ScenarioArgs,
        /// The localization map for `[autonomy] ego = "ndt-ekf"` (a PCD of
        /// `vehicle map build`; default: a mapping drive of the scenario at start).
        #[arg(long)]
        map: Option<PathBuf>,
    },
    /// Run a scenario headless in simulated time, as fast as possible, and
    /// print a JSON report (collisions, minimum distances, real-time factor).
    Simulate {
        #[command(flatten)]
        common: ConfigArgs,
        #[command(flatten)]
        world: ScenarioArgs,
        /// Stop after this many simulated seconds (default: the scenario's time-out).
        #[arg(long)]
        duration_s: Option<f64>,
        /// Measure the simulator instead: real-time factors of crossing and
        /// urban-crowd without and with LiDAR, and the LiDAR scan time.
        #[arg(long)]
        bench: bool,
        /// The localization map with `--set autonomy.ego=ndt-ekf` (a PCD of
        /// `vehicle map build`; default: a mapping drive of the scenario first).
        #[arg(long)]
        map: Option<PathBuf>,
    },
    /// The single-scan perception stages (ground, clusters, boxes) on one
    /// point cloud file: writes OUT/objects.json and OUT/bev.png and prints
    /// a count per class (and, with --truth, how many labelled boxes were found).
    Perceive {
        #[command(flatten)]
        common: ConfigArgs,
        /// Point cloud file (.pcd, KITTI .bin, nuScenes .pcd.bin).
        file: PathBuf,
        /// Its format: pcd, kitti or nuscenes (default: from the name).
        #[arg(long)]
        format: Option<tandem_pointcloud::Format>,
        /// Output directory.
        #[arg(long, default_value = "reports/perceive")]
        out: PathBuf,
        /// Labelled boxes in the sensor frame (`{"boxes": [{"label", "center", "size_lwh", "yaw"}]}`).
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Run the stages this many times and print the time percentiles.
        #[arg(long, default_value_t = 1)]
        repeat: usize,
    },
    /// The point-cloud map of a scenario's static world, for NDT.
    Map {
        #[command(subcommand)]
        cmd: MapCmd,
    },
    /// The planner experiment of the paper's Table I: every planner drives
    /// the same seeded runs headless; writes runs.csv, summary.md and plots.
    Experiment {
        #[command(flatten)]
        common: ConfigArgs,
        /// Scenario name or file.
        #[arg(long, default_value = "crossing")]
        scenario: String,
        /// Pedestrian counts, comma-separated.
        #[arg(long, default_value = "0,2,4", value_delimiter = ',')]
        pedestrians: Vec<usize>,
        /// Runs per planner and pedestrian count (default: the whole seed set).
        #[arg(long)]
        runs: Option<usize>,
        /// Seeds: a named set of `[experiment]` (`--runs` takes its first N).
        #[arg(long, value_enum, default_value = "tuning", conflicts_with = "first_seed")]
        seeds: experiment::SeedSet,
        /// First seed instead of a named set; runs use first_seed, first_seed + 1, ...
        #[arg(long)]
        first_seed: Option<u64>,
        /// Compute-delay model (default: `experiment.compute_delay`).
        #[arg(long, value_enum)]
        compute_delay: Option<experiment::DelayModel>,
        /// Planners, comma-separated: autoware, lmpcc, tmpc-nofallback, tmpc.
        #[arg(long, default_value = "autoware,lmpcc,tmpc-nofallback,tmpc", value_delimiter = ',')]
        planners: Vec<tandem_vehicle::planning::PlannerKind>,
        /// MPC worker threads (default: the cores).
        #[arg(long)]
        workers: Option<usize>,
        /// Drive every run this many times (it is deterministic) and keep
        /// each cycle's fastest wall time: host stalls rarely hit the same
        /// cycle twice, so the timing shows the planner, not the machine.
        #[arg(long, default_value_t = 1)]
        timing_repeats: usize,
        /// Results folder (default: reports/experiments/SCENARIO).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Drive-by-wire CAN bench tools.
    Can {
        #[command(subcommand)]
        cmd: CanCmd,
    },
    /// The box side of the drive-by-wire as its own process: the Movebox ECU
    /// emulator in front of the simulated car's dynamics, on a CAN bus, for
    /// `vehicle run --set vehicle.backend=can`. Prints `SUMMARY {json}` at exit.
    EcuEmulator {
        #[command(flatten)]
        common: ConfigArgs,
        /// Bus: udp (python-can udp_multicast, 239.74.163.2:43113), udp:PORT, socketcan:IFACE.
        #[arg(long, default_value = "udp")]
        bus: String,
        /// Stop after this many seconds (default: on SIGINT or SIGTERM).
        #[arg(long)]
        duration_s: Option<f64>,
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

/// Which scenario to simulate, shared by `run` and `simulate`.
#[derive(clap::Args)]
struct ScenarioArgs {
    /// Scenario: a name in config/scenarios/ (crossing, blocked-lane,
    /// urban-crowd, track) or a path to a scenario file (default: the configured one).
    #[arg(long)]
    scenario: Option<String>,
    /// Number of pedestrians of the scenario's first group.
    #[arg(long)]
    pedestrians: Option<usize>,
    /// Simulation seed (default: the scenario's).
    #[arg(long)]
    sim_seed: Option<u64>,
}

impl From<ScenarioArgs> for WorldOptions {
    fn from(a: ScenarioArgs) -> Self {
        WorldOptions {
            scenario: a.scenario,
            pedestrians: a.pedestrians,
            seed: a.sim_seed,
            overrides: Vec::new(),
        }
    }
}

#[derive(Subcommand)]
enum MapCmd {
    /// Drive the scenario's route with the LiDAR and write its map: binary
    /// PCD (pedestrians and cyclists left out, voxel-downsampled) and a
    /// top-view PNG next to it.
    Build {
        #[command(flatten)]
        common: ConfigArgs,
        #[command(flatten)]
        world: ScenarioArgs,
        /// The PCD to write.
        #[arg(long)]
        out: PathBuf,
        /// Voxel leaf of the map, m.
        #[arg(long, default_value_t = tandem_vehicle::map_build::DEFAULT_LEAF_M)]
        leaf_m: f64,
        /// Speed of the mapping drive, m/s.
        #[arg(long, default_value_t = tandem_vehicle::map_build::DEFAULT_SPEED_MPS)]
        speed_mps: f64,
        /// Returns farther from the sensor are not mapped, m.
        #[arg(long, default_value_t = tandem_vehicle::map_build::DEFAULT_MAX_RANGE_M)]
        max_range_m: f64,
    },
    /// Print a map's size, bounds, density and NDT voxels (any PCD, KITTI
    /// .bin or nuScenes .pcd.bin).
    Check {
        #[command(flatten)]
        common: ConfigArgs,
        /// The map file.
        file: PathBuf,
    },
}

#[derive(Subcommand)]
enum CanCmd {
    /// Decode and print frames from a bus (candump with signal names).
    Dump {
        /// Bus: udp (python-can udp_multicast, 239.74.163.2:43113), udp:PORT, socketcan:IFACE.
        #[arg(long, default_value = "udp")]
        bus: String,
        /// CAN database.
        #[arg(long, default_value = "config/dbc/movebox.dbc")]
        dbc: PathBuf,
        /// Stop after this many frames.
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
    },
    /// Encode a message from SIGNAL=VALUE pairs (alive counter and checksum
    /// filled in for Movebox messages) and send it.
    Send {
        /// Message name, e.g. MB_STATUS or SIM_DRIVER_INPUT.
        message: String,
        /// Signal values, e.g. CONTROL_MODE=2.
        signals: Vec<String>,
        /// Bus: udp, udp:PORT, socketcan:IFACE.
        #[arg(long, default_value = "udp")]
        bus: String,
        /// CAN database.
        #[arg(long, default_value = "config/dbc/movebox.dbc")]
        dbc: PathBuf,
        /// Send this many times (the alive counter advances each time).
        #[arg(long, default_value_t = 1)]
        repeat: u64,
        /// Period between repeats, ms.
        #[arg(long, default_value_t = 10)]
        period_ms: u64,
        /// First alive counter value.
        #[arg(long, default_value_t = 0)]
        alive: u8,
    },
    /// Latency from a control decision to the frame on the bus, and cyclic
    /// send jitter at 100 Hz, on the in-process and UDP buses.
    Bench {
        /// Cycles per bus (100 per second).
        #[arg(long, default_value_t = 3000)]
        cycles: u64,
        /// CAN database.
        #[arg(long, default_value = "config/dbc/movebox.dbc")]
        dbc: PathBuf,
        /// UDP port of the UDP run (a private one by default).
        #[arg(long, default_value_t = 43199)]
        port: u16,
    },
}

fn can(cmd: CanCmd) -> anyhow::Result<()> {
    use tandem_vehicle::can_tools;
    use tandem_vehicle::dbw::dbc::Database;
    let bus_of = |spec: &str| can_tools::parse_bus(spec).map_err(|e| anyhow::anyhow!(e));
    match cmd {
        CanCmd::Dump {
            bus,
            dbc,
            count,
            duration_s,
        } => {
            let db = Database::load(&dbc)?;
            let mut b = can_tools::open(&bus_of(&bus)?)?;
            can_tools::dump(
                &db,
                b.as_mut(),
                count,
                duration_s.map(std::time::Duration::from_secs_f64),
            )
        }
        CanCmd::Send {
            message,
            signals,
            bus,
            dbc,
            repeat,
            period_ms,
            alive,
        } => {
            let db = Database::load(&dbc)?;
            let values = can_tools::parse_signals(&signals)?;
            let refs: Vec<(&str, f64)> = values.iter().map(|(k, v)| (k.as_str(), *v)).collect();
            // Refuse bad values before touching the bus.
            db.encode_with_integrity(&message, &refs, alive)?;
            let mut b = can_tools::open(&bus_of(&bus)?)?;
            for k in 0..repeat {
                let a = alive.wrapping_add(k as u8) & 0x0F;
                let f = db.encode_with_integrity(&message, &refs, a)?;
                b.send(&f)?;
                println!("{}  {}", b.name(), can_tools::describe(&db, &f));
                if k + 1 < repeat {
                    std::thread::sleep(std::time::Duration::from_millis(period_ms));
                }
            }
            Ok(())
        }
        CanCmd::Bench { cycles, dbc, port } => {
            let db = std::sync::Arc::new(Database::load(&dbc)?);
            println!("| bus | cycles | decision → frame received p50 / p99 / max | 100 Hz period jitter p50 / p99 / max | lost |");
            println!("|---|---|---|---|---|");
            for cfg in [bus_of("in-process")?, bus_of(&format!("udp:{port}"))?] {
                let r = can_tools::bench(db.clone(), &cfg, cycles)?;
                println!(
                    "| {} | {} | {:.1} / {:.1} / {:.1} µs | {:.1} / {:.1} / {:.1} µs | {} |",
                    r.bus,
                    r.cycles,
                    r.latency_us[0],
                    r.latency_us[1],
                    r.latency_us[2],
                    r.jitter_us[0],
                    r.jitter_us[1],
                    r.jitter_us[2],
                    r.lost
                );
            }
            Ok(())
        }
    }
}

fn main() -> anyhow::Result<()> {
    init_logging();
    match Cli::parse().cmd {
        Cmd::Run {
            common,
            exit_at_goal,
            duration_s,
            seed,
            world,
            map,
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
                world: world.into(),
                map,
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
            world,
            duration_s,
            bench,
            map,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            if bench {
                return bench_sim(&path, &common.overrides);
            }
            let opts: WorldOptions = world.into();
            let report = simulate::run(&cfg, &opts, duration_s.unwrap_or(f64::INFINITY), map.as_deref())?;
            let json = serde_json::to_string_pretty(&report)?;
            println!("{json}");
            if let Some(p) = &common.summary_json {
                std::fs::write(p, &json).with_context(|| format!("writing {}", p.display()))?;
            }
            Ok(())
        }
        Cmd::Map { cmd } => map(cmd),
        Cmd::Perceive {
            common,
            file,
            format,
            out,
            truth,
            repeat,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            let opts = tandem_vehicle::perceive::PerceiveOptions {
                file,
                format,
                out,
                truth,
                repeat,
            };
            let report = tandem_vehicle::perceive::run(&cfg.perception, &opts)?;
            for line in report.lines() {
                println!("{line}");
            }
            println!("wrote {0}/objects.json and {0}/bev.png", opts.out.display());
            Ok(())
        }
        Cmd::Experiment {
            common,
            scenario,
            pedestrians,
            runs,
            seeds,
            first_seed,
            compute_delay,
            planners,
            workers,
            timing_repeats,
            out,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            let (set_first, set_runs) = cfg.experiment.seeds(seeds);
            let first_seed = first_seed.unwrap_or(set_first);
            let runs = runs.unwrap_or(set_runs).max(1);
            let seed_set = cfg.experiment.set_of(first_seed, runs);
            let compute_delay = cfg
                .experiment
                .delay(compute_delay.unwrap_or(cfg.experiment.compute_delay));
            tracing::info!(
                "seeds {first_seed}..={} ({}), compute delay {}",
                first_seed + runs as u64 - 1,
                seed_set.map_or("neither the tuning nor the evaluation set", |s| s.name()),
                compute_delay.describe()
            );
            let spec = experiment::ExperimentSpec {
                scenario: scenario.clone(),
                pedestrians,
                runs,
                first_seed,
                planners,
                workers: workers.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
                timing_repeats: timing_repeats.max(1),
                progress: true,
                compute_delay,
                seed_set,
            };
            let results = experiment::run_matrix(&cfg, &spec)?;
            let dir = out.unwrap_or_else(|| PathBuf::from("reports/experiments").join(&scenario));
            let table = experiment::write_results(&cfg, &spec, &results, &dir).map_err(|e| anyhow::anyhow!("{e}"))?;
            println!("{table}");
            println!("results in {}", dir.display());
            Ok(())
        }
        Cmd::Can { cmd } => can(cmd),
        Cmd::EcuEmulator {
            common,
            bus,
            duration_s,
        } => {
            let path = common
                .config
                .clone()
                .unwrap_or_else(|| PathBuf::from("config/vehicle.toml"));
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            let bus = tandem_vehicle::can_tools::parse_bus(&bus).map_err(|e| anyhow::anyhow!(e))?;
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
                signal_hook::flag::register(sig, stop.clone())?;
            }
            let report =
                tandem_vehicle::ecu_process::run(&cfg, &bus, duration_s.map(std::time::Duration::from_secs_f64), stop)?;
            println!("SUMMARY {}", serde_json::to_string(&report)?);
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
            .map(|_| simulate::run(&cfg, &opts, f64::INFINITY, None))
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

fn map(cmd: MapCmd) -> anyhow::Result<()> {
    use tandem_vehicle::map_build;
    match cmd {
        MapCmd::Build {
            common,
            world,
            out,
            leaf_m,
            speed_mps,
            max_range_m,
        } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            let w = tandem_vehicle::world::World::load(&cfg.world, cfg.sim, &world.into())?;
            let opts = map_build::MapBuildOptions {
                out,
                leaf_m,
                speed_mps,
                max_range_m,
            };
            let r = map_build::build(w, &opts)?;
            println!(
                "{}: {} scans, {} returns ({} on pedestrians and cyclists left out) -> {} points at {} m: {} ({})",
                r.scenario,
                r.scans,
                r.returns,
                r.dynamic_returns,
                r.points,
                leaf_m,
                r.file.display(),
                r.png.display()
            );
            Ok(())
        }
        MapCmd::Check { common, file } => {
            let path = common.config_path("config/vehicle.toml");
            let cfg = VehicleConfig::load(&path, &common.overrides)?;
            let c = map_build::check(&file, &cfg.localization.map)?;
            println!(
                "{}: {} points ({} returns); x {:.1}..{:.1}, y {:.1}..{:.1}, z {:.1}..{:.1} m; \
                 {:.0} points/m² over {} m²; {} NDT voxels of {} m ({:.1} MB)",
                c.file.display(),
                c.points,
                c.returns,
                c.min_m[0],
                c.max_m[0],
                c.min_m[1],
                c.max_m[1],
                c.min_m[2],
                c.max_m[2],
                c.density_per_m2,
                c.occupied_m2,
                c.ndt_voxels,
                cfg.localization.map.resolution_m,
                c.ndt_memory_mb
            );
            Ok(())
        }
    }
}
