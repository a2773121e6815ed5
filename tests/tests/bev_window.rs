//! The tower's live bird's-eye view window: with a display (Xvfb) and not
//! headless, `tower run` opens it and draws the vehicle's LiDAR tracks (boxes
//! in their class colour) and obstacle returns on a white map view; with
//! `bev.window = "none"` it does not open.
use std::time::Duration;
use tandem_tests::x11::{screenshot, Xvfb};
use tandem_tests::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tower_shows_the_live_birds_eye_view_with_the_tracked_walkers() {
    let xvfb = Xvfb::start(7).unwrap();
    std::env::set_var("DISPLAY", &xvfb.display);
    let ep = Endpoints::new();
    let logs = log_dir("bev-window");
    let veh = spawn_vehicle(&ep, "veh-b", &["--scenario", "crossing", "--pedestrians", "2"], &logs).unwrap();
    let client = Client::connect(&ep).await.unwrap();
    client
        .wait_status("veh-b", Duration::from_secs(20), |_| true)
        .await
        .unwrap();
    let mut tower = spawn_tower(&ep, "rct-b", &["--duration-s", "30"], &logs).unwrap();
    assert!(
        tower
            .wait_for_log("bird's-eye view window open", Duration::from_secs(20))
            .is_some(),
        "{}",
        tower.stderr()
    );
    // Tracks are born within a second; the window redraws at 5 Hz.
    std::thread::sleep(Duration::from_secs(4));
    let png = logs.join("bev-window.png");
    let shot = screenshot(&xvfb.display, &png).expect("screenshot");
    tower.kill9();
    drop(veh);
    drop(xvfb);
    // The 900 × 900 view at the root window's origin (a bare X server).
    let (w, h) = (900, 900);
    assert!(
        shot.width >= w && shot.height >= h,
        "screen {}x{}",
        shot.width,
        shot.height
    );
    let white = shot.count_in(w, h, [255, 255, 255]);
    assert!(
        white > w * h / 2,
        "{white} white pixels: not the view ({})",
        png.display()
    );
    let walkers = shot.count_in(w, h, [44, 160, 44]);
    assert!(walkers > 20, "{walkers} walker pixels in {}", png.display());
    let dots = shot.count_in(w, h, [20, 20, 120]);
    assert!(dots > 10, "{dots} point pixels in {}", png.display());
    // The ego in its dark grey.
    let ego = shot.count_in(w, h, [60, 60, 60]);
    assert!(ego > 50, "{ego} ego pixels in {}", png.display());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_window_stays_closed_when_configured_off_or_headless() {
    let xvfb = Xvfb::start(11).unwrap();
    std::env::set_var("DISPLAY", &xvfb.display);
    let ep = Endpoints::new();
    let logs = log_dir("bev-window-off");
    let _veh = spawn_vehicle(&ep, "veh-n", &["--scenario", "crossing", "--pedestrians", "2"], &logs).unwrap();
    for (tid, args) in [
        ("rct-n1", vec!["--duration-s", "3", "--set", "bev.window=\"none\""]),
        ("rct-n2", vec!["--duration-s", "3", "--headless"]),
    ] {
        let mut tower = spawn_tower(&ep, tid, &args, &logs).unwrap();
        assert!(tower.wait_exit(Duration::from_secs(40)).is_some(), "{}", tower.stderr());
        let summary = tower.summary().expect("tower summary");
        assert!(summary["objects_received"].as_u64().unwrap() > 0, "{args:?}: {summary}");
        assert!(
            !tower.stderr().contains("bird's-eye view window open"),
            "{args:?}: the window opened"
        );
    }
}
