//! The network-degradation suite: the real `vehicle` and `tower` in their
//! own namespaces over an emulated link, the virtual operator driving and
//! the vehicle's three cameras streaming to the tower; each case writes
//! `reports/netem/<profile>.json`.
use tandem_tests::netem::profile::{LinkProfile, SHIPPED};
use tandem_tests::netem::run::{run_case, run_story, CaseReport, Story, Streams};
use tandem_tests::{log_dir, repo_root};

/// Resident memory either process may gain between the end of its start-up
/// (`WARM_UP_S`) and the end of a case, MiB. A leak of one 640×360 frame
/// per frame sent would add ~60 MiB/s at three cameras; the jitter buffers,
/// encoder queues and Zenoh's buffers are bounded well below this.
const MEMORY_GROWTH_BOUND_MIB: f64 = 48.0;
/// Start-up excluded from the memory bound (sessions, encoders, first
/// keyframes), s.
const WARM_UP_S: usize = 6;
/// What the suite allows the command latency p99 above the target
/// (`CaseReport::command_latency_target_ms`), ms. The target itself is
/// benchmark material (BENCHMARKS.md's matrix, met or missed per profile):
/// on this shared 2-vCPU VM, with debug binaries and three encoders, the
/// host's stalls of up to ~70 ms alone reach the p99 of 50 Hz commands. A
/// queueing fault (commands behind video or on a reliable link) costs far
/// more than this.
const LATENCY_ALLOWANCE_MS: f64 = 80.0;
/// How soon after an outage ends control must be back (the vehicle in
/// Remote), s: the tower's grant retry (`grant_retry_ms`, 1 s) and the
/// re-acquisition, with the vehicle's start-up as slack (its clock starts
/// after the link's, so a time on it is later on the link's).
const CONTROL_BACK_S: f64 = 3.0;
/// `run_case`'s tower hands the vehicle back to autonomy this long before
/// the end of a case, s: after that, not being in Remote is expected.
const RELEASE_BEFORE_END_S: f64 = 1.5;

fn case(name: &str, secs: f64, tag: &str) -> CaseReport {
    let p = LinkProfile::load(&repo_root(), name).unwrap();
    let logs = log_dir(&format!("netem-{name}"));
    let r = run_case(&p, secs, tag, Streams::Video(Vec::new()), &[], &logs, |_| {}).unwrap();
    let dir = repo_root().join("reports/netem");
    std::fs::create_dir_all(dir.join("rows")).unwrap();
    std::fs::write(
        dir.join(format!("{name}.json")),
        serde_json::to_string_pretty(&r).unwrap(),
    )
    .unwrap();
    std::fs::write(dir.join("rows").join(format!("{name}.md")), matrix_row(&r)).unwrap();
    write_matrix();
    eprintln!(
        "{name}: vehicle {}\ntower {}\nup {} down {}\nRSS MiB vehicle {:?}\ntower {:?}\nCPU % vehicle {:.0} tower {:.0}",
        r.vehicle, r.tower, r.up, r.down, r.vehicle_rss_mib, r.tower_rss_mib, r.vehicle_cpu_pct, r.tower_cpu_pct
    );
    r
}

/// Growth of resident memory after the warm-up, MiB (vehicle, tower).
fn memory_growth(r: &CaseReport) -> (f64, f64) {
    let growth = |v: &[f64]| {
        let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
        match v.get(WARM_UP_S) {
            Some(&base) => v[WARM_UP_S..].iter().fold(0.0f64, |m, &x| m.max(x - base)),
            None => f64::NAN,
        }
    };
    (growth(&r.vehicle_rss_mib), growth(&r.tower_rss_mib))
}

/// The memory bound, as failures.
fn memory_checks(r: &CaseReport) -> Vec<String> {
    let (v, t) = memory_growth(r);
    let mut bad = Vec::new();
    for (who, g) in [("vehicle", v), ("tower", t)] {
        if g.is_nan() || g > MEMORY_GROWTH_BOUND_MIB {
            bad.push(format!(
                "{who} memory grew {g:.1} MiB after the warm-up (bound {MEMORY_GROWTH_BOUND_MIB} MiB)"
            ));
        }
    }
    bad
}

/// Per camera: (name, frames per second over each whole second after the
/// first frame's second, encoder targets in kbit/s).
fn video_seconds(r: &CaseReport) -> Vec<(String, Vec<f64>, Vec<f64>)> {
    r.media["cameras"]
        .as_array()
        .map(|cams| {
            cams.iter()
                .map(|c| {
                    let tl = c["timeline"].as_array().cloned().unwrap_or_default();
                    let first = tl.iter().position(|s| s["frames"].as_u64().unwrap_or(0) > 0);
                    let tl = first.map(|i| tl[i + 1..].to_vec()).unwrap_or_default();
                    (
                        c["name"].as_str().unwrap_or("?").to_owned(),
                        tl.iter().map(|s| f(s, "frames")).collect(),
                        tl.iter().map(|s| f(s, "target_kbps")).collect(),
                    )
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Under a narrow or swinging link the video keeps at least 10 fps on
/// every camera (mean over the case after its first frame, and in at least
/// 90 % of its seconds), with the encoders' bitrate adapted: each camera's
/// target changed during the case, and the sender stayed within what the
/// link carries (at most 1 % of the uplink's packets dropped at the
/// bottleneck queue).
fn video_rate_checks(r: &CaseReport) -> Vec<String> {
    let mut bad = Vec::new();
    let (queued, offered) = (f(&r.up, "lost_queue"), f(&r.up, "offered"));
    // NaN (counters absent) fails too.
    if !(queued.is_finite() && offered.is_finite()) || queued > 0.01 * offered {
        bad.push(format!(
            "{queued} of {offered} uplink packets dropped at the bottleneck queue"
        ));
    }
    let cams = video_seconds(r);
    if cams.len() != 3 {
        bad.push(format!("video from {} of 3 cameras", cams.len()));
    }
    for (name, fps, targets) in &cams {
        if fps.len() < 5 {
            bad.push(format!("{name}: {} seconds of video", fps.len()));
            continue;
        }
        let mean = fps.iter().sum::<f64>() / fps.len() as f64;
        let good = fps.iter().filter(|&&x| x >= 10.0).count() as f64 / fps.len() as f64;
        if mean < 10.0 || good < 0.9 {
            bad.push(format!(
                "{name}: {mean:.1} fps mean, {:.0} % of seconds at 10 fps or more: {fps:?}",
                good * 100.0
            ));
        }
        let (lo, hi) = targets
            .iter()
            .fold((f64::INFINITY, 0.0f64), |(l, h), &t| (l.min(t), h.max(t)));
        if lo >= hi {
            bad.push(format!("{name}: encoder target never changed ({lo} kbit/s)"));
        }
    }
    bad
}

/// Longest freeze of each camera, ms.
fn longest_freezes(r: &CaseReport) -> Vec<(String, f64)> {
    r.media["cameras"]
        .as_array()
        .map(|cams| {
            cams.iter()
                .map(|c| (c["name"].as_str().unwrap_or("?").to_owned(), f(c, "longest_gap_ms")))
                .collect()
        })
        .unwrap_or_default()
}

fn f(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64().unwrap_or(f64::NAN)
}

/// The vehicle's mode changes: (time on its clock, s; from; to).
fn mode_changes(v: &serde_json::Value) -> Vec<(f64, String, String)> {
    v["mode_changes"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|m| {
                    // `12.34s Remote -> SafeStop (reason)`
                    let (t, rest) = m.as_str()?.split_once("s ")?;
                    let (from, rest) = rest.split_once(" -> ")?;
                    let to = rest.split_whitespace().next()?;
                    Some((t.parse().ok()?, from.to_owned(), to.to_owned()))
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The mode at `t_s`: where the last change at or before it went, if any.
fn mode_at(changes: &[(f64, String, String)], t_s: f64) -> Option<&str> {
    changes
        .iter()
        .take_while(|(t, _, _)| *t <= t_s)
        .last()
        .map(|(_, _, to)| to.as_str())
}

/// Control came back after each outage: `CONTROL_BACK_S` after every outage
/// window of the link the vehicle was in Remote again (short outages: it
/// never left, or left and came back), and every SafeStop was followed by
/// Remote. Outages ending too close to the tower's release are not judged.
fn control_back_checks(r: &CaseReport) -> Vec<String> {
    let changes = mode_changes(&r.vehicle);
    let release = r.duration_s - RELEASE_BEFORE_END_S;
    let mut bad = Vec::new();
    if r.vehicle["mode_changes"].as_array().map_or(0, |a| a.len()) != changes.len() {
        bad.push(format!("unparsed mode changes: {}", r.vehicle["mode_changes"]));
    }
    for [start, end] in &r.outages_s {
        let t = end + CONTROL_BACK_S;
        if t >= release {
            continue;
        }
        let mode = mode_at(&changes, t);
        if mode != Some("Remote") {
            bad.push(format!(
                "outage {start:.1}–{end:.1} s: in {mode:?}, not Remote, {CONTROL_BACK_S} s after it ended: {changes:?}"
            ));
        }
    }
    for s in safe_stops(&r.vehicle) {
        let t0 = f(&s, "safe_stop_t_s");
        let back = changes.iter().any(|(t, _, to)| *t > t0 && to == "Remote");
        if t0 < release - CONTROL_BACK_S && !back {
            bad.push(format!("control never came back after the SafeStop {s}"));
        }
    }
    bad
}

/// The vehicle's SafeStops, less one caused by the tower leaving as the case
/// ends (in its last 0.3 s).
fn safe_stops(v: &serde_json::Value) -> Vec<serde_json::Value> {
    let end = f(v, "duration_s");
    v["safe_stops"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|s| f(s, "safe_stop_t_s") < end - 0.3)
        .cloned()
        .collect()
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn five_g_good_drives_without_safe_stop() {
    let r = case("5g-good", 15.0, &format!("g{}", std::process::id() % 10000));
    let v = &r.vehicle;
    let applied = v["commands_applied"].as_u64().unwrap();
    let sent = r.tower["commands_sent"].as_u64().unwrap();
    assert!(applied > 400, "{applied} commands applied");
    // Nothing stale, duplicated or out of order was applied: the vehicle
    // refuses those, so every applied command was fresh and in sequence, and
    // everything sent is applied, refused with a reason, or lost on the link.
    let rejected: u64 = v["commands_rejected"]
        .as_object()
        .unwrap()
        .values()
        .map(|x| x.as_u64().unwrap())
        .sum();
    assert!(
        applied + rejected <= sent,
        "applied {applied} + rejected {rejected} > sent {sent}"
    );
    assert!(safe_stops(v).is_empty(), "SafeStop during 5g-good: {v}");
    // The target is one-way p99 ≤ delay + jitter bound (3σ) + 5 ms
    // = 18 ms; the suite allows `LATENCY_ALLOWANCE_MS` above it for the
    // host, and the figure against the target goes to BENCHMARKS.md.
    let (p50, p99) = (f(v, "command_latency_p50_ms"), f(v, "command_latency_p99_ms"));
    assert!(
        (9.0..=18.0).contains(&p50),
        "p50 {p50} ms: the link's 10 ms, little more"
    );
    let target = r.command_latency_target_ms;
    assert!(
        p99 <= target + LATENCY_ALLOWANCE_MS,
        "p99 {p99} ms against the target {target} + {LATENCY_ALLOWANCE_MS} ms"
    );
    // Control rides Zenoh's UDP link, bulk its TCP link, video its own UDP
    // flows: counted per packet by the emulator. Every applied command
    // crossed as its own datagram (express), so the UDP link carried at least
    // as many packets down as were applied.
    let (down_udp, down_tcp) = (f(&r.down, "zenoh_udp"), f(&r.down, "zenoh_tcp"));
    assert!(
        down_udp >= applied as f64,
        "{down_udp} Zenoh UDP packets down for {applied} commands applied: {}",
        r.down
    );
    assert!(
        down_tcp > 0.0 && f(&r.up, "zenoh_tcp") > 0.0,
        "no reliable traffic on TCP: {} {}",
        r.up,
        r.down
    );
    assert!(
        f(&r.up, "other_udp") > 10.0 * f(&r.up, "zenoh_tcp"),
        "video is the bulk of the uplink: {}",
        r.up
    );
    let bad = memory_checks(&r);
    assert!(bad.is_empty(), "{bad:?}");
}

#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn outages_end_in_safe_stop_and_control_resumes() {
    let r = case("outage", 30.0, &format!("u{}", std::process::id() % 10000));
    let v = &r.vehicle;
    let stops = safe_stops(v);
    // Two outages (2 s and 10 s), both longer than the 500 ms deadman.
    let deadman: Vec<&serde_json::Value> = stops.iter().filter(|s| s["reason"] == "deadman").collect();
    assert_eq!(deadman.len(), 2, "{stops:?}");
    for s in &deadman {
        // The deadman counts from the last applied command's send time.
        let gap = f(s, "safe_stop_t_s") - f(s, "last_command_sent_t_s");
        assert!(
            (0.5..=0.6).contains(&gap),
            "SafeStop {gap:.3} s after the last command: {s}"
        );
        assert!(f(s, "standstill_t_s") > 0.0, "never stood still: {s}");
    }
    // Control resumes within 2 s of the link's return (outage length after
    // the last command that arrived).
    let changes: Vec<(f64, String)> = v["mode_changes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| {
            let s = m.as_str().unwrap();
            (s.split('s').next().unwrap().parse().unwrap(), s.to_owned())
        })
        .collect();
    for (s, outage_s) in deadman.iter().zip([2.0, 10.0]) {
        let back = f(s, "last_command_t_s") + outage_s;
        let resumed = changes
            .iter()
            .find(|(t, c)| *t > f(s, "safe_stop_t_s") && c.contains("-> Remote"))
            .map(|(t, _)| *t);
        let resumed = resumed.unwrap_or_else(|| panic!("no Remote after {s}: {changes:?}"));
        assert!(
            resumed - back <= 2.0,
            "control back {:.2} s after the link",
            resumed - back
        );
    }
    assert!(f(&r.up, "lost_outage") > 0.0);
    assert_eq!(r.outages_s, vec![[5.0, 7.0], [15.0, 25.0]]);
    let bad = control_back_checks(&r);
    assert!(bad.is_empty(), "{bad:?}");
    // Video is back within 3 s of the link: the longest freeze of each
    // camera is the 10 s outage plus its resumption (one frame interval of
    // slack at 30 fps).
    let freezes = longest_freezes(&r);
    assert_eq!(freezes.len(), 3, "video from every camera: {}", r.media);
    for (name, gap_ms) in &freezes {
        assert!(
            *gap_ms <= 10_000.0 + 3_000.0 + 34.0,
            "{name}: video back {:.2} s after the 10 s outage ended",
            gap_ms / 1e3 - 10.0
        );
    }
    let bad = memory_checks(&r);
    assert!(bad.is_empty(), "{bad:?}");
}

/// One direction dead, 2 s and then 10 s: the same invariants and the return
/// of control as under `outage`. Uplink (vehicle → tower) dead: the tower
/// sees its state go stale, stops sending, and the vehicle's deadman stops
/// it. Downlink (tower → vehicle) dead: the deadman stops it while the tower
/// still watches, and the tower sees it lost control.
#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn one_direction_outages_keep_the_invariants_and_control_resumes() {
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for (k, name) in ["uplink-outage", "downlink-outage"].into_iter().enumerate() {
        let r = case(name, 30.0, &format!("o{k}{}", std::process::id() % 1000));
        let mut bad: Vec<String> = invariants(&r).into_iter().chain(memory_checks(&r)).collect();
        let deadman = safe_stops(&r.vehicle)
            .iter()
            .filter(|s| s["reason"] == "deadman")
            .count();
        if deadman != 2 {
            bad.push(format!("{deadman} deadman SafeStops, not one per outage"));
        }
        let t = &r.tower;
        match name {
            "uplink-outage" => {
                if t["paused_stale_state"].as_u64().unwrap_or(0) < 2 {
                    bad.push(format!("the tower did not stop sending on stale state: {t}"));
                }
            }
            _ => {
                let lost = t["losses"]["vehicle left remote mode"].as_u64().unwrap_or(0);
                if lost < 2 {
                    bad.push(format!("the tower did not see it lost control: {t}"));
                }
            }
        }
        rows.push(matrix_row(&r));
        failures.extend(bad.into_iter().map(|b| format!("{name}: {b}")));
    }
    let table = matrix_table(&rows);
    eprintln!("{table}");
    assert!(failures.is_empty(), "{failures:#?}\n{table}");
}

/// What every case must show, whatever the profile: the command latency
/// p99 within the target plus `LATENCY_ALLOWANCE_MS`, the vehicle applied
/// commands only in order (no link here reorders, so none is refused as
/// stale), every deadman SafeStop came within deadman + 100 ms of the last
/// command that arrived and ended in standstill (unless the case ended
/// first), and control came back after each SafeStop and each outage of the
/// link ([`control_back_checks`]).
fn invariants(r: &CaseReport) -> Vec<String> {
    let v = &r.vehicle;
    let mut bad = Vec::new();
    let rejected = |k: &str| v["commands_rejected"][k].as_u64().unwrap_or(0);
    for k in [
        "stale_sequence",
        "bad_token",
        "not_grant_holder",
        "out_of_range",
        "non_finite",
    ] {
        if rejected(k) > 0 {
            bad.push(format!("{} commands rejected as {k}", rejected(k)));
        }
    }
    let applied = v["commands_applied"].as_u64().unwrap_or(0);
    let sent = r.tower["commands_sent"].as_u64().unwrap_or(0);
    if applied == 0 || applied > sent {
        bad.push(format!("applied {applied} of {sent} sent"));
    }
    let (p99, target) = (f(v, "command_latency_p99_ms"), r.command_latency_target_ms);
    if !(p99.is_finite() && target.is_finite()) || p99 > target + LATENCY_ALLOWANCE_MS {
        bad.push(format!(
            "command latency p99 {p99} ms against the target {target} + {LATENCY_ALLOWANCE_MS} ms"
        ));
    }
    let end = f(v, "duration_s");
    for s in safe_stops(v) {
        // From what the deadman counted from: the freshest applied command's
        // send time, or the grant when no command made it in time.
        let gap = f(&s, "safe_stop_t_s") - f(&s, "deadman_from_t_s");
        if s["reason"] == "deadman" && !(0.5..=0.6).contains(&gap) {
            bad.push(format!("SafeStop {gap:.3} s after what the deadman counted from: {s}"));
        }
        if f(&s, "standstill_t_s") == 0.0 && f(&s, "safe_stop_t_s") < end - 3.0 {
            bad.push(format!("no standstill after {s}"));
        }
    }
    bad.extend(control_back_checks(r));
    bad
}

fn matrix_row(r: &CaseReport) -> String {
    let v = &r.vehicle;
    let deadman = safe_stops(v).iter().filter(|s| s["reason"] == "deadman").count();
    let cams = video_seconds(r);
    let all_fps: Vec<f64> = cams.iter().flat_map(|c| c.1.iter().copied()).collect();
    let mean_fps = all_fps.iter().sum::<f64>() / all_fps.len().max(1) as f64;
    let min_fps = all_fps.iter().copied().fold(f64::INFINITY, f64::min);
    let targets: Vec<f64> = cams.iter().flat_map(|c| c.2.iter().copied()).collect();
    let (tlo, thi) = targets
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(l, h), &t| (l.min(t), h.max(t)));
    let freeze = longest_freezes(r).iter().map(|c| c.1).fold(0.0, f64::max);
    let (mv, mt) = memory_growth(r);
    let (p99, target) = (f(v, "command_latency_p99_ms"), r.command_latency_target_ms);
    let met = if p99 <= target { "met" } else { "missed" };
    format!(
        "| {} | {} / {} | {:.2} | {p99:.2} | {target:.0} ({met}) | {:.1} | {} | {} / {} / {} | {mean_fps:.1} / {min_fps:.0} | {tlo:.0}–{thi:.0} | {freeze:.0} | {mv:.1} / {mt:.1} |",
        r.profile,
        v["commands_applied"],
        r.tower["commands_sent"],
        f(v, "command_latency_p50_ms"),
        f(v, "command_latency_max_ms"),
        deadman,
        r.up["lost_outage"],
        r.up["lost_random"],
        r.up["lost_queue"],
    )
}

/// One degraded profile's 20 s case: its matrix row and its failures (the
/// safety invariants and the memory bound on all, no SafeStop under
/// handover, and the video rate under 5g-edge and lte-driving).
fn degraded_case(name: &str, tag: &str) -> (String, Vec<String>) {
    let r = case(name, 20.0, &format!("{tag}{}", std::process::id() % 1000));
    let mut failures: Vec<String> = invariants(&r)
        .into_iter()
        .chain(memory_checks(&r))
        .map(|b| format!("{name}: {b}"))
        .collect();
    // The video-rate requirement: 5g-edge (2 % loss, 15 ms jitter,
    // 5 Mbit/s) and lte-driving (the trace's first 20 s: 1.0–1.2 Mbit/s
    // up for three cameras, so the ladder halves the frame rate).
    if matches!(name, "5g-edge" | "lte-driving") {
        failures.extend(video_rate_checks(&r).into_iter().map(|b| format!("{name}: video: {b}")));
    }
    // Short outages (handover) stay under the deadman: no SafeStop.
    if name == "handover" && !safe_stops(&r.vehicle).is_empty() {
        failures.push(format!("handover: SafeStop {:?}", safe_stops(&r.vehicle)));
    }
    (matrix_row(&r), failures)
}

/// The degraded profiles on synthetic links, 20 s each ([`degraded_case`]).
#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn degraded_profiles_keep_the_safety_invariants() {
    let mut rows = Vec::new();
    let mut failures = Vec::new();
    for (k, name) in ["5g-edge", "handover", "congested"].into_iter().enumerate() {
        let (row, bad) = degraded_case(name, &format!("m{k}"));
        rows.push(row);
        failures.extend(bad);
    }
    let table = matrix_table(&rows);
    eprintln!("{table}");
    assert!(failures.is_empty(), "{failures:#?}\n{table}");
}

/// The recorded LTE drive ([`degraded_case`]); its mahimahi trace is in the
/// shared reference data, and without it nextest lists the case as skipped.
#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
#[cfg_attr(
    all(netem, not(shared_traces)),
    ignore = "needs the shared mahimahi trace ATT-LTE-driving ($TANDEM_SHARED_DATA/traces) at build time"
)]
fn lte_driving_keeps_the_safety_invariants() {
    let p = LinkProfile::load(&repo_root(), "lte-driving").unwrap();
    // build.rs saw the trace; it must still be there.
    assert!(p.missing_traces().is_empty(), "traces absent: {:?}", p.missing_traces());
    let (row, failures) = degraded_case("lte-driving", "m3");
    let table = matrix_table(&[row]);
    eprintln!("{table}");
    assert!(failures.is_empty(), "{failures:#?}\n{table}");
}

/// Rewrites `reports/netem/matrix.md` from every case's row so far (each
/// test is its own process; the last one to finish leaves the full matrix).
fn write_matrix() {
    let dir = repo_root().join("reports/netem");
    // Every shipped profile but the reference `lan`, in the matrix's order.
    let rows: Vec<String> = SHIPPED[1..]
        .iter()
        .filter_map(|p| std::fs::read_to_string(dir.join("rows").join(format!("{p}.md"))).ok())
        .collect();
    std::fs::write(dir.join("matrix.md"), matrix_table(&rows)).unwrap();
}

fn matrix_table(rows: &[String]) -> String {
    format!(
        "| profile | applied / sent | p50 ms | p99 ms | p99 target ms | max ms | deadman SafeStops | up lost outage / random / queue | video fps mean / min per camera-second | encoder target kbit/s | longest freeze ms | RSS growth MiB vehicle / tower |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n{}\n",
        rows.join("\n")
    )
}

/// The assistance story over `5g-edge` (commands and state only; the
/// objects are the simulator's, as in every case of this suite): the
/// vehicle on `blocked-lane` asks for help, the virtual operator in the
/// other namespace answers, passes the zone and hands back, and the
/// vehicle reaches its goal without contact or SafeStop.
#[test]
#[cfg_attr(not(netem), ignore = "needs root, /dev/net/tun and ip netns at build time")]
fn assistance_over_5g_edge_is_answered_passed_and_handed_back() {
    let p = LinkProfile::load(&repo_root(), "5g-edge").unwrap();
    let logs = log_dir("netem-assist-5g-edge");
    let tag = format!("a{}", std::process::id() % 10000);
    let r = run_story(&p, 120.0, &tag, Streams::Control, &[], &logs, Story::Assist, |_| {}).unwrap();
    let v = &r.vehicle;
    eprintln!("assistance over 5g-edge: {}\ntower {}", v, r.tower);
    let rec = &v["assistance"][0];
    assert_eq!(rec["accepted_by"], "rct-n", "{v}");
    assert_eq!(rec["closing"], "handed_back", "{v}");
    assert_eq!(v["goal_reached"], true, "{v}");
    assert_eq!(v["collisions"].as_array().map(|c| c.len()), Some(0), "{v}");
    assert!(safe_stops(v).is_empty(), "{v}");
    let shown = r.tower["assistance"][0]["shown_after_ms"]
        .as_f64()
        .unwrap_or_else(|| panic!("the tower's summary names the request: {}", r.tower));
    eprintln!(
        "request → tower {shown:.1} ms; → first remote command {:.2} s; hand-back → moving {:.2} s",
        f(rec, "first_command_t_s") - f(rec, "raised_t_s"),
        f(rec, "moving_again_t_s") - f(rec, "closed_t_s")
    );
}
