//! Benchmarks that need the real processes (results go into BENCHMARKS.md):
//! - `latency`: remote command latency, tower send → vehicle actuators.
//! - `deadman`: time from the last command to SafeStop and to standstill
//!   over repeated `kill -9` of the tower.
//! - `media`: glass-to-glass video latency on loopback for 1 and 3 cameras,
//!   with the vehicle's and the tower's CPU use.
//! - `perception`: the whole LiDAR pipeline (deskew to predict) on a real
//!   scan, each stage's share, and our Euclidean clustering side by side
//!   with PCL's.
//! - `ndt`: NDT scan matching on a real scan, ours (1 and 2 threads) and
//!   PCL's side by side, and the convergence basin.
//! - `overlay`: the tower's drawing per frame: objects projected into a
//!   camera picture, and the bird's-eye view.
use anyhow::{anyhow, Context};
use clap::{Parser, Subcommand};
use hdrhistogram::Histogram;
use indicatif::{ProgressBar, ProgressStyle};
use std::time::Duration;
use tandem_common::msg::Mode;
use tandem_tests::netem::run::cpu_s;
use tandem_tests::{log_dir, spawn_tower, spawn_vehicle, Client, Endpoints};

#[derive(Parser)]
#[command(name = "tandem-bench", about = "Tandem end-to-end benchmarks")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Command latency over loopback (vehicle-side histogram of send → apply).
    Latency {
        /// Commands to send.
        #[arg(long, default_value_t = 5000)]
        commands: u64,
    },
    /// Deadman response over repeated tower kills.
    Deadman {
        /// Number of kills.
        #[arg(long, default_value_t = 20)]
        kills: u32,
    },
    /// Glass-to-glass latency and CPU use over loopback.
    Media {
        /// Camera counts to measure, one run each.
        #[arg(long, value_delimiter = ',', default_value = "1,3")]
        cameras: Vec<usize>,
        /// Seconds of video per run (after set-up).
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
    },
    /// The whole LiDAR pipeline (deskew → ground → clusters → shapes →
    /// merge → track → predict) on a real scan fed again every 0.1 s, each
    /// stage's p50 / p99, and the plain 3-D Euclidean clustering of its
    /// obstacle returns, ours and PCL's (`pcl_cluster_extraction`), timed in
    /// the same run. Pin it to one core (`taskset -c 1`) for the one-core
    /// figure.
    Perception {
        /// The scan (PCD, KITTI .bin or nuScenes .pcd.bin).
        #[arg(long)]
        scan: std::path::PathBuf,
        /// Height of the sensor above the ground at its foot, metres.
        #[arg(long)]
        sensor_height_m: f32,
        /// Repetitions of our stages.
        #[arg(long, default_value_t = 100)]
        repeat: usize,
        /// Repetitions of the clustering comparison (each starts PCL's tool
        /// once).
        #[arg(long, default_value_t = 5)]
        pcl_repeat: usize,
    },
    /// NDT scan matching on a real scan (its own map; the scans are random
    /// halves of its returns with 2 cm noise, moved by known transforms
    /// within ±0.5 m / ±3°): our match time with Autoware's parameters on 1
    /// and 2 threads; ours against PCL's `pcl_ndt3d` with both terminating
    /// tightly (map build + match; PCL's process time less its map-only
    /// run); and the convergence basin from 0.5 / 1 / 2 m and 2 / 5 / 10°.
    Ndt {
        /// The scan (PCD, KITTI .bin or nuScenes .pcd.bin).
        #[arg(long)]
        scan: std::path::PathBuf,
        /// Registration cases timed.
        #[arg(long, default_value_t = 20)]
        cases: usize,
        /// Random initial errors per basin row.
        #[arg(long, default_value_t = 100)]
        basin_draws: usize,
    },
    /// The tower's drawing: the objects projected and drawn into a 640 × 360
    /// camera picture (every frame of every camera window), and the 900 ×
    /// 900 bird's-eye view with 2000 points (the live window, 5 Hz).
    Overlay {
        /// Objects in view.
        #[arg(long, value_delimiter = ',', default_value = "4,20")]
        objects: Vec<usize>,
        /// Frames drawn per figure.
        #[arg(long, default_value_t = 300)]
        frames: usize,
    },
    /// How long this machine takes the CPU from a busy thread: a spin loop
    /// on each core records every gap between two clock reads over 1 ms
    /// (the floor under any compute-bound figure, e.g. the planner cycle).
    Stalls {
        /// Seconds to spin.
        #[arg(long, default_value_t = 30.0)]
        seconds: f64,
    },
}

async fn media(cameras: Vec<usize>, seconds: f64) -> anyhow::Result<()> {
    let names = ["front", "front-left", "front-right"];
    println!("| cameras | frames decoded | decoded ratio | g2g p50 ms | p95 ms | max ms | fps per camera | vehicle CPU % | tower CPU % |");
    println!("|---|---|---|---|---|---|---|---|---|");
    for n in cameras {
        let n = n.clamp(1, names.len());
        let ep = Endpoints::new();
        let logs = log_dir(&format!("bench-media-{n}"));
        let list = names[..n]
            .iter()
            .map(|c| format!("\"{c}\""))
            .collect::<Vec<_>>()
            .join(",");
        let mut veh = spawn_vehicle(&ep, "veh-bm", &["--set", "media.bind_addrs=[\"127.0.0.1:0\"]"], &logs)?;
        let client = Client::connect(&ep).await?;
        client.wait_status("veh-bm", Duration::from_secs(20), |_| true).await?;
        let report = logs.join("report");
        let cams = format!("media.cameras=[{list}]");
        let total = (seconds + 2.0).to_string();
        let rep = report.display().to_string();
        let mut tower = spawn_tower(
            &ep,
            "rct-bm",
            &[
                "--set",
                "media.enabled=true",
                "--set",
                "media.bind_addrs=[\"127.0.0.1:0\"]",
                "--set",
                &cams,
                "--headless",
                "--media-report",
                &rep,
                "--duration-s",
                &total,
            ],
            &logs,
        )?;
        tower
            .wait_for_log("video from every camera", Duration::from_secs(20))
            .ok_or_else(|| anyhow!("no video: {}", tower.stderr()))?;
        // CPU over the steady part only.
        let (v0, t0) = (cpu_s(veh.pid()), cpu_s(tower.pid()));
        let start = std::time::Instant::now();
        let b = bar(seconds as u64, &format!("{n} camera(s)"));
        while start.elapsed().as_secs_f64() < seconds - 0.5 {
            tokio::time::sleep(Duration::from_secs(1)).await;
            b.set_position(start.elapsed().as_secs());
        }
        let (v1, t1) = (cpu_s(veh.pid()), cpu_s(tower.pid()));
        let wall = start.elapsed().as_secs_f64();
        b.finish_and_clear();
        tower.wait_exit(Duration::from_secs(30));
        veh.terminate();
        veh.wait_exit(Duration::from_secs(10));
        let text = std::fs::read_to_string(report.join("media-report.json")).context("media report")?;
        let r: serde_json::Value = serde_json::from_str(&text)?;
        let cams = r["cameras"].as_array().cloned().unwrap_or_default();
        let worst = |k: &str| cams.iter().map(|c| c[k].as_f64().unwrap_or(0.0)).fold(0.0, f64::max);
        let decoded: u64 = cams.iter().map(|c| c["frames_decoded"].as_u64().unwrap_or(0)).sum();
        let ratio = cams
            .iter()
            .map(|c| c["decoded_ratio"].as_f64().unwrap_or(0.0))
            .fold(1.0, f64::min);
        let fps = cams
            .iter()
            .map(|c| c["fps_received"].as_f64().unwrap_or(0.0))
            .sum::<f64>()
            / cams.len().max(1) as f64;
        let pct = |a: Option<f64>, b: Option<f64>| match (a, b) {
            (Some(a), Some(b)) => format!("{:.0}", (b - a) / wall * 100.0),
            _ => "n/a".into(),
        };
        println!(
            "| {n} | {decoded} | {ratio:.3} | {:.1} | {:.1} | {:.1} | {fps:.1} | {} | {} |",
            worst("latency_p50_ms"),
            worst("latency_p95_ms"),
            worst("latency_max_ms"),
            pct(v0, v1),
            pct(t0, t1)
        );
        eprintln!("report: {}", report.display());
    }
    Ok(())
}

/// Times the tower's camera overlay and bird's-eye view.
fn overlay(counts: &[usize], frames: usize) -> anyhow::Result<()> {
    use tandem_common::msg::{
        CameraCalibration, ObjectClass, ObstaclePoints, Pose2D, TrackedObject, TrackedObjects, VehicleState,
    };
    use tandem_tower::media::camera_overlay::{draw, project, Pinhole};
    let cal = CameraCalibration {
        name: "front".into(),
        x_m: 1.9,
        z_m: 1.45,
        pitch_deg: 8.0,
        hfov_deg: 75.0,
        width_px: 640,
        height_px: 360,
        ..Default::default()
    };
    let cam = Pinhole::new(&cal).ok_or_else(|| anyhow!("calibration"))?;
    let state = VehicleState {
        pose: Some(Pose2D::default()),
        ..Default::default()
    };
    println!("| objects | camera overlay p50 ms | p99 ms | bird's-eye view p50 ms | p99 ms |");
    println!("|---|---|---|---|---|");
    for &n in counts {
        // Walkers spread over the view, 6–30 m ahead.
        let objects = TrackedObjects {
            objects: (0..n)
                .map(|k| TrackedObject {
                    id: 2_000_000 + k as u32,
                    class: ObjectClass::Pedestrian as i32,
                    pose: Some(Pose2D {
                        x_m: 6.0 + 24.0 * (k as f64 + 0.5) / n as f64,
                        y_m: -5.0 + 10.0 * ((k * 7) % n) as f64 / n as f64,
                        yaw_rad: 0.0,
                    }),
                    length_m: 0.6,
                    width_m: 0.6,
                    height_m: 1.75,
                    ..Default::default()
                })
                .collect(),
            ..Default::default()
        };
        let points = ObstaclePoints {
            dx_cm: (0..2000).map(|k| (k % 50) * 60 - 1500).collect(),
            dy_cm: (0..2000).map(|k| (k / 50) * 70 - 1400).collect(),
            ..Default::default()
        };
        let mut cam_h = Histogram::<u64>::new(3)?;
        let mut bev_h = Histogram::<u64>::new(3)?;
        let b = bar(frames as u64, &format!("{n} objects"));
        for i in 0..frames {
            let t = std::time::Instant::now();
            let outlines = project(&cam, &state, &objects, 640, 360);
            let pic = draw(&outlines, 640, 360).map_err(|e| anyhow!(e))?;
            std::hint::black_box(pic);
            cam_h.record(t.elapsed().as_micros() as u64)?;
            // The view is drawn at 5 Hz: a sixth as many frames.
            if i % 6 == 0 {
                let t = std::time::Instant::now();
                let rgb =
                    tandem_tower::bev::render_rgb(Some(&state), &objects, Some(&points)).map_err(|e| anyhow!(e))?;
                std::hint::black_box(rgb);
                bev_h.record(t.elapsed().as_micros() as u64)?;
            }
            b.inc(1);
        }
        b.finish_and_clear();
        let ms = |h: &Histogram<u64>, q| h.value_at_quantile(q) as f64 / 1000.0;
        println!(
            "| {n} | {:.2} | {:.2} | {:.1} | {:.1} |",
            ms(&cam_h, 0.5),
            ms(&cam_h, 0.99),
            ms(&bev_h, 0.5),
            ms(&bev_h, 0.99)
        );
    }
    Ok(())
}

fn bar(len: u64, msg: &str) -> ProgressBar {
    let b = ProgressBar::new(len);
    b.set_style(ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} ({elapsed})").expect("valid template"));
    b.set_message(msg.to_owned());
    b
}

/// Measures how late a 10 ms sleep wakes up on this machine while the
/// benchmark runs: the scheduling floor under every latency figure.
fn start_stall_probe(stop: std::sync::Arc<std::sync::atomic::AtomicBool>) -> std::thread::JoinHandle<Histogram<u64>> {
    std::thread::spawn(move || {
        let mut h = Histogram::<u64>::new_with_bounds(1, 10_000_000, 3).expect("valid bounds");
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            let t = std::time::Instant::now();
            std::thread::sleep(Duration::from_millis(10));
            let over_us = t.elapsed().as_micros().saturating_sub(10_000) as u64;
            h.saturating_record(over_us.max(1));
        }
        h
    })
}

/// Spins `seconds` on every core, recording each gap over 1 ms between two
/// consecutive clock reads; prints the gap rate per threshold and the maximum.
fn spin_stalls(seconds: f64) {
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let gaps: Vec<Vec<f64>> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..cores)
            .map(|_| {
                s.spawn(move || {
                    let start = std::time::Instant::now();
                    let (mut last, mut gaps) = (start, Vec::new());
                    while last.duration_since(start).as_secs_f64() < seconds {
                        let now = std::time::Instant::now();
                        let g = now.duration_since(last).as_secs_f64() * 1e3;
                        if g > 1.0 {
                            gaps.push(g);
                        }
                        last = now;
                    }
                    gaps
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().expect("spin thread")).collect()
    });
    println!("| thread | gaps > 2 ms [1/s] | > 5 ms | > 10 ms | > 20 ms | > 40 ms | max [ms] |");
    println!("|---|---|---|---|---|---|---|");
    for (i, g) in gaps.iter().enumerate() {
        let rate = |ms: f64| g.iter().filter(|&&x| x > ms).count() as f64 / seconds;
        println!(
            "| {i} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} |",
            rate(2.0),
            rate(5.0),
            rate(10.0),
            rate(20.0),
            rate(40.0),
            g.iter().copied().fold(0.0, f64::max)
        );
    }
}

fn report_stalls(h: &Histogram<u64>) {
    let late = h
        .iter_recorded()
        .filter(|v| v.value_iterated_to() > 5_000)
        .map(|v| v.count_at_value())
        .sum::<u64>();
    println!(
        "host scheduling during the run: a 10 ms sleep overslept p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms; {:.2} % of {} sleeps late by > 5 ms",
        h.value_at_quantile(0.5) as f64 / 1000.0,
        h.value_at_quantile(0.99) as f64 / 1000.0,
        h.max() as f64 / 1000.0,
        100.0 * late as f64 / h.len().max(1) as f64,
        h.len()
    );
}

async fn latency(commands: u64) -> anyhow::Result<()> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let probe = start_stall_probe(stop.clone());
    let ep = Endpoints::new();
    let logs = log_dir("bench-latency");
    let _veh = spawn_vehicle(&ep, "veh-b", &[], &logs)?;
    let client = Client::connect(&ep).await?;
    client.wait_status("veh-b", Duration::from_secs(20), |_| true).await?;
    let script = logs.join("gentle.txt");
    // Drive slowly and straight so the route lasts the whole benchmark.
    std::fs::write(&script, "0 0.0 0.3\n3 0.0 0.0\n")?;
    let mut tower = spawn_tower(
        &ep,
        "rct-b",
        &["--input", "script", "--script", script.to_str().unwrap()],
        &logs,
    )?;
    let b = bar(commands, "commands applied");
    let status = loop {
        tokio::time::sleep(Duration::from_millis(200)).await;
        let Some(s) = client.status("veh-b").await else {
            continue;
        };
        let applied = s.diagnostics.as_ref().map(|d| d.commands_applied).unwrap_or(0);
        b.set_position(applied.min(commands));
        if applied >= commands {
            break s;
        }
        if tower.try_wait().is_some() {
            return Err(anyhow!("tower exited early: {}", tower.stderr()));
        }
    };
    b.finish();
    tower.kill9();
    let d = status.diagnostics.context("diagnostics")?;
    let l = d.command_latency.context("latency summary")?;
    let rejected: u64 = d.rejected_commands.iter().map(|c| c.count).sum();
    println!(
        "command latency over {} commands (tower send → vehicle actuators, loopback): p50 {:.3} ms  p99 {:.3} ms  max {:.3} ms; rejected {rejected}",
        l.count, l.p50_ms, l.p99_ms, l.max_ms
    );
    println!(
        "vehicle physics-loop deadline misses during the run: {}",
        d.deadline_misses
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    report_stalls(&probe.join().map_err(|_| anyhow!("stall probe panicked"))?);
    Ok(())
}

async fn deadman(kills: u32) -> anyhow::Result<()> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let probe = start_stall_probe(stop.clone());
    let ep = Endpoints::new();
    let logs = log_dir("bench-deadman");
    let _veh = spawn_vehicle(&ep, "veh-b", &[], &logs)?;
    let client = Client::connect(&ep).await?;
    client.wait_status("veh-b", Duration::from_secs(20), |_| true).await?;
    let mut to_stop = Histogram::<u64>::new(3)?;
    let mut to_still = Histogram::<u64>::new(3)?;
    let b = bar(kills as u64, "tower kills");
    for i in 0..kills {
        let mut tower = spawn_tower(
            &ep,
            "rct-b",
            &["--input", "virtual-operator", "--acquire-after-s", "0"],
            &logs.join(format!("run{i}")),
        )?;
        client
            .wait_status("veh-b", Duration::from_secs(20), |s| {
                s.state
                    .as_ref()
                    .is_some_and(|st| st.mode == Mode::Remote as i32 && st.speed_mps > 1.5)
            })
            .await?;
        tower.kill9();
        let s = client
            .wait_status("veh-b", Duration::from_secs(10), |s| {
                s.standstill_t_s > s.last_command_t_s && s.safe_stop_t_s > s.last_command_t_s
            })
            .await?;
        to_stop.record(((s.safe_stop_t_s - s.last_command_t_s) * 1e6) as u64)?;
        to_still.record(((s.standstill_t_s - s.last_command_t_s) * 1e6) as u64)?;
        b.inc(1);
    }
    b.finish();
    let ms = |h: &Histogram<u64>, q: f64| h.value_at_quantile(q) as f64 / 1000.0;
    println!(
        "last command → SafeStop over {kills} kills: min {:.1} ms  p50 {:.1} ms  max {:.1} ms",
        to_stop.min() as f64 / 1000.0,
        ms(&to_stop, 0.5),
        to_stop.max() as f64 / 1000.0
    );
    println!(
        "last command → standstill over {kills} kills: min {:.1} ms  p50 {:.1} ms  max {:.1} ms",
        to_still.min() as f64 / 1000.0,
        ms(&to_still, 0.5),
        to_still.max() as f64 / 1000.0
    );
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    report_stalls(&probe.join().map_err(|_| anyhow!("stall probe panicked"))?);
    Ok(())
}

/// p50 / p99 / max of `v` (ms) as a table cell.
fn percentiles(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| tandem_common::stats::quantile(&v, q);
    format!("{:.2} / {:.2} / {:.2}", at(0.5), at(0.99), at(1.0))
}

fn ndt(scan: &std::path::Path, n_cases: usize, basin_draws: usize) -> anyhow::Result<()> {
    use nalgebra::{Isometry3, Vector3};
    use rand::{Rng, SeedableRng};
    use std::time::Instant;
    use tandem_localization::{NdtMap, NdtMatcher};
    use tandem_tests::pcl_ndt;
    let params = pcl_ndt::localization_params()?;
    let cloud = tandem_pointcloud::read(scan, None).with_context(|| scan.display().to_string())?;
    let name = scan
        .file_name()
        .map_or("scan".into(), |n| n.to_string_lossy().into_owned());
    let cases = pcl_ndt::cases_from_scan(&name, &cloud, n_cases.max(1), 7, params.scan_leaf_m);
    let map_points = pcl_ndt::as_f64(&cases[0].map);
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let bar = ProgressBar::new((n_cases * 4 + 6 * basin_draws) as u64);
    bar.set_style(ProgressStyle::with_template("{msg} {bar:40} {pos}/{len}")?);
    let t = Instant::now();
    let map = NdtMap::build(&map_points, params.map)?;
    let build_ms = ms(t);
    println!(
        "{}: {} returns → {} voxels of {} m, built in {build_ms:.1} ms, {:.1} MB; scans of {}–{} points after the {} m leaf",
        scan.display(),
        map_points.len(),
        map.voxels().len(),
        params.map.resolution_m,
        map.memory_bytes() as f64 / 1e6,
        cases.iter().map(|c| c.scan.len()).min().unwrap_or(0),
        cases.iter().map(|c| c.scan.len()).max().unwrap_or(0),
        params.scan_leaf_m
    );
    // 1. Autoware's parameters, 1 and 2 threads.
    println!();
    println!("| match (Autoware's parameters) | threads | p50 / p99 / max ms | iterations p50 | error to truth p50 / max m |");
    println!("|---|---|---|---|---|");
    for threads in [1, 2] {
        bar.set_message(format!("ndt, {threads} thread(s)"));
        let mut p = params.ndt;
        p.threads = threads;
        let m = NdtMatcher::new(map.clone(), p)?;
        let (mut times, mut its, mut errs) = (vec![], vec![], vec![]);
        for c in &cases {
            let scan = pcl_ndt::as_f64(&c.scan);
            let t = Instant::now();
            let r = m.align(&scan, &Isometry3::identity())?;
            times.push(ms(t));
            its.push(r.iterations as f64);
            errs.push(pcl_ndt::pose_error(&r.pose, &c.truth).0);
            bar.inc(1);
        }
        let med = |v: &[f64]| tandem_common::stats::quantile(&tandem_common::stats::sorted(v.to_vec()), 0.5);
        let max = errs.iter().copied().fold(0.0, f64::max);
        println!(
            "| ours | {threads} | {} | {:.0} | {:.3} / {:.3} |",
            percentiles(times),
            med(&its),
            med(&errs),
            max
        );
    }
    // 2. Side by side with PCL, tight termination on both.
    let mut tight = params.ndt;
    tight.max_iterations = 100;
    tight.transformation_epsilon_m = 1e-3;
    tight.threads = 1;
    let pcl_params = pcl_ndt::PclNdtParams {
        resolution_m: params.map.resolution_m,
        step_size: tight.step_size_m,
        epsilon: 1e-6,
        iterations: tight.max_iterations,
    };
    let dir = std::env::temp_dir().join(format!("tandem-bench-ndt-{}", std::process::id()));
    let (mut ours, mut theirs, mut worst) = (vec![], vec![], (0.0f64, 0.0f64));
    let (mut agree, mut apart) = (0, vec![]);
    for c in &cases {
        bar.set_message("ours and PCL's");
        let scan = pcl_ndt::as_f64(&c.scan);
        let t = Instant::now();
        let m = NdtMatcher::new(NdtMap::build(&map_points, params.map)?, tight)?;
        let r = m.align(&scan, &Isometry3::identity())?;
        ours.push(ms(t));
        let base = pcl_ndt::ndt(&c.map, None, &pcl_params, &dir)?;
        let pcl = pcl_ndt::ndt(&c.map, Some(&c.scan), &pcl_params, &dir)?;
        theirs.push(pcl.wall_ms - base.wall_ms);
        let (dt, da) = pcl_ndt::pose_error(&r.pose, &pcl.pose);
        worst = (worst.0.max(dt), worst.1.max(da.to_degrees()));
        if dt <= 0.02 && da.to_degrees() <= 0.1 {
            agree += 1;
        } else {
            let to_truth = |pose| {
                let (t, a) = pcl_ndt::pose_error(pose, &c.truth);
                format!("{t:.3} m {:.2}°", a.to_degrees())
            };
            apart.push(format!(
                "{}: ours {} from the truth, PCL {}",
                c.name,
                to_truth(&r.pose),
                to_truth(&pcl.pose)
            ));
        }
        bar.inc(2);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let med = |v: &[f64]| tandem_common::stats::quantile(&tandem_common::stats::sorted(v.to_vec()), 0.5);
    println!();
    println!(
        "map build + match, tight termination, 1 thread, {} cases: ours p50 {:.1} ms, PCL p50 {:.1} ms \
         (pcl_ndt3d's wall time with the scan less without it: scan load, target voxels, match); PCL / ours = {:.1}; \
         {agree} of {} within 2 cm and 0.1° of each other; worst disagreement {:.4} m, {:.4}°",
        cases.len(),
        med(&ours),
        med(&theirs),
        med(&theirs) / med(&ours),
        cases.len(),
        worst.0,
        worst.1
    );
    for a in apart {
        println!("  apart: {a}");
    }
    // 2b. The EKF's steps (the augmented state of `extend_state_step` past states).
    {
        use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2, Vector6};
        use tandem_localization::{Ekf, EkfState, PoseMeasurement, TwistMeasurement};
        let state = EkfState {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.2,
            yaw_bias_rad: 0.0,
            vx_mps: 5.0,
            wz_radps: 0.05,
        };
        let mut ekf = Ekf::new(
            params.ekf,
            0.0,
            state,
            Matrix6::from_diagonal(&Vector6::new(0.1, 0.1, 0.01, 1e-4, 1.0, 0.1)),
        )?;
        let n = 2000;
        let (mut predict, mut twist, mut pose) = (vec![], vec![], vec![]);
        for k in 0..n {
            let t = Instant::now();
            ekf.predict();
            predict.push(ms(t) * 1e3);
            let now = ekf.time_s();
            let t = Instant::now();
            let _ = ekf.update_twist(&TwistMeasurement {
                stamp_s: now,
                twist: Vector2::new(5.0, 0.05),
                covariance: Matrix2::from_diagonal(&Vector2::new(0.0025, 1e-4)),
            });
            twist.push(ms(t) * 1e3);
            if k % 5 == 0 {
                let s = ekf.state();
                let t = Instant::now();
                let _ = ekf.update_pose(&PoseMeasurement {
                    stamp_s: now - 0.06,
                    pose: nalgebra::Vector3::new(s.x_m, s.y_m, s.yaw_rad),
                    covariance: Matrix3::from_diagonal(&nalgebra::Vector3::new(0.0025, 0.0025, 2.5e-5)),
                });
                pose.push(ms(t) * 1e3);
            }
        }
        let med = |v: &[f64]| tandem_common::stats::quantile(&tandem_common::stats::sorted(v.to_vec()), 0.5);
        let p99 = |v: &[f64]| tandem_common::stats::quantile(&tandem_common::stats::sorted(v.to_vec()), 0.99);
        println!();
        println!(
            "EKF ({} past states, a {}-dim state): predict p50 {:.0} µs / p99 {:.0} µs, twist update {:.0} / {:.0} µs, \
             pose update (60 ms late) {:.0} / {:.0} µs",
            params.ekf.extend_state_step,
            6 * (params.ekf.extend_state_step + 1),
            med(&predict),
            p99(&predict),
            med(&twist),
            p99(&twist),
            med(&pose),
            p99(&pose)
        );
    }
    // 3. The convergence basin, Autoware's parameters, 2 threads.
    let mut p = params.ndt;
    p.threads = 2;
    let m = NdtMatcher::new(map, p)?;
    let scan = pcl_ndt::as_f64(&pcl_ndt::cases_from_scan(&name, &cloud, 1, 99, params.scan_leaf_m)[0].scan);
    let truth = pcl_ndt::cases_from_scan(&name, &cloud, 1, 99, params.scan_leaf_m)[0].truth;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    println!();
    println!("| initial error | draws | within 0.1 m and 0.5° | reported converged | of those, wrong |");
    println!("|---|---|---|---|---|");
    for (label, metres, degrees) in [
        ("0.5 m", 0.5, 0.0),
        ("1 m", 1.0, 0.0),
        ("2 m", 2.0, 0.0),
        ("2° yaw", 0.0, 2.0),
        ("5° yaw", 0.0, 5.0),
        ("10° yaw", 0.0, 10.0),
    ] {
        bar.set_message(format!("basin {label}"));
        let (mut good, mut usable, mut wrong) = (0, 0, 0);
        for _ in 0..basin_draws {
            let heading: f64 = rng.gen_range(0.0..std::f64::consts::TAU);
            let sign: f64 = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let offset = Isometry3::new(
                Vector3::new(metres * heading.cos(), metres * heading.sin(), 0.0),
                Vector3::z() * (sign * degrees).to_radians(),
            );
            let guess = truth * offset;
            let r = m.align(&scan, &guess)?;
            let (et, ea) = pcl_ndt::pose_error(&r.pose, &truth);
            let ok = et <= 0.1 && ea.to_degrees() <= 0.5;
            good += ok as usize;
            usable += r.is_usable() as usize;
            wrong += (r.is_usable() && !ok) as usize;
            bar.inc(1);
        }
        println!("| {label} | {basin_draws} | {good} | {usable} | {wrong} |");
    }
    bar.finish_and_clear();
    Ok(())
}

/// The stages of [`perception`]'s whole pipeline, in order.
const PIPELINE: [&str; 7] = [
    "deskew (10 m/s, 0.2 rad/s)",
    "ground (scan ground filter)",
    "clusters (voxel grid, 2-D)",
    "shapes",
    "merge (no detections)",
    "track",
    "predict (4 s at 0.2 s)",
];

/// The scan's returns stamped as a spinning LiDAR's driver stamps them: an
/// organised cloud's column c fires at c / width of a 0.1 s revolution, an
/// unorganised one's returns by azimuth.
fn stamp_firing_times(cloud: &mut tandem_pointcloud::PointCloud) {
    let width = cloud.width.max(1);
    let organised = cloud.height > 1;
    for (i, q) in cloud.points.iter_mut().enumerate() {
        let turn = if organised {
            (i % width) as f32 / width as f32
        } else {
            q.y.atan2(q.x).rem_euclid(std::f32::consts::TAU) / std::f32::consts::TAU
        };
        q.time_s = 0.1 * turn;
    }
}

fn perception(scan: &std::path::Path, sensor_height_m: f32, repeat: usize, pcl_repeat: usize) -> anyhow::Result<()> {
    use std::time::Instant;
    use tandem_perception::{cluster, deskew, ground, merge, shape, Measurement, Tracker};
    let mut params = tandem_tests::pcl::perception_params()?;
    params.ground.sensor_height_m = sensor_height_m;
    let mut cloud = tandem_pointcloud::read(scan, None).with_context(|| scan.display().to_string())?;
    stamp_firing_times(&mut cloud);
    let twist = deskew::Twist {
        speed_mps: 10.0,
        yaw_rate_radps: 0.2,
    };
    let ms = |t: Instant| t.elapsed().as_secs_f64() * 1e3;
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); PIPELINE.len()];
    let mut whole = Vec::new();
    let mut tracker = Tracker::new(params.tracking);
    let bar = ProgressBar::new((repeat + pcl_repeat) as u64);
    let mut counts = (0, 0, 0);
    for k in 0..repeat.max(1) {
        // The same scan every 0.1 s, from a car standing still: its objects
        // become confirmed tracks after the birth hits, as in the loop.
        let t_s = 0.1 * k as f64;
        let mut lap = Vec::with_capacity(PIPELINE.len());
        let t0 = Instant::now();
        let mut t = t0;
        let mut record = |lap: &mut Vec<f64>| {
            lap.push(ms(t));
            t = Instant::now();
        };
        let deskewed = deskew::deskew_cloud(&cloud, 0.1, twist, deskew::Mount::default());
        record(&mut lap);
        let labels = ground::classify(&deskewed, &params.ground);
        record(&mut lap);
        let clusters = cluster::cluster(&deskewed, &labels, &params.cluster);
        record(&mut lap);
        let shapes: Vec<_> = clusters
            .iter()
            .map(|c| shape::estimate(&deskewed, c, &params.shape))
            .collect();
        record(&mut lap);
        let measured: Vec<Measurement> = shapes
            .iter()
            .map(|o| Measurement {
                class: tandem_types::ObjectClass::Unknown,
                position: o.rect.center,
                size: [o.rect.length, o.rect.width, o.z_range[1] - o.z_range[0]],
                yaw: o.rect.yaw,
                sigma_m: params.tracking.cluster_sigma_m,
            })
            .collect();
        let merged: Vec<Measurement> = merge(&[], &measured, &params.merge)
            .into_iter()
            .map(|o| o.measurement)
            .collect();
        record(&mut lap);
        tracker.update(t_s, &merged);
        record(&mut lap);
        let predicted: usize = tracker.confirmed().map(|track| track.predict(0.2, 20).len()).sum();
        record(&mut lap);
        whole.push(ms(t0));
        for (v, x) in times.iter_mut().zip(lap) {
            v.push(x);
        }
        counts = (
            labels
                .iter()
                .filter(|l| **l == tandem_perception::PointClass::Obstacle)
                .count(),
            shapes.len(),
            predicted / 20,
        );
        bar.inc(1);
    }
    let points = tandem_tests::pcl::obstacle_points(scan, &params, sensor_height_m)?;
    let c = params.cluster;
    let dir = std::env::temp_dir().join(format!("tandem-bench-pcl-{}", std::process::id()));
    let (mut ours, mut theirs, mut same) = (vec![], vec![], true);
    for _ in 0..pcl_repeat.max(1) {
        let t = Instant::now();
        let mine = cluster::euclidean_clusters(&points, c.tolerance_m, c.min_points, c.max_points);
        ours.push(ms(t));
        let pcl = tandem_tests::pcl::clusters(&points, c.tolerance_m, c.min_points, c.max_points, &dir)?;
        theirs.push(pcl.compute_ms);
        same &= pcl.clusters == mine;
        bar.inc(1);
    }
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&dir);
    let total: f64 = whole.iter().sum();
    let share = |v: &[f64]| 100.0 * v.iter().sum::<f64>() / total;
    println!(
        "{}: {} points, {} obstacle returns, {} objects, {} confirmed tracks predicted; {} repetitions",
        scan.display(),
        cloud.len(),
        counts.0,
        counts.1,
        counts.2,
        whole.len()
    );
    println!("| stage | p50 / p99 / max ms | share |");
    println!("|---|---|---|");
    for (name, v) in PIPELINE.iter().zip(&times) {
        println!("| {name} | {} | {:.0} % |", percentiles(v.clone()), share(v));
    }
    let first_three: Vec<f64> = (0..whole.len())
        .map(|i| times[1][i] + times[2][i] + times[3][i])
        .collect();
    println!(
        "| ground + clusters + shapes | {} | {:.0} % |",
        percentiles(first_three.clone()),
        share(&first_three)
    );
    println!("| whole pipeline | {} | 100 % |", percentiles(whole));
    let med = |v: &[f64]| tandem_common::stats::quantile(&tandem_common::stats::sorted(v.to_vec()), 0.5);
    println!();
    println!(
        "plain 3-D Euclidean clustering of the {} obstacle returns (tolerance {} m, {}..={} points), {} runs: \
         ours p50 {:.1} ms, PCL's EuclideanClusterExtraction p50 {:.1} ms (k-d tree build + extraction, as the tool times it); \
         PCL / ours = {:.2}; same clusters: {}",
        points.len(),
        c.tolerance_m,
        c.min_points,
        c.max_points,
        ours.len(),
        med(&ours),
        med(&theirs),
        med(&theirs) / med(&ours),
        if same { "yes" } else { "NO" }
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    match Cli::parse().cmd {
        Cmd::Latency { commands } => rt.block_on(latency(commands)),
        Cmd::Deadman { kills } => rt.block_on(deadman(kills)),
        Cmd::Media { cameras, seconds } => rt.block_on(media(cameras, seconds)),
        Cmd::Perception {
            scan,
            sensor_height_m,
            repeat,
            pcl_repeat,
        } => perception(&scan, sensor_height_m, repeat, pcl_repeat),
        Cmd::Ndt {
            scan,
            cases,
            basin_draws,
        } => ndt(&scan, cases, basin_draws),
        Cmd::Overlay { objects, frames } => overlay(&objects, frames),
        Cmd::Stalls { seconds } => {
            spin_stalls(seconds);
            Ok(())
        }
    }
}
