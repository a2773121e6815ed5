//! One degradation case: the real `vehicle` and `tower` binaries, each in
//! its own namespace, over an emulated link, with the virtual operator
//! driving; the result is both processes' summaries and the link counters.
use super::link::{EmulatedLink, VEHICLE_ADDR};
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
    /// The vehicle's SUMMARY.
    pub vehicle: serde_json::Value,
    /// The tower's SUMMARY.
    pub tower: serde_json::Value,
    /// Vehicle → tower link counters.
    pub up: serde_json::Value,
    /// Tower → vehicle link counters.
    pub down: serde_json::Value,
}

/// Runs `profile` for `duration_s` with namespaces tagged `tag`, logs in
/// `logs`; `every_second` sees the link counters once a second.
pub fn run_case(
    profile: &LinkProfile,
    duration_s: f64,
    tag: &str,
    logs: &Path,
    mut every_second: impl FnMut(f64, &serde_json::Value, &serde_json::Value),
) -> anyhow::Result<CaseReport> {
    let link = EmulatedLink::start(profile, tag, 7)?;
    let ep = Endpoints::on(VEHICLE_ADDR, 7447);
    let d = format!("{duration_s}");
    let mut veh = spawn_vehicle_in(&link.vehicle, &ep, "veh-n", &["--duration-s", &d], logs)?;
    // The tower hands the vehicle back to autonomy 1.5 s before the end, so
    // the end of the case is not mistaken for a link failure.
    let release = format!("{}", duration_s - 1.5);
    let td = format!("{}", duration_s - 0.5);
    let mut tower = spawn_tower_in(
        &link.tower,
        &ep,
        "rct-n",
        &[
            "--input",
            "virtual-operator",
            "--release-after-s",
            &release,
            "--resume-autonomy",
            "--exit-after-release",
            "--duration-s",
            &td,
        ],
        logs,
    )?;
    let start = Instant::now();
    let limit = Duration::from_secs_f64(duration_s + 30.0);
    let mut next = 1.0;
    while veh.try_wait().is_none() && start.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(100));
        let t = start.elapsed().as_secs_f64();
        if t >= next {
            every_second(t, &link.up.snapshot(), &link.down.snapshot());
            next += 1.0;
        }
    }
    tower.wait_exit(Duration::from_secs(20));
    let vehicle = veh
        .summary()
        .ok_or_else(|| anyhow::anyhow!("the vehicle printed no SUMMARY (logs in {})", logs.display()))?;
    let tower = tower.summary().unwrap_or(serde_json::Value::Null);
    Ok(CaseReport {
        profile: profile.name.clone(),
        duration_s,
        vehicle,
        tower,
        up: link.up.snapshot(),
        down: link.down.snapshot(),
    })
}
