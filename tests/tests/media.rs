//! End-to-end media: the real `vehicle` and `tower` binaries, real WebRTC
//! (webrtc-rs) between them, real GStreamer encoders and decoders, the
//! pixel-coded capture time read back at the tower.
use serde_json::Value;
use std::path::Path;
use std::time::{Duration, Instant};
use tandem_common::codec::{self, header};
use tandem_common::msg::{media_signal::Body, MediaSignal};
use tandem_common::{keys, session};
use tandem_tests::*;

/// Tower arguments that turn media on, bound to `addr`, headless unless `window`.
fn media_args(addr: &str, report: &Path, duration_s: f64, window: bool) -> Vec<String> {
    let mut a = vec![
        "--set".to_string(),
        "media.enabled=true".into(),
        "--set".into(),
        format!("media.bind_addrs=[\"{addr}:0\"]"),
        "--set".into(),
        "media.audio_output=\"none\"".into(),
        "--media-report".into(),
        report.display().to_string(),
        "--duration-s".into(),
        duration_s.to_string(),
    ];
    if !window {
        a.push("--headless".into());
    }
    a
}

fn vehicle_media_args(addr: &str) -> Vec<String> {
    vec!["--set".into(), format!("media.bind_addrs=[\"{addr}:0\"]")]
}

/// Waits (up to 20 s) until `tower` has decoded a picture of every camera.
fn wait_for_video(tower: &Proc) {
    assert!(
        tower
            .wait_for_log("video from every camera", Duration::from_secs(20))
            .is_some(),
        "no video from every camera: {}",
        tower.stderr()
    );
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

fn report(dir: &Path) -> Value {
    let text = std::fs::read_to_string(dir.join("media-report.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("media-report.json").display()));
    serde_json::from_str(&text).unwrap()
}

fn cameras(r: &Value) -> Vec<Value> {
    r["cameras"].as_array().cloned().unwrap_or_default()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_camera_reaches_the_tower_with_its_latency_measured() {
    let (ep, logs, mut veh, client) =
        vehicle_with_client_args("media-loopback", "veh-m", &vehicle_media_args("127.0.0.1"))
            .await
            .unwrap();
    // The offer carries the session id the keyframe requests below need,
    // and each synthetic camera's calibration.
    let offered = std::sync::Arc::new(std::sync::Mutex::new(None::<u64>));
    let calibrations = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let _offers = {
        let (offered, calibrations) = (offered.clone(), calibrations.clone());
        client
            .session
            .declare_subscriber(keys::media_to_tower("veh-m", "rct-m").key)
            .callback(move |s| {
                if let Ok(m) = codec::decode::<MediaSignal>(&s.payload().to_bytes(), None) {
                    if matches!(m.body, Some(Body::OfferSdp(_))) {
                        *offered.lock().unwrap() = Some(m.session_id);
                        *calibrations.lock().unwrap() = m.cameras;
                    }
                }
            })
            .await
            .unwrap()
    };
    let report_dir = logs.join("report");
    // 10 s of video after set-up (set-up takes well under 2 s).
    let mut tower = spawn_tower(
        &ep,
        "rct-m",
        &refs(&media_args("127.0.0.1", &report_dir, 12.0, false)),
        &logs,
    )
    .unwrap();
    // Keyframe requests as the tower's decoder sends them after a loss NACK
    // did not repair: two at once for one camera (the second falls within
    // keyframe_request_min_interval_ms), one for a camera that does not
    // exist and one of another session.
    wait_for_video(&tower);
    let sid = offered.lock().unwrap().expect("the vehicle's offer was seen");
    // config/vehicle.toml's three synthetic cameras, as configured.
    let cal = calibrations.lock().unwrap().clone();
    let names: Vec<&str> = cal.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["front", "front-left", "front-right"], "{cal:?}");
    assert!(
        cal.iter()
            .all(|c| c.hfov_deg == 75.0 && c.width_px == 640 && c.height_px == 360 && c.z_m == 1.45),
        "{cal:?}"
    );
    assert_eq!(cal[1].yaw_deg, 55.0, "{cal:?}");
    let key = keys::media_to_vehicle("veh-m", "rct-m").key;
    for (session_id, camera) in [(sid, "front"), (sid, "front"), (sid, "rear-nope"), (sid ^ 1, "front")] {
        let m = MediaSignal {
            header: Some(header("rct-m", tandem_common::time::wall_ns())),
            session_id,
            body: Some(Body::KeyframeCamera(camera.into())),
            cameras: Vec::new(),
        };
        client
            .session
            .put(&key, codec::encode(&m))
            .encoding(session::encoding::<MediaSignal>())
            .await
            .unwrap();
    }
    assert!(
        tower.wait_exit(Duration::from_secs(40)).is_some_and(|s| s.success()),
        "tower: {}\nvehicle: {}",
        tower.stderr(),
        veh.stderr()
    );
    let r = report(&report_dir);
    let cams = cameras(&r);
    assert_eq!(cams.len(), 3, "three cameras: {r}");
    for c in &cams {
        let name = c["name"].as_str().unwrap();
        let decoded = c["frames_decoded"].as_u64().unwrap();
        let expected = c["frames_expected"].as_u64().unwrap();
        let sent = c["frames_sent_by_vehicle"].as_u64().unwrap();
        let decoded_then = c["frames_decoded_at_vehicle_stats"].as_u64().unwrap();
        // Ten seconds at 30 fps, with generous room for a loaded machine.
        assert!(decoded >= 100, "{name}: only {decoded} frames decoded: {c}");
        assert!(
            decoded as f64 >= 0.95 * expected as f64,
            "{name}: decoded {decoded} of {expected} encoded: {c}"
        );
        // Against the vehicle's own count (a few frames may be in flight).
        assert!(sent >= 100, "{name}: vehicle reported {sent} sent: {c}");
        assert!(
            (decoded_then + 3) as f64 >= 0.95 * sent as f64,
            "{name}: decoded {decoded_then} of {sent} sent: {c}"
        );
        let p50 = c["latency_p50_ms"].as_f64().unwrap();
        let p95 = c["latency_p95_ms"].as_f64().unwrap();
        assert!(
            p50 > 0.0 && p50 <= p95 && p95 < 2000.0,
            "{name}: latency {p50}/{p95} ms: {c}"
        );
        assert!(c["timeline"].as_array().unwrap().len() >= 8, "{name}: timeline: {c}");
    }
    assert!(
        r["audio"]["packets"].as_u64().unwrap() > 100,
        "cabin audio: {}",
        r["audio"]
    );
    assert!(report_dir.join("media-report.md").exists());
    assert!(std::fs::metadata(report_dir.join("media-latency.png")).unwrap().len() > 1000);
    let summary = tower.summary().expect("tower summary");
    assert!(
        summary["media"]["cameras"].as_array().is_some_and(|c| c.len() == 3),
        "{summary}"
    );
    veh.terminate();
    let vs = veh.wait_exit(Duration::from_secs(10));
    assert!(vs.is_some(), "vehicle did not stop");
    let vsum = veh.summary().expect("vehicle summary");
    assert!(vsum["media_sessions"].as_u64().unwrap() >= 1, "{vsum}");
    // Ours, plus any the tower's decoders sent (loopback rarely loses one).
    let (asked, forced) = (
        vsum["media_keyframe_requests"].as_u64().unwrap(),
        vsum["media_keyframes_forced"].as_u64().unwrap(),
    );
    assert!(asked >= 2 && forced >= 1 && forced < asked, "{vsum}");
    assert!(vsum["media_rejected"]["unknown_camera"].as_u64() >= Some(1), "{vsum}");
    assert!(vsum["media_rejected"]["stale_session"].as_u64() >= Some(1), "{vsum}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn video_resumes_within_3_s_after_the_tower_is_killed_and_restarted() {
    let (ep, logs, _veh, _client) =
        vehicle_with_client_args("media-restart", "veh-r", &vehicle_media_args("127.0.0.1"))
            .await
            .unwrap();
    let first_dir = logs.join("first");
    let mut first = spawn_tower(
        &ep,
        "rct-r",
        &refs(&media_args("127.0.0.1", &first_dir, 60.0, false)),
        &logs,
    )
    .unwrap();
    wait_for_video(&first);
    std::thread::sleep(Duration::from_secs(2));
    first.kill9();
    first.wait_exit(Duration::from_secs(5));
    let second_dir = logs.join("second");
    let started = Instant::now();
    let mut second = spawn_tower(
        &ep,
        "rct-r",
        &refs(&media_args("127.0.0.1", &second_dir, 8.0, false)),
        &logs,
    )
    .unwrap();
    let seen = second.wait_for_log("video from every camera", Duration::from_secs(15));
    let after = started.elapsed();
    assert!(seen.is_some(), "video never resumed: {}", second.stderr());
    assert!(
        after < Duration::from_secs(3),
        "video resumed {after:?} after the tower restarted (process start included)"
    );
    assert!(second.wait_exit(Duration::from_secs(30)).is_some());
    let r = report(&second_dir);
    for c in cameras(&r) {
        assert!(c["frames_decoded"].as_u64().unwrap() > 60, "{c}");
    }
}

/// Vehicle and tower in two network namespaces joined by a veth pair whose
/// vehicle → tower direction is capped by a `tbf` qdisc.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn under_a_bandwidth_cap_the_bitrate_settles_below_it_without_freezing() {
    let cap_kbps = 1200u64;
    let tag = std::process::id() % 10_000;
    let veh_ns = netem::netns::Netns::create(&format!("tdm-mv{tag}")).unwrap();
    let twr_ns = netem::netns::Netns::create(&format!("tdm-mt{tag}")).unwrap();
    let (va, vb) = (format!("tmv{tag}"), format!("tmt{tag}"));
    veh_ns
        .ip(&["link", "add", &va, "type", "veth", "peer", "name", &vb])
        .unwrap();
    veh_ns.ip(&["link", "set", &vb, "netns", twr_ns.name()]).unwrap();
    veh_ns.ip(&["addr", "add", "10.77.0.1/24", "dev", &va]).unwrap();
    twr_ns.ip(&["addr", "add", "10.77.0.2/24", "dev", &vb]).unwrap();
    veh_ns.ip(&["link", "set", &va, "up"]).unwrap();
    twr_ns.ip(&["link", "set", &vb, "up"]).unwrap();
    // The cap: 1.2 Mbit/s, a 200 ms queue, then drops (a weak cellular uplink).
    let tc = std::process::Command::new("ip")
        .args([
            "netns",
            "exec",
            veh_ns.name(),
            "tc",
            "qdisc",
            "add",
            "dev",
            &va,
            "root",
            "tbf",
        ])
        .args(["rate", &format!("{cap_kbps}kbit"), "burst", "15kb", "latency", "200ms"])
        .output()
        .unwrap();
    assert!(tc.status.success(), "tc: {}", String::from_utf8_lossy(&tc.stderr));
    let logs = log_dir("media-cap");
    let ep = Endpoints::on("10.77.0.1", free_port());
    let _veh = spawn_vehicle_in(&veh_ns, &ep, "veh-c", &refs(&vehicle_media_args("10.77.0.1")), &logs).unwrap();
    let report_dir = logs.join("report");
    let mut tower = spawn_tower_in(
        &twr_ns,
        &ep,
        "rct-c",
        &refs(&media_args("10.77.0.2", &report_dir, 30.0, false)),
        &logs,
    )
    .unwrap();
    assert!(
        tower.wait_exit(Duration::from_secs(60)).is_some_and(|s| s.success()),
        "tower: {}",
        tower.stderr()
    );
    let r = report(&report_dir);
    let cams = cameras(&r);
    assert_eq!(cams.len(), 3, "{r}");
    // Settled: the last 8 s of the run, all cameras together. What the
    // sender puts on the link is what its encoders aim at: their targets
    // must sit below the cap, with no standing queue behind them, and the
    // link must stay in use (the old failure collapsed to the 150 kbit/s
    // floor after the tbf queue overflowed).
    let tail_mean = |c: &Value, k: &str| {
        let t = c["timeline"].as_array().unwrap();
        let tail = &t[t.len().saturating_sub(8)..];
        tail.iter().map(|s| s[k].as_f64().unwrap()).sum::<f64>() / tail.len().max(1) as f64
    };
    let received_kbps: f64 = cams.iter().map(|c| tail_mean(c, "kbps")).sum();
    let targets_kbps: f64 = cams.iter().map(|c| tail_mean(c, "target_kbps")).sum();
    let estimate_kbps = tail_mean(&cams[0], "estimate_kbps");
    let queue_ms = tail_mean(&cams[0], "queue_delay_ms");
    let summary = format!(
        "received {received_kbps:.0} kbit/s, encoder targets {targets_kbps:.0} kbit/s, \
         estimate {estimate_kbps:.0} kbit/s, standing queue {queue_ms:.0} ms, cap {cap_kbps} kbit/s"
    );
    eprintln!("{summary}");
    let cap = cap_kbps as f64;
    assert!(targets_kbps > 0.0 && targets_kbps < cap, "{summary}");
    assert!(received_kbps > 0.4 * cap, "the link is left idle: {summary}");
    assert!(queue_ms < 100.0, "a standing queue: {summary}");
    for c in &cams {
        let gap = c["longest_gap_ms"].as_f64().unwrap();
        assert!(c["frames_decoded"].as_u64().unwrap() > 100, "{c}");
        assert!(gap <= 1000.0, "{}: froze for {gap:.0} ms", c["name"]);
    }
}

/// A screenshot of the tower's video window under Xvfb shows the camera
/// picture with its status overlay and the vehicle's tracked walkers drawn
/// as boxes (the vehicle sends the camera's calibration with its offer).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tower_window_shows_the_camera_image_with_its_overlay_and_the_tracked_walkers() {
    let xvfb = tandem_tests::x11::Xvfb::start(0).unwrap();
    std::env::set_var("DISPLAY", &xvfb.display);
    // Walkers ahead of the car from the start, tracked from its LiDAR.
    let mut vargs = vehicle_media_args("127.0.0.1");
    vargs.extend(["--scenario", "crossing", "--pedestrians", "4"].map(String::from));
    let (ep, logs, _veh, _client) = vehicle_with_client_args("media-window", "veh-w", &vargs).await.unwrap();
    let report_dir = logs.join("report");
    // One camera, so one window at a known place (the root window's origin);
    // no bird's-eye view window over it.
    let mut args = media_args("127.0.0.1", &report_dir, 12.0, true);
    args.extend(["--set".into(), "media.cameras=[\"front\"]".into()]);
    args.extend(["--set".into(), "bev.window=\"none\"".into()]);
    let mut tower = spawn_tower(&ep, "rct-w", &refs(&args), &logs).unwrap();
    wait_for_video(&tower);
    // Let the overlay get its first status line (1 Hz).
    std::thread::sleep(Duration::from_secs(3));
    let shot_path = logs.join("tower-window.png");
    let shot = tandem_tests::x11::screenshot(&xvfb.display, &shot_path).expect("screenshot");
    tower.kill9();
    drop(xvfb);
    let (w, h) = (shot.width, shot.height);
    // The camera picture: many distinct colours, not a uniform window.
    let mut colours = std::collections::HashSet::new();
    let mut yellow = 0usize;
    for px in shot.rgb.chunks_exact(3) {
        colours.insert((px[0] / 16, px[1] / 16, px[2] / 16));
        if px[0] > 200 && px[1] > 200 && px[2] < 60 {
            yellow += 1;
        }
    }
    assert!(
        colours.len() > 20,
        "screenshot {w}x{h} has only {} colours ({})",
        colours.len(),
        shot_path.display()
    );
    // The overlay text is drawn in yellow, a colour the synthetic scene never uses.
    assert!(yellow > 200, "only {yellow} overlay pixels in {}", shot_path.display());
    // And it is the vehicle's picture: the window (at the root's origin on a
    // bare X server) carries the front camera's pixel code.
    let (cw, ch) = (640usize, 360usize);
    assert!(w >= cw && h >= ch, "screen {w}x{h}");
    let mut window = Vec::with_capacity(cw * ch * 3);
    for y in 0..ch {
        window.extend_from_slice(&shot.rgb[y * w * 3..y * w * 3 + cw * 3]);
    }
    let stamp = tandem_common::media::pixel_code::read_rgb(&window, cw, ch, cw * 3)
        .unwrap_or_else(|e| panic!("no pixel code in the window ({e}): {}", shot_path.display()));
    assert_eq!(stamp.camera, 0, "front camera");
    // The walkers' boxes, in the pedestrian green of tandem_tower::bev (lines
    // drawn without anti-aliasing, so exactly that colour).
    let boxes = shot.count_in(cw, ch, [44, 160, 44]);
    assert!(boxes > 40, "{boxes} box pixels in {}", shot_path.display());
}
