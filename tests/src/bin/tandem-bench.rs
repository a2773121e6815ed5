//! Benchmarks that need the real processes (results go into BENCHMARKS.md):
//! - `latency`: remote command latency, tower send → vehicle actuators.
//! - `deadman`: time from the last command to SafeStop and to standstill
//!   over repeated `kill -9` of the tower.
//! - `media`: glass-to-glass video latency on loopback for 1 and 3 cameras,
//!   with the vehicle's and the tower's CPU use.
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
            &["--input", "virtual-operator"],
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

fn main() -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
    match Cli::parse().cmd {
        Cmd::Latency { commands } => rt.block_on(latency(commands)),
        Cmd::Deadman { kills } => rt.block_on(deadman(kills)),
        Cmd::Media { cameras, seconds } => rt.block_on(media(cameras, seconds)),
        Cmd::Stalls { seconds } => {
            spin_stalls(seconds);
            Ok(())
        }
    }
}
