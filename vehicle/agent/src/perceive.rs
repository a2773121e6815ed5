//! `vehicle perceive FILE`: the single-scan perception stages (ground,
//! clusters, shapes) on one point cloud file, with `objects.json`, a
//! bird's-eye PNG and, given labelled boxes, how many were found.
use anyhow::Context;
use plotters::prelude::*;
use serde::Serialize;
use std::path::{Path, PathBuf};
use tandem_perception::eval::{
    self, BoxMatch, GroundCheck, TruthBox, CHECK_ABOVE_M, CHECK_CELL_M, CHECK_MIN_POINTS, CHECK_ON_M, HIT_CENTRE_M,
    HIT_IOU,
};
use tandem_perception::{PerceptionParams, PointClass, Rect, ScanObjects, SizeClass};
use tandem_pointcloud::{Format, PointCloud};

/// What to perceive and where to write.
#[derive(Debug, Clone)]
pub struct PerceiveOptions {
    /// The cloud.
    pub file: PathBuf,
    /// Its format (default: from the name).
    pub format: Option<Format>,
    /// Output directory.
    pub out: PathBuf,
    /// Labelled boxes to measure against (the `kitti_*_boxes.json` layout).
    pub truth: Option<PathBuf>,
    /// Run the stages this many times and report the time percentiles.
    pub repeat: usize,
}

/// A found object as `objects.json` lists it (sensor frame).
#[derive(Debug, Clone, Serialize)]
pub struct ObjectRecord {
    /// `vehicle`, `pedestrian` or `unknown` (from size alone).
    pub class: &'static str,
    /// `box`, `circle` or `hull`.
    pub shape: &'static str,
    /// Box centre, metres.
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// See `x`.
    pub z: f64,
    /// Box length, metres.
    pub length: f64,
    /// Box width, metres.
    pub width: f64,
    /// Box height, metres.
    pub height: f64,
    /// Heading of the length side, radians.
    pub yaw: f64,
    /// Returns in the cluster.
    pub points: usize,
    /// Convex hull (x, y) for `hull` objects.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub hull: Vec<[f64; 2]>,
}

/// The run's results.
#[derive(Debug, Clone)]
pub struct PerceiveReport {
    /// Points read, and of them returns.
    pub points: usize,
    /// Returns labelled ground.
    pub ground: usize,
    /// Returns labelled obstacle.
    pub obstacle: usize,
    /// The objects.
    pub objects: Vec<ObjectRecord>,
    /// Ground filter against the grid-minimum reference.
    pub ground_check: GroundCheck,
    /// One per labelled box, when given.
    pub matches: Vec<BoxMatch>,
    /// Wall time of the stages, milliseconds, one per repetition, sorted.
    pub stages_ms: Vec<f64>,
}

/// Runs the stages on the file and writes `objects.json` and `bev.png`.
pub fn run(params: &PerceptionParams, opts: &PerceiveOptions) -> anyhow::Result<PerceiveReport> {
    let cloud = tandem_pointcloud::read(&opts.file, opts.format)?;
    let truth = match &opts.truth {
        Some(p) => read_truth(p)?,
        None => Vec::new(),
    };
    let mut stages_ms = Vec::new();
    let mut scan = None;
    for _ in 0..opts.repeat.max(1) {
        let t0 = std::time::Instant::now();
        let s = tandem_perception::perceive_scan(&cloud, params).with_context(|| opts.file.display().to_string())?;
        stages_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        scan = Some(s);
    }
    stages_ms.sort_by(f64::total_cmp);
    let scan = scan.expect("at least one repetition");
    let objects: Vec<ObjectRecord> = scan.objects.iter().map(record).collect();
    std::fs::create_dir_all(&opts.out).with_context(|| opts.out.display().to_string())?;
    let json = opts.out.join("objects.json");
    std::fs::write(&json, serde_json::to_string_pretty(&objects)?).with_context(|| json.display().to_string())?;
    let png = opts.out.join("bev.png");
    draw_bev(&png, &opts.file, &cloud, &scan, &truth).map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
    let ground_check = eval::ground_check(
        &cloud,
        &scan.labels,
        CHECK_CELL_M,
        CHECK_ABOVE_M,
        CHECK_ON_M,
        CHECK_MIN_POINTS,
    );
    let matches = eval::match_boxes(&scan.objects, &truth, SizeClass::Vehicle);
    Ok(PerceiveReport {
        points: cloud.len(),
        ground: scan.count(PointClass::Ground),
        obstacle: scan.count(PointClass::Obstacle),
        objects,
        ground_check,
        matches,
        stages_ms,
    })
}

impl PerceiveReport {
    /// The lines `vehicle perceive` prints.
    pub fn lines(&self) -> Vec<String> {
        let count = |c: &str| self.objects.iter().filter(|o| o.class == c).count();
        let mut out = vec![
            format!(
                "objects: {} vehicle, {} pedestrian, {} unknown (class from size only)",
                count("vehicle"),
                count("pedestrian"),
                count("unknown")
            ),
            format!(
                "points: {} ({} returns: {} ground, {} obstacle); stages {}",
                self.points,
                self.ground + self.obstacle,
                self.ground,
                self.obstacle,
                self.timing()
            ),
            format!(
                "ground check (lowest return per {CHECK_CELL_M} m cell as the local ground): kept {:.1} % of {} returns more than {CHECK_ABOVE_M} m above it, removed {:.1} % of {} within {CHECK_ON_M} m of it",
                100.0 * self.ground_check.kept_share(),
                self.ground_check.above,
                100.0 * self.ground_check.removed_share(),
                self.ground_check.on
            ),
        ];
        if !self.matches.is_empty() {
            let hits: Vec<&BoxMatch> = self.matches.iter().filter(|m| m.hit(HIT_CENTRE_M, HIT_IOU)).collect();
            for m in &self.matches {
                out.push(format!(
                    "  labelled box {}: {} (centre error {:.2} m, IoU {:.2}, yaw error {:.1}°)",
                    m.truth,
                    if m.hit(HIT_CENTRE_M, HIT_IOU) {
                        "found"
                    } else {
                        "missed"
                    },
                    m.centre_error_m,
                    m.iou,
                    m.yaw_error_deg
                ));
            }
            let max_yaw = hits.iter().map(|m| m.yaw_error_deg).fold(0.0, f64::max);
            out.push(format!(
                "labelled vehicles found: {}/{} (centre ≤ {HIT_CENTRE_M} m, IoU ≥ {HIT_IOU}); yaw error of those found ≤ {max_yaw:.1}°",
                hits.len(),
                self.matches.len()
            ));
        }
        out
    }
}

impl PerceiveReport {
    /// `12.3 ms`, or `p50 / p99 / max over N runs` when repeated.
    fn timing(&self) -> String {
        let v = &self.stages_ms;
        let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        if v.len() == 1 {
            format!("{:.1} ms", v[0])
        } else {
            format!(
                "p50 {:.1} / p99 {:.1} / max {:.1} ms over {} runs",
                at(0.5),
                at(0.99),
                at(1.0),
                v.len()
            )
        }
    }
}

fn record(o: &tandem_perception::Shaped) -> ObjectRecord {
    let shape = match o.class {
        SizeClass::Vehicle => "box",
        SizeClass::Pedestrian => "circle",
        SizeClass::Unknown => "hull",
    };
    ObjectRecord {
        class: o.class.name(),
        shape,
        x: o.rect.center[0],
        y: o.rect.center[1],
        z: (o.z_range[0] + o.z_range[1]) / 2.0,
        length: o.rect.length,
        width: o.rect.width,
        height: o.z_range[1] - o.z_range[0],
        yaw: o.rect.yaw,
        points: o.points,
        hull: o.hull.clone(),
    }
}

/// The labelled boxes file: `{"boxes": [{"label", "center": [x, y, z],
/// "size_lwh": [l, w, h], "yaw"}]}`, LiDAR frame.
#[derive(serde::Deserialize)]
struct TruthFile {
    boxes: Vec<TruthEntry>,
}

#[derive(serde::Deserialize)]
struct TruthEntry {
    label: String,
    center: [f64; 3],
    size_lwh: [f64; 3],
    yaw: f64,
}

/// Reads labelled boxes.
pub fn read_truth(path: &Path) -> anyhow::Result<Vec<TruthBox>> {
    let text = std::fs::read_to_string(path).with_context(|| path.display().to_string())?;
    let file: TruthFile =
        serde_json::from_str(&text).with_context(|| format!("{}: not a boxes file", path.display()))?;
    Ok(file
        .boxes
        .into_iter()
        .map(|b| TruthBox {
            label: b.label,
            rect: Rect {
                center: [b.center[0], b.center[1]],
                length: b.size_lwh[0],
                width: b.size_lwh[1],
                yaw: b.yaw,
            },
        })
        .collect())
}

/// Bird's-eye view: ground grey, obstacle returns black, shapes coloured
/// by class, labelled boxes red.
fn draw_bev(
    out: &Path,
    file: &Path,
    cloud: &PointCloud,
    scan: &ScanObjects,
    truth: &[TruthBox],
) -> Result<(), Box<dyn std::error::Error>> {
    tandem_common::plot::register_font()?;
    // The square around the central 98 % of the returns (a far stray
    // return would shrink everything else to a dot).
    let pct = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let at = |q: usize| v.get((v.len().saturating_sub(1)) * q / 100).copied().unwrap_or(0.0);
        (at(1), at(99))
    };
    let (x0, x1) = pct(cloud.returns().map(|p| p.x as f64).collect());
    let (y0, y1) = pct(cloud.returns().map(|p| p.y as f64).collect());
    let half = ((x1 - x0).max(y1 - y0) / 2.0 + 2.0).max(5.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = BitMapBackend::new(out, (1200, 1200)).into_drawing_area();
    root.fill(&WHITE)?;
    let title = format!(
        "{}: ground grey, obstacle black; vehicle blue, pedestrian green, unknown orange; labelled red",
        file.file_name().and_then(|n| n.to_str()).unwrap_or("cloud")
    );
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)?;
    chart
        .configure_mesh()
        .x_desc("x [m] (forward)")
        .y_desc("y [m] (left)")
        .draw()?;
    for (class, colour) in [
        (PointClass::Ground, RGBColor(190, 190, 190)),
        (PointClass::Obstacle, BLACK),
    ] {
        chart.draw_series(
            cloud
                .points
                .iter()
                .zip(&scan.labels)
                .filter(|(_, l)| **l == class)
                .map(|(p, _)| Pixel::new((p.x as f64, p.y as f64), colour)),
        )?;
    }
    let outline = |r: &Rect| {
        let c = r.corners();
        c.iter()
            .chain(std::iter::once(&c[0]))
            .map(|q| (q[0], q[1]))
            .collect::<Vec<_>>()
    };
    for o in &scan.objects {
        let (colour, pts) = match o.class {
            SizeClass::Vehicle => (RGBColor(31, 119, 180), outline(&o.rect)),
            SizeClass::Pedestrian => (RGBColor(44, 160, 44), outline(&o.rect)),
            SizeClass::Unknown => (
                RGBColor(255, 127, 14),
                o.hull.iter().chain(o.hull.first()).map(|q| (q[0], q[1])).collect(),
            ),
        };
        chart.draw_series(std::iter::once(PathElement::new(pts, colour.stroke_width(2))))?;
    }
    for t in truth {
        chart.draw_series(std::iter::once(PathElement::new(outline(&t.rect), RED.stroke_width(2))))?;
    }
    root.present()?;
    Ok(())
}
