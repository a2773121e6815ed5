//! `make demo`: the vehicle and the tower on loopback through a scripted
//! story: the vehicle starts autonomously, the tower takes control, the
//! virtual operator drives, hands back to autonomy, and the vehicle finishes
//! its route. Prints the tower's live status lines and a summary.
//!
//! `tandem-demo --assist` (`make demo-assist`): `blocked-lane`, where the
//! vehicle stops before a construction zone and asks for help; the tower's
//! virtual operator accepts, passes on the opposing lane and hands back.
//! `--runs N` repeats it N times and prints the timings' p50 and p99
//! (`BENCHMARKS.md`, "Remote assistance").
use anyhow::{anyhow, Context};
use std::io::Write;
use std::time::{Duration, Instant};
use tandem_common::geometry::Vec2;
use tandem_common::lanelet2::LaneletMap;
use tandem_common::msg::mode_name;
use tandem_tests::plot::{plot_run, Mark, Sample};
use tandem_tests::{log_dir, repo_root, spawn_tower, spawn_vehicle, Client, Endpoints};

const ACQUIRE_AFTER_S: &str = "4";
const RELEASE_AFTER_S: &str = "14";

fn main() -> anyhow::Result<()> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(async {
            let args: Vec<String> = std::env::args().collect();
            let runs = match args.iter().position(|a| a == "--runs") {
                Some(i) => args
                    .get(i + 1)
                    .and_then(|n| n.parse::<usize>().ok())
                    .filter(|n| *n > 0)
                    .ok_or_else(|| anyhow!("--runs takes a positive count"))?,
                None => 1,
            };
            match (args.iter().any(|a| a == "--assist"), runs) {
                (true, 1) => assist_demo(true).await.map(|_| ()),
                (true, n) => assist_runs(n).await,
                (false, _) => demo().await,
            }
        })
}

async fn demo() -> anyhow::Result<()> {
    let ep = Endpoints::new();
    let logs = log_dir("demo");
    println!(
        "Tandem demo: vehicle veh-1 on the simulated test track, tower rct-1 on loopback port {}",
        ep.port
    );
    println!("story: autonomous start → tower takes control after {ACQUIRE_AFTER_S} s → virtual operator drives {RELEASE_AFTER_S} s → back to autonomy → goal");
    println!("logs: {}\n", logs.display());
    let mut veh = spawn_vehicle(
        &ep,
        "veh-1",
        &["--exit-at-goal", "--set", "media.bind_addrs=[\"127.0.0.1:0\"]"],
        &logs,
    )?;
    // The three cameras and the cabin audio go to the tower too: windows
    // when a display exists, otherwise decoded and measured only.
    let media_dir = repo_root().join("reports/demo-media");
    let media_dir_arg = media_dir.display().to_string();
    let headless = std::env::var_os("DISPLAY").is_none();
    let mut tower = spawn_tower(
        &ep,
        "rct-1",
        &[
            "--set",
            "media.enabled=true",
            "--set",
            "media.bind_addrs=[\"127.0.0.1:0\"]",
            "--media-report",
            &media_dir_arg,
            if headless {
                "--headless"
            } else {
                "--set=media.display=\"auto\""
            },
            "--vehicle",
            "veh-1",
            "--input",
            "virtual-operator",
            "--acquire-after-s",
            ACQUIRE_AFTER_S,
            "--release-after-s",
            RELEASE_AFTER_S,
            "--resume-autonomy",
            "--exit-after-release",
        ],
        &logs,
    )?;
    let client = Client::connect(&ep).await?;
    let mut states = client.states("veh-1").await?;
    let mut samples: Vec<Sample> = Vec::new();
    let mut last_line = Instant::now();
    let start = Instant::now();
    let mut printed = 0;
    let mut tower_done = None;
    let veh_status = loop {
        let out = tower.stdout();
        for line in out.lines().skip(printed) {
            if !line.starts_with("SUMMARY") {
                println!("{line}");
            }
            printed += 1;
        }
        std::io::stdout().flush().ok();
        if tower_done.is_none() {
            tower_done = tower.try_wait();
            if tower_done.is_some() {
                println!("-- tower released control and left; the vehicle drives on autonomously");
            }
        }
        drain_states(&mut states, &mut samples);
        if tower_done.is_some() && last_line.elapsed() >= Duration::from_secs(1) {
            if let Some(s) = samples.last() {
                println!(
                    "[demo] veh-1: {:<10} {:5.2} m/s  x {:7.2} y {:7.2}",
                    mode_name(s.mode),
                    s.speed_mps,
                    s.p.x,
                    s.p.y
                );
            }
            last_line = Instant::now();
        }
        if let Some(s) = veh.try_wait() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(180) {
            return Err(anyhow!(
                "the vehicle did not finish within 180 s; see {}",
                logs.display()
            ));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    if !veh_status.success() {
        return Err(anyhow!("vehicle exited with {veh_status}: {}", veh.stderr()));
    }
    if tower.wait_exit(Duration::from_secs(5)).is_none() {
        tower.terminate();
        tower.wait_exit(Duration::from_secs(5));
    }
    let v = veh.summary().context("vehicle summary")?;
    let t = tower.summary().context("tower summary")?;
    println!("\n==== Tandem demo summary ====");
    println!(
        "distance driven      {:.1} m of a {:.1} m route (goal reached: {})",
        v["distance_m"].as_f64().unwrap_or(0.0),
        v["route_length_m"].as_f64().unwrap_or(0.0),
        v["goal_reached"]
    );
    println!("duration             {:.1} s", v["duration_s"].as_f64().unwrap_or(0.0));
    println!("mode changes");
    for m in v["mode_changes"].as_array().into_iter().flatten() {
        println!("  {}", m.as_str().unwrap_or_default());
    }
    println!(
        "commands             sent {} by the tower, applied {} by the vehicle, rejected {}",
        t["commands_sent"], v["commands_applied"], v["commands_rejected"]
    );
    println!(
        "command latency      p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms (tower send → actuators)",
        v["command_latency_p50_ms"].as_f64().unwrap_or(0.0),
        v["command_latency_p99_ms"].as_f64().unwrap_or(0.0),
        v["command_latency_max_ms"].as_f64().unwrap_or(0.0)
    );
    println!(
        "round-trip time      p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} status probes",
        t["rtt_p50_ms"].as_f64().unwrap_or(0.0),
        t["rtt_p99_ms"].as_f64().unwrap_or(0.0),
        t["rtt_max_ms"].as_f64().unwrap_or(0.0),
        t["rtt_samples"]
    );
    println!(
        "discovery            {:.0} ms after the tower started",
        t["discovery_ms"].as_f64().unwrap_or(0.0)
    );
    if let Some(cams) = t["media"]["cameras"].as_array() {
        for c in cams {
            println!(
                "video {:<12} {} frames, {:.1} fps, glass-to-glass p50 {:.1} ms p95 {:.1} ms, {:.0} kbit/s",
                c["name"].as_str().unwrap_or_default(),
                c["frames_decoded"],
                c["fps_received"].as_f64().unwrap_or(0.0),
                c["latency_p50_ms"].as_f64().unwrap_or(0.0),
                c["latency_p95_ms"].as_f64().unwrap_or(0.0),
                c["mean_kbps"].as_f64().unwrap_or(0.0)
            );
        }
        println!("media report         {}", media_dir.join("media-report.md").display());
    }
    let map = LaneletMap::load(&repo_root().join("config/maps/tandem_test_track.osm"), None)?;
    let bounds: Vec<Vec<Vec2>> = map
        .lanelets
        .values()
        .flat_map(|l| [l.left.clone(), l.right.clone()])
        .collect();
    std::fs::create_dir_all(repo_root().join("reports"))?;
    let png = repo_root().join("reports/demo.png");
    plot_and_check(
        &png,
        "Tandem demo: veh-1 driven by autonomy and by rct-1's virtual operator",
        &bounds,
        &samples,
        &[],
        &v,
    )
}

/// The timings of one assistance story, s (the tower's display delay, ms).
#[derive(Debug, Default)]
struct AssistTimings {
    standstill_to_request_s: Option<f64>,
    request_to_shown_ms: Option<f64>,
    request_to_accepted_s: Option<f64>,
    request_to_first_command_s: Option<f64>,
    hand_back_to_moving_s: Option<f64>,
    contacts: usize,
}

/// `runs` assistance stories one after the other; each must reach its
/// goal. Prints every run's timings and their p50 / p99 (nearest rank).
async fn assist_runs(runs: usize) -> anyhow::Result<()> {
    let mut all = Vec::new();
    for run in 1..=runs {
        println!("\n==== run {run} of {runs} ====");
        let t = assist_demo(false).await.with_context(|| format!("run {run}"))?;
        println!("timings              {t:?}");
        all.push(t);
    }
    println!("\n==== {runs} runs: p50 / p99 (nearest rank) / max ====");
    let row = |name: &str, unit: &str, f: &dyn Fn(&AssistTimings) -> Option<f64>| {
        let v = tandem_common::stats::sorted(all.iter().filter_map(f).collect());
        println!(
            "{name:<28} {:>8.3} / {:>8.3} / {:>8.3} {unit}  (n = {})",
            tandem_common::stats::quantile(&v, 0.5),
            tandem_common::stats::quantile(&v, 0.99),
            v.last().copied().unwrap_or(f64::NAN),
            v.len()
        );
    };
    row("standstill -> request", "s", &|t| t.standstill_to_request_s);
    row("request -> tower shows it", "ms", &|t| t.request_to_shown_ms);
    row("request -> accepted", "s", &|t| t.request_to_accepted_s);
    row("request -> first command", "s", &|t| t.request_to_first_command_s);
    row("hand-back -> moving", "s", &|t| t.hand_back_to_moving_s);
    println!(
        "contacts                     {}",
        all.iter().map(|t| t.contacts).sum::<usize>()
    );
    Ok(())
}

/// The assistance story on `blocked-lane`, with the default inputs (LiDAR
/// perception, NDT + EKF localization); `live` prints the tower's lines as
/// they come.
async fn assist_demo(live: bool) -> anyhow::Result<AssistTimings> {
    let ep = Endpoints::new();
    let logs = log_dir("demo-assist");
    println!("Tandem assistance demo: veh-1 on blocked-lane (a construction zone closes its lane), tower rct-1 on loopback port {}", ep.port);
    println!("story: autonomous → stops before the zone → asks for help → the virtual operator accepts, passes on the opposing lane, hands back → goal");
    println!("logs: {}\n", logs.display());
    let mut veh = spawn_vehicle(
        &ep,
        "veh-1",
        &["--scenario", "blocked-lane", "--exit-at-goal", "--duration-s", "150"],
        &logs,
    )?;
    let mut tower = spawn_tower(
        &ep,
        "rct-1",
        &[
            "--vehicle",
            "veh-1",
            "--input",
            "virtual-operator",
            "--headless",
            "--set",
            "virtual_operator.map=\"maps/tandem_town.osm\"",
            "--set",
            "virtual_operator.route=[2001, 2002, 2003, 2004]",
        ],
        &logs,
    )?;
    let client = Client::connect(&ep).await?;
    let mut states = client.states("veh-1").await?;
    let (mut samples, mut printed, start) = (Vec::new(), 0, Instant::now());
    let status = loop {
        for line in tower.stdout().lines().skip(printed) {
            if live && !line.starts_with("SUMMARY") {
                println!("{}", line.replace('\u{7}', ""));
            }
            printed += 1;
        }
        drain_states(&mut states, &mut samples);
        if let Some(s) = veh.try_wait() {
            break s;
        }
        if start.elapsed() > Duration::from_secs(170) {
            return Err(anyhow!(
                "the vehicle did not finish within 170 s; see {}",
                logs.display()
            ));
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    tower.interrupt();
    tower.wait_exit(Duration::from_secs(10));
    if !status.success() {
        return Err(anyhow!("vehicle exited with {status}: {}", veh.stderr()));
    }
    let v = veh.summary().context("vehicle summary")?;
    let t = tower.summary().context("tower summary")?;
    println!("\n==== Tandem assistance demo summary ====");
    println!("inputs               {}", v["inputs"].as_str().unwrap_or_default());
    println!("mode changes");
    for m in v["mode_changes"].as_array().into_iter().flatten() {
        println!("  {}", m.as_str().unwrap_or_default());
    }
    let f = |x: &serde_json::Value| x.as_f64();
    let mut marks = Vec::new();
    let mut timings = AssistTimings::default();
    for r in v["assistance"].as_array().into_iter().flatten() {
        let raised = f(&r["raised_t_s"]).unwrap_or(0.0);
        if timings.request_to_accepted_s.is_none() {
            let since = |k: &str| f(&r[k]).map(|x| x - raised);
            timings.standstill_to_request_s = since("standstill_t_s").map(|x| -x);
            timings.request_to_accepted_s = since("accepted_t_s");
            timings.request_to_first_command_s = since("first_command_t_s");
            timings.hand_back_to_moving_s = f(&r["moving_again_t_s"]).zip(f(&r["closed_t_s"])).map(|(m, c)| m - c);
        }
        let after = |k: &str| f(&r[k]).map_or("-".to_owned(), |x| format!("{:+.2} s", x - raised));
        println!(
            "request #{}           {} ({}) at {raised:.2} s; standing since {}; accepted by {} {}; first remote command {}; closed ({}) {}; autonomy moving again {}",
            r["id"],
            r["reason"].as_str().unwrap_or_default(),
            r["detail"].as_str().unwrap_or_default(),
            after("standstill_t_s"),
            r["accepted_by"].as_str().unwrap_or_default(),
            after("accepted_t_s"),
            after("first_command_t_s"),
            r["closing"].as_str().unwrap_or("open"),
            after("closed_t_s"),
            after("moving_again_t_s"),
        );
        marks.push(Mark {
            t_s: raised,
            label: format!("request #{}", r["id"]),
        });
        if let Some(a) = f(&r["accepted_t_s"]) {
            marks.push(Mark {
                t_s: a,
                label: "accepted".into(),
            });
        }
        if let Some(c) = f(&r["closed_t_s"]) {
            marks.push(Mark {
                t_s: c,
                label: r["closing"].as_str().unwrap_or_default().replace('_', " "),
            });
        }
    }
    timings.request_to_shown_ms = t["assistance"]
        .as_array()
        .and_then(|a| a.first())
        .and_then(|s| f(&s["shown_after_ms"]));
    for s in t["assistance"].as_array().into_iter().flatten() {
        println!(
            "tower shown after     {:.1} ms (request #{})",
            f(&s["shown_after_ms"]).unwrap_or(f64::NAN),
            s["request_id"]
        );
    }
    let contacts = v["collisions"].as_array().map_or(0, |c| c.len());
    timings.contacts = contacts;
    println!("contacts             {contacts} {}", v["collisions"]);
    println!("goal reached         {}", v["goal_reached"]);
    let map = LaneletMap::load(&repo_root().join("config/maps/tandem_town.osm"), None)?;
    let near = |p: &Vec2| samples.iter().any(|s| s.p.dist(*p) < 25.0);
    let bounds: Vec<Vec<Vec2>> = map
        .lanelets
        .values()
        .flat_map(|l| [l.left.clone(), l.right.clone()])
        .filter(|b| b.iter().any(near))
        .collect();
    std::fs::create_dir_all(repo_root().join("reports"))?;
    let png = repo_root().join("reports/demo-assist.png");
    plot_and_check(
        &png,
        "Tandem: veh-1 asks for help on blocked-lane, rct-1's virtual operator passes and hands back",
        &bounds,
        &samples,
        &marks,
        &v,
    )?;
    Ok(timings)
}

/// Writes the run's plot, says where, and fails when the vehicle (summary
/// `v`) did not reach its goal.
fn plot_and_check(
    png: &std::path::Path,
    title: &str,
    bounds: &[Vec<Vec2>],
    samples: &[Sample],
    marks: &[Mark],
    v: &serde_json::Value,
) -> anyhow::Result<()> {
    plot_run(png, title, bounds, samples, marks)?;
    println!(
        "plot                 {} ({} state samples)",
        png.display(),
        samples.len()
    );
    if v["goal_reached"] != serde_json::Value::Bool(true) {
        return Err(anyhow!("the vehicle stopped without reaching its goal"));
    }
    Ok(())
}

/// The state samples received so far, for the plot.
fn drain_states(
    states: &mut tokio::sync::mpsc::UnboundedReceiver<(tandem_common::msg::VehicleState, Instant)>,
    samples: &mut Vec<Sample>,
) {
    while let Ok((st, _)) = states.try_recv() {
        let p = st.pose.unwrap_or_default();
        samples.push(Sample {
            t_s: st.t_s,
            p: Vec2::new(p.x_m, p.y_m),
            speed_mps: st.speed_mps,
            mode: st.mode,
        });
    }
}
