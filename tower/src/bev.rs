//! The bird's-eye view of what the vehicle's autonomy plans around: the
//! ego, the thinned obstacle returns of its latest LiDAR scan
//! (`tandem/v/<vid>/points`, dots on top when the vehicle perceives with
//! LiDAR: grey those its compare-map filter found on its map, placed with
//! the ego estimate, dark blue the rest; the title gives the share on the
//! map, so a localization error shows as structure off the map), the objects of `tandem/v/<vid>/objects` (boxes or discs coloured
//! by class, track ids) and the planner's predictions (mean paths and 2σ
//! ellipses), in the world frame around the ego; with a localizer, the
//! estimate's 2σ position ellipse (light blue) and, on a simulated world,
//! the true footprint (red outline, evaluation only); the inputs tag and the
//! localizer's state in the title, and ORACLE in red when the objects or
//! the ego are the simulator's truth.
//!
//! Drawn with plotters, around the ego (or around the origin without a
//! state), into a PNG (`tower run --bev-png FILE`, headless or not) and into
//! the live window of [`crate::bev_window`]. Known limits: the ego is drawn with a nominal
//! 4.6 × 1.8 m footprint (the tower does not know the car's size).
use plotters::prelude::*;
use std::path::Path;
use tandem_common::msg::{ObjectClass, ObstaclePoints, TrackedObject, TrackedObjects, VehicleState};

/// Half the side of the square drawn around the ego, metres.
pub const VIEW_HALF_M: f64 = 30.0;
/// Image side, pixels.
pub const VIEW_PX: u32 = 900;
/// Nominal ego footprint (Prius class), metres.
const EGO_LENGTH_M: f64 = 4.6;
const EGO_WIDTH_M: f64 = 1.8;

/// The colour of a class.
pub fn class_colour(class: i32) -> RGBColor {
    match ObjectClass::try_from(class).unwrap_or(ObjectClass::Unspecified) {
        ObjectClass::Pedestrian => RGBColor(44, 160, 44),
        ObjectClass::Cyclist => RGBColor(148, 103, 189),
        ObjectClass::Car => RGBColor(31, 119, 180),
        ObjectClass::Barrier | ObjectClass::Cone | ObjectClass::Wall => RGBColor(127, 127, 127),
        ObjectClass::Unknown | ObjectClass::Unspecified => RGBColor(255, 127, 14),
    }
}

/// The corners of a `length` × `width` box at (x, y) facing `yaw`, closed.
fn outline(x: f64, y: f64, yaw: f64, length: f64, width: f64) -> Vec<(f64, f64)> {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (hl, hw) = (0.5 * length, 0.5 * width);
    [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw), (hl, hw)]
        .iter()
        .map(|(a, b)| (x + c * a - s * b, y + s * a + c * b))
        .collect()
}

/// The 2σ ellipse of a 2-D covariance around (x, y), closed.
fn ellipse(x: f64, y: f64, xx: f64, xy: f64, yy: f64) -> Vec<(f64, f64)> {
    // Eigen-decomposition of the symmetric 2×2 matrix.
    let (tr, det) = (xx + yy, xx * yy - xy * xy);
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = ((tr / 2.0 + disc).max(0.0), (tr / 2.0 - disc).max(0.0));
    let angle = 0.5 * (2.0 * xy).atan2(xx - yy);
    let (a, b) = (2.0 * l1.sqrt(), 2.0 * l2.sqrt());
    let (c, s) = (angle.cos(), angle.sin());
    (0..=32)
        .map(|k| {
            let t = k as f64 * std::f64::consts::TAU / 32.0;
            let (u, v) = (a * t.cos(), b * t.sin());
            (x + c * u - s * v, y + s * u + c * v)
        })
        .collect()
}

fn object_outline(o: &TrackedObject) -> Vec<(f64, f64)> {
    let p = o.pose.unwrap_or_default();
    if o.class == ObjectClass::Pedestrian as i32 {
        let r = 0.5 * o.length_m.max(o.width_m);
        ellipse(p.x_m, p.y_m, r * r / 4.0, 0.0, r * r / 4.0)
    } else {
        outline(p.x_m, p.y_m, p.yaw_rad, o.length_m, o.width_m)
    }
}

/// The colour of the ego estimate's 2σ ellipse.
const ESTIMATE_COLOUR: RGBColor = RGBColor(0, 150, 200);

/// A localizer state as the title shows it.
fn localizer_state(state: i32) -> &'static str {
    use tandem_common::msg::LocalizerState as S;
    match S::try_from(state).unwrap_or(S::Unspecified) {
        S::Uninitialised => "uninitialised",
        S::Tracking => "tracking",
        S::Lost => "LOST",
        S::Oracle => "off (sim-truth)",
        S::Unspecified => "unknown",
    }
}

/// The colour of the returns on the vehicle's map: a warm grey no class,
/// text or (neutral grey) grid line uses.
pub const MAP_POINT_COLOUR: RGBColor = RGBColor(165, 150, 135);

/// The share of a points message's returns on the map, percent.
pub fn on_map_pct(p: &ObstaclePoints) -> f64 {
    100.0 * p.on_map.iter().filter(|b| **b).count() as f64 / p.on_map.len().max(1) as f64
}

/// The colour of the obstacle returns: a dark blue no class, text or grid
/// line uses (those are class colours or greys).
pub const POINT_COLOUR: RGBColor = RGBColor(20, 20, 120);

/// World positions of the returns of a points message.
pub fn point_positions(p: &ObstaclePoints) -> impl Iterator<Item = (f64, f64)> + '_ {
    p.dx_cm
        .iter()
        .zip(&p.dy_cm)
        .map(|(dx, dy)| (p.origin_x_m + *dx as f64 / 100.0, p.origin_y_m + *dy as f64 / 100.0))
}

/// Draws the view into a PNG at `out`; `points` on top of the objects.
pub fn render_png(
    out: &Path,
    ego: Option<&VehicleState>,
    objects: &TrackedObjects,
    points: Option<&ObstaclePoints>,
) -> Result<(), String> {
    let root = BitMapBackend::new(out, (VIEW_PX, VIEW_PX)).into_drawing_area();
    draw_view(&root, ego, objects, points).map_err(|e| format!("{}: {e}", out.display()))
}

/// The view as packed RGB, `VIEW_PX` × `VIEW_PX` (the live window's frame).
pub fn render_rgb(
    ego: Option<&VehicleState>,
    objects: &TrackedObjects,
    points: Option<&ObstaclePoints>,
) -> Result<Vec<u8>, String> {
    let mut rgb = vec![0u8; VIEW_PX as usize * VIEW_PX as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (VIEW_PX, VIEW_PX)).into_drawing_area();
        draw_view(&root, ego, objects, points)?;
    }
    Ok(rgb)
}

/// Draws the view on `root`.
fn draw_view<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    ego: Option<&VehicleState>,
    objects: &TrackedObjects,
    points: Option<&ObstaclePoints>,
) -> Result<(), String> {
    tandem_common::plot::register_font()?;
    let e = ego.and_then(|s| s.pose).unwrap_or_default();
    let (cx, cy) = (e.x_m, e.y_m);
    let err = |e: &dyn std::fmt::Display| e.to_string();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let localization = ego.and_then(|s| s.localization.as_ref());
    let ego_oracle = localization.is_some_and(|l| l.oracle);
    let title = format!(
        "{} objects at t = {:.1} s; {}{}{}{}",
        objects.objects.len(),
        objects.t_s,
        objects.inputs,
        localization.map_or_else(String::new, |l| format!(", localizer {}", localizer_state(l.state))),
        points
            .filter(|p| !p.on_map.is_empty())
            .map_or_else(String::new, |p| format!(
                ", {:.0} % of the returns on the map",
                on_map_pct(p)
            )),
        if objects.oracle || ego_oracle {
            " — ORACLE (simulator ground truth)"
        } else {
            ""
        }
    );
    let colour = if objects.oracle || ego_oracle { RED } else { BLACK };
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 16).into_font().color(&colour))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - VIEW_HALF_M..cx + VIEW_HALF_M, cy - VIEW_HALF_M..cy + VIEW_HALF_M)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("x [m] (world)")
        .y_desc("y [m] (world)")
        .draw()
        .map_err(|e| err(&e))?;
    let ego_box = outline(cx, cy, e.yaw_rad, EGO_LENGTH_M, EGO_WIDTH_M);
    chart
        .draw_series(std::iter::once(Polygon::new(ego_box, RGBColor(60, 60, 60).filled())))
        .map_err(|e| err(&e))?;
    if let Some(l) = localization.filter(|l| !l.oracle) {
        // The estimate's 2σ position ellipse, and, on a simulated world, where
        // the car truly is (evaluation only).
        chart
            .draw_series(std::iter::once(PathElement::new(
                ellipse(cx, cy, l.cov_xx, l.cov_xy, l.cov_yy),
                ESTIMATE_COLOUR.stroke_width(2),
            )))
            .map_err(|e| err(&e))?;
        if let Some(t) = l.sim_truth_pose {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    outline(t.x_m, t.y_m, t.yaw_rad, EGO_LENGTH_M, EGO_WIDTH_M),
                    RED.stroke_width(1),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    for o in &objects.objects {
        let c = class_colour(o.class);
        let p = o.pose.unwrap_or_default();
        chart
            .draw_series(std::iter::once(Polygon::new(object_outline(o), c.filled())))
            .map_err(|e| err(&e))?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{}", o.id),
                (p.x_m + 0.6, p.y_m + 0.6),
                ("sans-serif", 12).into_font().color(&c),
            )))
            .map_err(|e| err(&e))?;
        if o.prediction.is_empty() {
            continue;
        }
        let path: Vec<(f64, f64)> = o.prediction.iter().map(|g| (g.x_m, g.y_m)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(path, c.stroke_width(1))))
            .map_err(|e| err(&e))?;
        for g in o.prediction.iter().step_by(5) {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    ellipse(g.x_m, g.y_m, g.cov_xx, g.cov_xy, g.cov_yy),
                    c.mix(0.5).stroke_width(1),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    // The returns on top: the points inside a box show what it was fitted to;
    // those the vehicle found on its map in grey, so structure off the map
    // (blue) shows the estimate against the map.
    if let Some(p) = points {
        chart
            .draw_series(point_positions(p).enumerate().map(|(i, q)| {
                let on_map = p.on_map.get(i).copied().unwrap_or(false);
                Circle::new(q, 1, if on_map { MAP_POINT_COLOUR } else { POINT_COLOUR }.filled())
            }))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Writes the view to `out` through a temporary file and a rename, so a
/// reader never sees half an image.
pub fn write_png(
    out: &Path,
    ego: Option<&VehicleState>,
    objects: &TrackedObjects,
    points: Option<&ObstaclePoints>,
) -> Result<(), String> {
    let tmp = out.with_extension("tmp.png");
    render_png(&tmp, ego, objects, points)?;
    std::fs::rename(&tmp, out).map_err(|e| format!("{}: {e}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_common::msg::{Gaussian2D, Pose2D};

    #[test]
    fn a_2_sigma_ellipse_of_an_axis_covariance_has_its_axes() {
        let pts = ellipse(1.0, 2.0, 4.0, 0.0, 1.0);
        let max_dx = pts.iter().map(|p| (p.0 - 1.0).abs()).fold(0.0, f64::max);
        let max_dy = pts.iter().map(|p| (p.1 - 2.0).abs()).fold(0.0, f64::max);
        assert!(
            (max_dx - 4.0).abs() < 1e-9 && (max_dy - 2.0).abs() < 0.01,
            "{max_dx} {max_dy}"
        );
    }

    #[test]
    fn the_view_draws_a_walker_in_its_class_colour() {
        let walker = TrackedObject {
            id: 2_000_001,
            class: ObjectClass::Pedestrian as i32,
            pose: Some(Pose2D {
                x_m: 10.0,
                y_m: 0.0,
                yaw_rad: 0.0,
            }),
            length_m: 0.6,
            width_m: 0.6,
            height_m: 1.7,
            prediction: (0..36)
                .map(|k| Gaussian2D {
                    x_m: 10.0,
                    y_m: 0.1 * k as f64,
                    cov_xx: 0.01,
                    cov_xy: 0.0,
                    cov_yy: 0.01,
                })
                .collect(),
            ..Default::default()
        };
        let msg = TrackedObjects {
            inputs: "objects=lidar;ego=sim-truth(oracle)".into(),
            objects: vec![walker],
            ..Default::default()
        };
        let dir = std::env::temp_dir().join(format!("tandem-bev-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("bev.png");
        let count = |img: &[u8], c: RGBColor| img.chunks(3).filter(|p| p == &[c.0, c.1, c.2]).count();
        write_png(&out, None, &msg, None).unwrap();
        let mut img = vec![0u8; (VIEW_PX * VIEW_PX * 3) as usize];
        let decoded = png_rgb(&out, &mut img);
        assert_eq!(decoded, (VIEW_PX, VIEW_PX));
        let green = class_colour(ObjectClass::Pedestrian as i32);
        let n = count(&img, green);
        assert!(n > 20, "{n} walker pixels");
        assert_eq!(count(&img, POINT_COLOUR), 0, "no points without a points message");
        // A wall of returns 20 m ahead, 5 m long.
        let wall = ObstaclePoints {
            origin_x_m: 1.0,
            origin_y_m: 0.0,
            dx_cm: vec![1900; 26],
            dy_cm: (0..26).map(|i| -250 + 20 * i).collect(),
            returns: 400,
            ..Default::default()
        };
        assert_eq!(point_positions(&wall).next(), Some((20.0, -2.5)));
        write_png(&out, None, &msg, Some(&wall)).unwrap();
        png_rgb(&out, &mut img);
        let dots = count(&img, POINT_COLOUR);
        assert!(dots > 26, "{dots} point pixels");
        assert!(count(&img, green) > 20, "the walker is still drawn");
        assert_eq!(count(&img, MAP_POINT_COLOUR), 0, "no map labels, no map colour");
        // The half of the wall the vehicle found on its map is grey.
        let labelled = ObstaclePoints {
            on_map: (0..26).map(|i| i < 13).collect(),
            ..wall.clone()
        };
        assert!((on_map_pct(&labelled) - 50.0).abs() < 1e-9);
        write_png(&out, None, &msg, Some(&labelled)).unwrap();
        png_rgb(&out, &mut img);
        let (grey, blue) = (count(&img, MAP_POINT_COLOUR), count(&img, POINT_COLOUR));
        assert!(grey > 13 && blue > 13, "{grey} map and {blue} other point pixels");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Reads an 8-bit RGB PNG into `buf`; its size.
    fn png_rgb(path: &Path, buf: &mut [u8]) -> (u32, u32) {
        let img = image::open(path).unwrap().to_rgb8();
        buf[..img.as_raw().len()].copy_from_slice(img.as_raw());
        img.dimensions()
    }
}
