//! One degradation case: the real `vehicle` and `tower` binaries, each in
//! its own namespace, over an emulated link, with the virtual operator
//! driving, optionally with the vehicle's video streaming to the tower; the
//! result is both processes' summaries, the link counters, the tower's media
//! report and both processes' memory over the case.
use super::link::{EmulatedLink, TOWER_ADDR, VEHICLE_ADDR, ZENOH_PORT};
use super::profile::LinkProfile;
use crate::{spawn_tower_in, spawn_vehicle_in, Endpoints};
use std::path::Path;
use std::time::{Duration, Instant};

/// What a case produced (also written as JSON).
#[derive(Debug, Clone, serde::Serialize)]
pub struct CaseReport {
    /// Profile name.
    pub profile: String,
    /// Case length, s.
    pub duration_s: f64,
    /// The p99 target for the commands' one-way latency on this
    /// profile, ms ([`LinkProfile::command_latency_target_ms`]).
    pub command_latency_target_ms: f64,
    /// The link's outage windows `[start, end)` within the case, seconds
    /// after the link came up (the vehicle's clock starts a little later,
    /// once its process is up), in time order.
    pub outages_s: Vec<[f64; 2]>,
    /// The vehicle's SUMMARY.
    pub vehicle: serde_json::Value,
    /// The tower's SUMMARY.
    pub tower: serde_json::Value,
    /// Vehicle → tower link counters.
    pub up: serde_json::Value,
    /// Tower → vehicle link counters.
    pub down: serde_json::Value,
    /// The tower's `media-report.json` at the end (null without video).
    pub media: serde_json::Value,
    /// The vehicle's resident memory once a second, MiB.
    pub vehicle_rss_mib: Vec<f64>,
    /// The tower's resident memory once a second, MiB.
    pub tower_rss_mib: Vec<f64>,
    /// CPU the vehicle used over the case, % of one core.
    pub vehicle_cpu_pct: f64,
    /// CPU the tower used over the case, % of one core.
    pub tower_cpu_pct: f64,
}

/// CPU time (user + system) of process `pid` so far, s.
pub fn cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may contain spaces) start after ')'.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some(ticks / hz)
}

/// What a case streams besides the driving.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub enum Streams {
    /// Commands, state and plans only.
    #[default]
    Control,
    /// Also these cameras (empty: all the vehicle has) and the cabin audio,
    /// vehicle → tower (WebRTC).
    Video(Vec<String>),
}

/// What the runner sees once a second.
#[derive(Debug, Clone)]
pub struct Tick<'a> {
    /// Seconds since the link came up.
    pub t_s: f64,
    /// Vehicle → tower link counters.
    pub up: &'a serde_json::Value,
    /// Tower → vehicle link counters.
    pub down: &'a serde_json::Value,
    /// The tower's latest status line (mode, speed, rtt, commands sent).
    pub tower_status: Option<&'a str>,
    /// Resident memory of the vehicle and the tower, MiB.
    pub rss_mib: (f64, f64),
}

/// Resident memory of process `pid`, MiB (NaN once it is gone).
pub fn rss_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        })
        .map(|kib| kib / 1024.0)
        .unwrap_or(f64::NAN)
}

/// What the vehicle and the tower do over the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Story {
    /// The virtual operator takes control at once on the track and hands
    /// back 1.5 s before the end.
    Drive,
    /// `blocked-lane`: the vehicle asks for help, the virtual operator
    /// answers, passes the zone and hands back; the vehicle exits at its
    /// goal.
    Assist,
}

/// Runs `profile` for `duration_s` with namespaces tagged `tag`, logs in
/// `logs`, the tower given `tower_set` as `--set` overrides; `every_second` sees the link counters, the tower's status line
/// and both processes' memory once a second.
pub fn run_case(
    profile: &LinkProfile,
    duration_s: f64,
    tag: &str,
    streams: Streams,
    tower_set: &[String],
    logs: &Path,
    every_second: impl FnMut(&Tick),
) -> anyhow::Result<CaseReport> {
    run_story(
        profile,
        duration_s,
        tag,
        streams,
        tower_set,
        logs,
        Story::Drive,
        every_second,
    )
}

/// [`run_case`] with the given story.
#[allow(clippy::too_many_arguments)]
pub fn run_story(
    profile: &LinkProfile,
    duration_s: f64,
    tag: &str,
    streams: Streams,
    tower_set: &[String],
    logs: &Path,
    story: Story,
    mut every_second: impl FnMut(&Tick),
) -> anyhow::Result<CaseReport> {
    let link = EmulatedLink::start(profile, tag, 7)?;
    let ep = Endpoints::on(VEHICLE_ADDR, ZENOH_PORT);
    let d = format!("{duration_s}");
    let (video, cameras) = match &streams {
        Streams::Control => (false, String::new()),
        Streams::Video(c) => (
            true,
            format!(
                "media.cameras=[{}]",
                c.iter().map(|n| format!("\"{n}\"")).collect::<Vec<_>>().join(",")
            ),
        ),
    };
    let media_dir = logs.join("media");
    let (veh_bind, tower_bind) = (
        format!("media.bind_addrs=[\"{VEHICLE_ADDR}:0\"]"),
        format!("media.bind_addrs=[\"{TOWER_ADDR}:0\"]"),
    );
    // The suite measures the link. The oracle's objects keep the LiDAR ray
    // casting and perception of a debug agent off these 2-core machines:
    // with them, three cameras and the planner, a release to autonomy met a
    // 310 ms old plan (a SafeStop) in the handover case.
    let mut veh_args = vec!["--duration-s", &d, "--set", "autonomy.objects=sim-truth"];
    if story == Story::Assist {
        veh_args.extend(["--scenario", "blocked-lane", "--exit-at-goal"]);
    }
    if video {
        veh_args.extend(["--set", "media.enabled=true", "--set", &veh_bind]);
    }
    let mut veh = spawn_vehicle_in(&link.vehicle, &ep, "veh-n", &veh_args, logs)?;
    // The tower hands the vehicle back to autonomy 1.5 s before the end, so
    // the end of the case is not mistaken for a link failure.
    let release = format!("{}", duration_s - 1.5);
    let td = format!("{}", duration_s - 0.5);
    let media_arg = media_dir.display().to_string();
    let mut tower_args = match story {
        Story::Drive => vec![
            "--input",
            "virtual-operator",
            "--acquire-after-s",
            "0",
            "--release-after-s",
            &release,
            "--resume-autonomy",
            "--exit-after-release",
            "--duration-s",
            &td,
        ],
        Story::Assist => vec![
            "--input",
            "virtual-operator",
            "--set",
            "virtual_operator.map=\"maps/tandem_town.osm\"",
            "--set",
            "virtual_operator.route=[2001, 2002, 2003, 2004]",
            "--duration-s",
            &td,
        ],
    };
    if video {
        tower_args.extend([
            "--set",
            "media.enabled=true",
            "--set",
            &tower_bind,
            "--set",
            &cameras,
            "--headless",
            "--media-report",
            &media_arg,
        ]);
    }
    for o in tower_set {
        tower_args.extend(["--set", o]);
    }
    let mut tower = spawn_tower_in(&link.tower, &ep, "rct-n", &tower_args, logs)?;
    let start = Instant::now();
    let limit = Duration::from_secs_f64(duration_s + 30.0);
    let mut next = 1.0;
    let (mut vehicle_rss_mib, mut tower_rss_mib) = (Vec::new(), Vec::new());
    let (mut vehicle_cpu, mut tower_cpu) = ((0.0, 0.0), (0.0, 0.0));
    while veh.try_wait().is_none() && start.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(100));
        let t = start.elapsed().as_secs_f64();
        if t >= next {
            let rss = (rss_mib(veh.pid()), rss_mib(tower.pid()));
            if let Some(c) = cpu_s(veh.pid()) {
                vehicle_cpu = (c, t);
            }
            vehicle_rss_mib.push(rss.0);
            if tower.try_wait().is_none() {
                if let Some(c) = cpu_s(tower.pid()) {
                    tower_cpu = (c, t);
                }
                tower_rss_mib.push(rss.1);
            }
            let out = tower.stdout();
            let status = out.lines().rev().find(|l| l.contains(" veh-n: "));
            let (up, down) = (link.up.snapshot(), link.down.snapshot());
            every_second(&Tick {
                t_s: t,
                up: &up,
                down: &down,
                tower_status: status,
                rss_mib: rss,
            });
            next += 1.0;
        }
    }
    if story == Story::Assist {
        // The vehicle left at its goal: the operator has nothing more to do.
        tower.interrupt();
    }
    tower.wait_exit(Duration::from_secs(20));
    let vehicle = veh
        .summary()
        .ok_or_else(|| anyhow::anyhow!("the vehicle printed no SUMMARY (logs in {})", logs.display()))?;
    let tower = tower.summary().unwrap_or(serde_json::Value::Null);
    Ok(CaseReport {
        profile: profile.name.clone(),
        duration_s,
        command_latency_target_ms: profile.command_latency_target_ms(duration_s)?,
        outages_s: profile.outage_windows(duration_s),
        vehicle,
        tower,
        up: link.up.snapshot(),
        down: link.down.snapshot(),
        media: std::fs::read_to_string(media_dir.join("media-report.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(serde_json::Value::Null),
        vehicle_rss_mib,
        tower_rss_mib,
        vehicle_cpu_pct: 100.0 * vehicle_cpu.0 / vehicle_cpu.1.max(1e-9),
        tower_cpu_pct: 100.0 * tower_cpu.0 / tower_cpu.1.max(1e-9),
    })
}
