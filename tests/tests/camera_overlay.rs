//! The tower draws an object's box where the vehicle's camera shows it: the
//! simulated front camera (`tandem-sim`'s renderer) pictures a walker, and
//! the tower's projection (`tandem_tower::media::camera_overlay`) of the same
//! walker, from the calibration the vehicle sends
//! (`tandem_vehicle_media::video_feed::calibration`), encloses every pixel of
//! it and is not much larger.
use std::path::Path;
use tandem_common::geometry::{Pose2, Vec2};
use tandem_common::lanelet2::LaneletMap;
use tandem_common::msg::{ObjectClass, Pose2D, TrackedObject, TrackedObjects, VehicleState};
use tandem_sim::sensors::camera::{CameraParams, CameraRenderer, GroundRaster, GroundRasterParams};
use tandem_tower::media::camera_overlay::{project, Pinhole};
use tandem_types::{Footprint, Object, ObjectClass as Class};

/// `config/vehicle.toml`'s front camera.
fn front() -> CameraParams {
    CameraParams {
        name: "front".into(),
        x_m: 1.9,
        y_m: 0.0,
        z_m: 1.45,
        yaw_deg: 0.0,
        pitch_deg: 8.0,
        hfov_deg: 75.0,
        width_px: 640,
        height_px: 360,
    }
}

#[test]
fn the_box_drawn_at_the_tower_encloses_the_walker_the_camera_shows() {
    let map_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/maps/tandem_test_track.osm");
    let map = LaneletMap::load(&map_path, None).unwrap();
    let raster = GroundRaster::from_map(&map, &GroundRasterParams::default()).unwrap();
    let cam = front();
    let renderer = CameraRenderer::new(&cam).unwrap();
    let ego = Pose2 {
        p: Vec2::new(5.0, 0.0),
        yaw: 0.1,
    };
    let state = VehicleState {
        pose: Some(Pose2D {
            x_m: ego.p.x,
            y_m: ego.p.y,
            yaw_rad: ego.yaw,
        }),
        ..Default::default()
    };
    // The calibration the vehicle sends with its offer.
    let pinhole = Pinhole::new(&tandem_vehicle_media::video_feed::calibration(&cam)).unwrap();
    // Walkers at several places in the view: ahead, to the left, to the
    // right, near and far.
    for (ahead_m, left_m) in [(10.0, 0.0), (8.0, 3.0), (14.0, -4.0), (25.0, 1.0), (6.0, -1.5)] {
        let (s, c) = ego.yaw.sin_cos();
        let p = Vec2::new(ego.p.x + c * ahead_m - s * left_m, ego.p.y + s * ahead_m + c * left_m);
        let walker = Object {
            id: 7,
            class: Class::Pedestrian,
            pose: Pose2 { p, yaw: 0.0 },
            velocity: Vec2::default(),
            footprint: Footprint::Disc { radius_m: 0.3 },
            height_m: 1.75,
            uncertainty: None,
        };
        let mut with = vec![0; renderer.frame_len()];
        let mut without = vec![0; renderer.frame_len()];
        renderer.render(&raster, ego, &[walker], &mut with).unwrap();
        renderer.render(&raster, ego, &[], &mut without).unwrap();
        // The walker's pixels: where the two pictures differ.
        let (w, h) = (cam.width_px as usize, cam.height_px as usize);
        let mut seen = (usize::MAX, usize::MAX, 0usize, 0usize, 0usize);
        for j in 0..h {
            for i in 0..w {
                let k = 3 * (j * w + i);
                if with[k..k + 3] != without[k..k + 3] {
                    seen = (seen.0.min(i), seen.1.min(j), seen.2.max(i), seen.3.max(j), seen.4 + 1);
                }
            }
        }
        assert!(seen.4 > 20, "walker at ({ahead_m}, {left_m}) m: {} pixels", seen.4);
        let objects = TrackedObjects {
            objects: vec![TrackedObject {
                id: 7,
                class: ObjectClass::Pedestrian as i32,
                pose: Some(Pose2D {
                    x_m: p.x,
                    y_m: p.y,
                    yaw_rad: 0.0,
                }),
                length_m: 0.6,
                width_m: 0.6,
                height_m: 1.75,
                ..Default::default()
            }],
            ..Default::default()
        };
        let out = project(&pinhole, &state, &objects, cam.width_px, cam.height_px);
        assert_eq!(out.len(), 1, "walker at ({ahead_m}, {left_m}) m not drawn");
        let pts = out[0].segments.iter().flat_map(|s| s.iter());
        let b = pts.fold((f64::MAX, f64::MAX, f64::MIN, f64::MIN), |b, p| {
            (b.0.min(p.0), b.1.min(p.1), b.2.max(p.0), b.3.max(p.1))
        });
        let at = format!("walker at ({ahead_m}, {left_m}) m: pixels {seen:?}, box {b:?}");
        // Every pixel of the walker inside the box (1 px for rounding).
        assert!(seen.0 as f64 >= b.0 - 1.0 && seen.2 as f64 + 1.0 <= b.2 + 1.0, "{at}");
        assert!(seen.1 as f64 >= b.1 - 1.0 && seen.3 as f64 + 1.0 <= b.3 + 1.0, "{at}");
        // And the box hugs it: the walker fills most of its height, and its
        // disc (0.6 m across) more than half the width of the 0.6 m box seen
        // at an angle.
        let (bw, bh) = (b.2 - b.0, b.3 - b.1);
        let (sw, sh) = ((seen.2 - seen.0 + 1) as f64, (seen.3 - seen.1 + 1) as f64);
        assert!(sh >= 0.8 * bh, "{at}");
        assert!(sw >= 0.5 * bw, "{at}");
    }
}
