//! The vehicle's objects drawn into a camera's picture: each object's box
//! (from the ground up to its height) projected through the camera's pinhole
//! model from the vehicle's latest pose, in its class colour, with its track
//! id above it.
//!
//! - Inputs: the camera's [`CameraCalibration`] (sent by the vehicle with its
//!   offer), the latest [`VehicleState`] (the pose) and [`TrackedObjects`];
//!   the picture's size as decoded (a picture sent smaller than the
//!   calibration's size is the same view scaled).
//! - Output: an [`OverlayPicture`], BGRA (GStreamer's overlay format on
//!   little-endian machines), transparent except for the lines and labels,
//!   which the decoder's `overlaycomposition` blends over every frame.
//! - Parameters: [`NEAR_M`] (box edges closer to the lens plane are cut),
//!   [`LINE_PX`], [`MAX_LEAD_S`].
//! - Limits: the pose and objects are the latest received, not those of the
//!   frame's capture (the picture lags them by the video latency, typically
//!   0.1–0.3 s, so boxes run slightly ahead of moving people); objects are
//!   moved on at their velocity from their time to the state's. The ground is
//!   taken as flat at z = 0 in the vehicle frame (no pitch or roll of the
//!   body). Lens distortion is not modelled: the calibration is a pinhole,
//!   which the simulated cameras are.
use crate::bev::class_colour;
use plotters::prelude::*;
use tandem_common::msg::{CameraCalibration, TrackedObject, TrackedObjects, VehicleState};

/// Box edges closer than this to the lens plane are cut there, m.
pub const NEAR_M: f64 = 0.3;
/// Line width of the boxes, px.
pub const LINE_PX: u32 = 2;
/// Objects are moved on at their velocity by at most this, s (older objects
/// are drawn where they were last seen).
pub const MAX_LEAD_S: f64 = 0.5;

/// Where the latest vehicle state and objects come from (the station's
/// subscriptions); `None` until both were received.
#[derive(Clone)]
pub struct WorldSource(pub std::sync::Arc<dyn Fn() -> Option<(VehicleState, TrackedObjects)> + Send + Sync>);

impl WorldSource {
    /// The latest state and objects.
    pub fn latest(&self) -> Option<(VehicleState, TrackedObjects)> {
        (self.0)()
    }
}

impl std::fmt::Debug for WorldSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("WorldSource")
    }
}

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// A calibrated camera seen from the vehicle's rear axle.
#[derive(Debug, Clone)]
pub struct Pinhole {
    mount: V3,
    forward: V3,
    right: V3,
    up: V3,
    /// Focal length at the calibration's width, px.
    focal_px: f64,
    width_px: f64,
}

impl Pinhole {
    /// The camera of `c`; `None` for a calibration that describes no camera
    /// (no size, or a field of view outside (1°, 170°)).
    pub fn new(c: &CameraCalibration) -> Option<Self> {
        if c.width_px == 0 || c.height_px == 0 || !(1.0..170.0).contains(&c.hfov_deg) || !c.pitch_deg.is_finite() {
            return None;
        }
        let (sy, cy) = c.yaw_deg.to_radians().sin_cos();
        let (sp, cp) = c.pitch_deg.to_radians().sin_cos();
        let forward = [cp * cy, cp * sy, -sp];
        let right = [sy, -cy, 0.0];
        // up = right × forward
        let up = [
            right[1] * forward[2] - right[2] * forward[1],
            right[2] * forward[0] - right[0] * forward[2],
            right[0] * forward[1] - right[1] * forward[0],
        ];
        Some(Self {
            mount: [c.x_m, c.y_m, c.z_m],
            forward,
            right,
            up,
            focal_px: 0.5 * f64::from(c.width_px) / (0.5 * c.hfov_deg.to_radians()).tan(),
            width_px: f64::from(c.width_px),
        })
    }

    /// `p` (vehicle frame) relative to the lens: (right, down, depth), m.
    fn camera_frame(&self, p: V3) -> V3 {
        let d = [p[0] - self.mount[0], p[1] - self.mount[1], p[2] - self.mount[2]];
        [dot(d, self.right), -dot(d, self.up), dot(d, self.forward)]
    }

    /// The picture point of `c` (camera frame, depth > 0) in a `w` × `h`
    /// picture, px from the top-left corner.
    fn pixel(&self, c: V3, w: f64, h: f64) -> (f64, f64) {
        let f = self.focal_px * w / self.width_px;
        (0.5 * w + f * c[0] / c[2], 0.5 * h + f * c[1] / c[2])
    }
}

/// One object's outline in the picture.
#[derive(Debug, Clone, PartialEq)]
pub struct Outline {
    /// Track id.
    pub id: u32,
    /// `ObjectClass` as sent.
    pub class: i32,
    /// Visible pieces of the box's edges, px (within the picture).
    pub segments: Vec<[(f64, f64); 2]>,
}

/// World point → vehicle frame of the rear-axle pose `(x, y, yaw)`.
fn to_vehicle(ego: (f64, f64, f64), p: V3) -> V3 {
    let (s, c) = ego.2.sin_cos();
    let (dx, dy) = (p[0] - ego.0, p[1] - ego.1);
    [c * dx + s * dy, -s * dx + c * dy, p[2]]
}

/// The eight corners of `o`'s box, `lead_s` along its velocity, world frame:
/// the four at the ground, then the four at its height.
fn corners(o: &TrackedObject, lead_s: f64) -> [V3; 8] {
    let p = o.pose.unwrap_or_default();
    let (x, y) = (p.x_m + o.vx_mps * lead_s, p.y_m + o.vy_mps * lead_s);
    let (s, c) = p.yaw_rad.sin_cos();
    let (hl, hw) = (0.5 * o.length_m, 0.5 * o.width_m);
    let mut out = [[0.0; 3]; 8];
    for (k, (a, b)) in [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)].into_iter().enumerate() {
        let (cx, cy) = (x + c * a - s * b, y + s * a + c * b);
        out[k] = [cx, cy, 0.0];
        out[k + 4] = [cx, cy, o.height_m.max(0.0)];
    }
    out
}

/// The box's twelve edges as corner indices.
const EDGES: [(usize, usize); 12] = [
    (0, 1),
    (1, 2),
    (2, 3),
    (3, 0),
    (4, 5),
    (5, 6),
    (6, 7),
    (7, 4),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];

/// Cuts the segment `a`–`b` (camera frame) at the near plane; `None` if it
/// lies wholly in front of it.
fn clip_near(a: V3, b: V3) -> Option<(V3, V3)> {
    let cut = |p: V3, q: V3| {
        let t = (NEAR_M - p[2]) / (q[2] - p[2]);
        [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]), NEAR_M]
    };
    match (a[2] >= NEAR_M, b[2] >= NEAR_M) {
        (true, true) => Some((a, b)),
        (true, false) => Some((a, cut(a, b))),
        (false, true) => Some((cut(b, a), b)),
        (false, false) => None,
    }
}

/// Cuts the segment `a`–`b` to the rectangle [0, w] × [0, h]
/// (Liang–Barsky); `None` if it misses it.
fn clip_rect(a: (f64, f64), b: (f64, f64), w: f64, h: f64) -> Option<[(f64, f64); 2]> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0), (dx, w - a.0), (-dy, a.1), (dy, h - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let r = q / p;
        if p < 0.0 {
            t0 = t0.max(r);
        } else {
            t1 = t1.min(r);
        }
        if t0 > t1 {
            return None;
        }
    }
    Some([(a.0 + t0 * dx, a.1 + t0 * dy), (a.0 + t1 * dx, a.1 + t1 * dy)])
}

/// The outlines of `objects` seen by `cam` from the pose of `state` in a
/// `w` × `h` picture; objects wholly outside the picture are left out.
pub fn project(cam: &Pinhole, state: &VehicleState, objects: &TrackedObjects, w: u32, h: u32) -> Vec<Outline> {
    let e = state.pose.unwrap_or_default();
    let ego = (e.x_m, e.y_m, e.yaw_rad);
    let lead_s = (state.t_s - objects.t_s).clamp(0.0, MAX_LEAD_S);
    let (wf, hf) = (f64::from(w), f64::from(h));
    objects
        .objects
        .iter()
        .filter_map(|o| {
            let c = corners(o, lead_s).map(|p| cam.camera_frame(to_vehicle(ego, p)));
            let segments: Vec<_> = EDGES
                .iter()
                .filter_map(|&(i, j)| clip_near(c[i], c[j]))
                .filter_map(|(a, b)| clip_rect(cam.pixel(a, wf, hf), cam.pixel(b, wf, hf), wf, hf))
                .collect();
            (!segments.is_empty()).then_some(Outline {
                id: o.id,
                class: o.class,
                segments,
            })
        })
        .collect()
}

/// A transparent picture with the outlines on it.
#[derive(Debug, Clone)]
pub struct OverlayPicture {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// BGRA, 4 bytes a pixel, rows unpadded; alpha 0 or 255.
    pub bgra: Vec<u8>,
}

/// Draws `outlines` into a `w` × `h` picture: lines in the class colour,
/// the track id above the outline's highest point.
pub fn draw(outlines: &[Outline], w: u32, h: u32) -> Result<OverlayPicture, String> {
    tandem_common::plot::register_font()?;
    // Drawn on black, which no class colour is; black becomes transparent
    // (the labels' anti-aliased edges stay as a dark rim, which keeps them
    // legible on a bright picture).
    let mut rgb = vec![0u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        for o in outlines {
            let colour = class_colour(o.class);
            let px = |p: (f64, f64)| (p.0.round() as i32, p.1.round() as i32);
            for [a, b] in &o.segments {
                root.draw(&PathElement::new(vec![px(*a), px(*b)], colour.stroke_width(LINE_PX)))
                    .map_err(|e| e.to_string())?;
            }
            let top = o
                .segments
                .iter()
                .flat_map(|s| s.iter())
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .copied()
                .unwrap_or_default();
            let at = (top.0.round() as i32, (top.1.round() as i32 - 16).max(0));
            root.draw(&Text::new(
                format!("{}", o.id),
                at,
                ("sans-serif", 14).into_font().color(&colour),
            ))
            .map_err(|e| e.to_string())?;
        }
        root.present().map_err(|e| e.to_string())?;
    }
    let mut bgra = Vec::with_capacity(rgb.len() / 3 * 4);
    for p in rgb.chunks_exact(3) {
        let a = if p == [0, 0, 0] { 0 } else { 255 };
        bgra.extend_from_slice(&[p[2], p[1], p[0], a]);
    }
    Ok(OverlayPicture {
        width: w,
        height: h,
        bgra,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::msg::{ObjectClass, Pose2D};

    /// The front camera of `config/vehicle.toml`'s default rig, level.
    fn front() -> CameraCalibration {
        CameraCalibration {
            name: "front".into(),
            x_m: 1.5,
            y_m: 0.0,
            z_m: 1.5,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            hfov_deg: 90.0,
            width_px: 640,
            height_px: 360,
        }
    }

    fn walker(id: u32, x: f64, y: f64) -> TrackedObject {
        TrackedObject {
            id,
            class: ObjectClass::Pedestrian as i32,
            pose: Some(Pose2D {
                x_m: x,
                y_m: y,
                yaw_rad: 0.0,
            }),
            length_m: 0.6,
            width_m: 0.6,
            height_m: 1.8,
            ..Default::default()
        }
    }

    fn scene(objects: Vec<TrackedObject>) -> (VehicleState, TrackedObjects) {
        let state = VehicleState {
            t_s: 1.0,
            pose: Some(Pose2D::default()),
            ..Default::default()
        };
        let objects = TrackedObjects {
            t_s: 1.0,
            objects,
            ..Default::default()
        };
        (state, objects)
    }

    fn bounds(o: &Outline) -> (f64, f64, f64, f64) {
        let pts = o.segments.iter().flat_map(|s| s.iter());
        pts.fold((f64::MAX, f64::MAX, f64::MIN, f64::MIN), |b, p| {
            (b.0.min(p.0), b.1.min(p.1), b.2.max(p.0), b.3.max(p.1))
        })
    }

    #[test]
    fn a_walker_straight_ahead_is_centred_and_sized_by_its_distance() {
        let cam = Pinhole::new(&front()).unwrap();
        let (state, objects) = scene(vec![walker(7, 11.5, 0.0)]);
        let out = project(&cam, &state, &objects, 640, 360);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].id, 7);
        let (u0, v0, u1, v1) = bounds(&out[0]);
        // Focal 320 px; the near face is 9.7 m from the lens, so the 0.6 m
        // wide box spans 320 · 0.6 / 9.7 ≈ 19.8 px about the centre.
        assert!((0.5 * (u0 + u1) - 320.0).abs() < 0.5, "{u0}..{u1}");
        assert!((u1 - u0 - 320.0 * 0.6 / 9.7).abs() < 0.5, "{u0}..{u1}");
        // Its foot is below the horizon (lens 1.5 m up), its head (1.8 m)
        // just above it.
        assert!((v1 - (180.0 + 320.0 * 1.5 / 9.7)).abs() < 0.5, "{v1}");
        assert!((v0 - (180.0 - 320.0 * 0.3 / 9.7)).abs() < 0.5, "{v0}");
    }

    #[test]
    fn a_walker_to_the_left_appears_left_and_one_behind_not_at_all() {
        let cam = Pinhole::new(&front()).unwrap();
        let (state, objects) = scene(vec![walker(1, 11.5, 3.0), walker(2, -8.0, 0.0)]);
        let out = project(&cam, &state, &objects, 640, 360);
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(out[0].id, 1);
        assert!(bounds(&out[0]).2 < 320.0);
    }

    #[test]
    fn the_pose_of_the_vehicle_moves_the_view() {
        let cam = Pinhole::new(&front()).unwrap();
        // Facing +y from (0, -10): a walker at the origin is 10 m ahead.
        let (mut state, objects) = scene(vec![walker(3, 0.0, 0.0)]);
        state.pose = Some(Pose2D {
            x_m: 0.0,
            y_m: -10.0,
            yaw_rad: std::f64::consts::FRAC_PI_2,
        });
        let out = project(&cam, &state, &objects, 640, 360);
        let (u0, _, u1, _) = bounds(&out[0]);
        assert!((0.5 * (u0 + u1) - 320.0).abs() < 0.5, "{u0}..{u1}");
    }

    #[test]
    fn a_smaller_picture_is_the_same_view_scaled() {
        let cam = Pinhole::new(&front()).unwrap();
        let (state, objects) = scene(vec![walker(1, 9.0, 1.0)]);
        let full = bounds(&project(&cam, &state, &objects, 640, 360)[0]);
        let half = bounds(&project(&cam, &state, &objects, 320, 180)[0]);
        for (f, h) in [(full.0, half.0), (full.1, half.1), (full.2, half.2), (full.3, half.3)] {
            assert!((f / 2.0 - h).abs() < 1e-9, "{full:?} {half:?}");
        }
    }

    #[test]
    fn an_object_astride_the_lens_plane_is_cut_and_kept_in_the_picture() {
        let cam = Pinhole::new(&front()).unwrap();
        // A long car beside and through the lens plane.
        let mut car = walker(4, 1.5, 2.0);
        car.class = ObjectClass::Car as i32;
        car.length_m = 6.0;
        car.width_m = 1.8;
        car.height_m = 1.5;
        let (state, objects) = scene(vec![car]);
        let out = project(&cam, &state, &objects, 640, 360);
        assert_eq!(out.len(), 1);
        for [a, b] in &out[0].segments {
            for p in [a, b] {
                assert!((0.0..=640.0).contains(&p.0) && (0.0..=360.0).contains(&p.1), "{p:?}");
            }
        }
    }

    #[test]
    fn objects_are_moved_on_to_the_state_time_but_not_beyond_the_lead_limit() {
        let cam = Pinhole::new(&front()).unwrap();
        let mut w = walker(1, 11.5, 0.0);
        w.vy_mps = 2.0;
        let (mut state, objects) = scene(vec![w]);
        state.t_s = 1.25;
        let a = bounds(&project(&cam, &state, &objects, 640, 360)[0]);
        state.t_s = 9.0;
        let b = bounds(&project(&cam, &state, &objects, 640, 360)[0]);
        // 0.5 m left at 0.25 s, 1 m at the limit (to the left: smaller u).
        assert!((320.0 - 0.5 * (a.0 + a.2) - 320.0 * 0.5 / 10.0).abs() < 1.0, "{a:?}");
        assert!((320.0 - 0.5 * (b.0 + b.2) - 320.0 * 1.0 / 10.0).abs() < 1.0, "{b:?}");
    }

    #[test]
    fn a_calibration_that_describes_no_camera_is_refused() {
        for c in [
            CameraCalibration { width_px: 0, ..front() },
            CameraCalibration {
                hfov_deg: 180.0,
                ..front()
            },
            CameraCalibration {
                pitch_deg: f64::NAN,
                ..front()
            },
        ] {
            assert!(Pinhole::new(&c).is_none(), "{c:?}");
        }
    }

    #[test]
    fn the_picture_is_transparent_but_for_the_lines_in_the_class_colour() {
        let o = Outline {
            id: 12,
            class: ObjectClass::Pedestrian as i32,
            segments: vec![[(10.0, 50.0), (90.0, 50.0)]],
        };
        let p = draw(&[o], 100, 80).unwrap();
        assert_eq!(p.bgra.len(), 100 * 80 * 4);
        let px = |x: usize, y: usize| &p.bgra[(y * 100 + x) * 4..(y * 100 + x) * 4 + 4];
        let c = class_colour(ObjectClass::Pedestrian as i32);
        assert_eq!(px(50, 50), [c.2, c.1, c.0, 255]);
        assert_eq!(px(50, 70)[3], 0, "below the line");
        assert_eq!(px(5, 50)[3], 0, "left of the line");
        // The label sits above the line.
        let label = (0..34).any(|y| (10..40).any(|x| px(x, y)[3] == 255));
        assert!(label, "no label above the line");
    }
}
