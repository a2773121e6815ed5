//! Measures of the single-scan stages against references nobody here
//! produced: labelled boxes (KITTI) and a grid-minimum ground reference.
use super::ground::PointClass;
use super::shape::{bev_iou, wrap_half, Rect, Shaped, SizeClass};
use tandem_pointcloud::PointCloud;

/// The reference of [`ground_check`] as `vehicle perceive` and the tests
/// use it: 1 m cells with at least 5 returns; more than 0.3 m over the
/// cell's lowest return is an obstacle (the measure), within 0.15 m
/// of it ground.
pub const CHECK_CELL_M: f32 = 1.0;
/// See [`CHECK_CELL_M`].
pub const CHECK_ABOVE_M: f32 = 0.3;
/// See [`CHECK_CELL_M`].
pub const CHECK_ON_M: f32 = 0.15;
/// See [`CHECK_CELL_M`].
pub const CHECK_MIN_POINTS: usize = 5;
/// A labelled box counts as found within 1 m of its centre and at a
/// bird's-eye IoU of 0.5 ([`BoxMatch::hit`]).
pub const HIT_CENTRE_M: f64 = 1.0;
/// See [`HIT_CENTRE_M`].
pub const HIT_IOU: f64 = 0.5;

/// A labelled box in the sensor frame.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthBox {
    /// Label as the dataset gives it (e.g. `Car`).
    pub label: String,
    /// The footprint.
    pub rect: Rect,
}

/// How one labelled box was found.
#[derive(Debug, Clone, PartialEq)]
pub struct BoxMatch {
    /// Index of the labelled box.
    pub truth: usize,
    /// Index of the nearest found object of the expected class, if any.
    pub found: Option<usize>,
    /// Centre distance, metres.
    pub centre_error_m: f64,
    /// Bird's-eye IoU.
    pub iou: f64,
    /// Heading error up to a half turn, degrees.
    pub yaw_error_deg: f64,
}

impl BoxMatch {
    /// Found within `centre_m` and with an IoU of at least `iou`.
    pub fn hit(&self, centre_m: f64, iou: f64) -> bool {
        self.found.is_some() && self.centre_error_m <= centre_m && self.iou >= iou
    }
}

/// For each labelled box, the found object of `class` nearest its centre.
pub fn match_boxes(objects: &[Shaped], truth: &[TruthBox], class: SizeClass) -> Vec<BoxMatch> {
    truth
        .iter()
        .enumerate()
        .map(|(ti, t)| {
            let dist = |o: &Shaped| (o.rect.center[0] - t.rect.center[0]).hypot(o.rect.center[1] - t.rect.center[1]);
            let best = objects
                .iter()
                .enumerate()
                .filter(|(_, o)| o.class == class)
                .min_by(|a, b| dist(a.1).total_cmp(&dist(b.1)));
            match best {
                Some((i, o)) => BoxMatch {
                    truth: ti,
                    found: Some(i),
                    centre_error_m: dist(o),
                    iou: bev_iou(&o.rect, &t.rect),
                    yaw_error_deg: wrap_half(o.rect.yaw - t.rect.yaw).abs().to_degrees(),
                },
                None => BoxMatch {
                    truth: ti,
                    found: None,
                    centre_error_m: f64::INFINITY,
                    iou: 0.0,
                    yaw_error_deg: f64::NAN,
                },
            }
        })
        .collect()
}

/// The ground filter against a reference ground: the lowest return of each
/// `cell_m` square cell (with at least `min_points`) is the local ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundCheck {
    /// Returns more than `above_m` over the local ground.
    pub above: usize,
    /// Of those, kept (labelled obstacle).
    pub above_kept: usize,
    /// Returns within `on_m` of the local ground.
    pub on: usize,
    /// Of those, removed (labelled ground).
    pub on_removed: usize,
}

impl GroundCheck {
    /// Share of the high returns kept.
    pub fn kept_share(&self) -> f64 {
        self.above_kept as f64 / self.above.max(1) as f64
    }
    /// Share of the ground returns removed.
    pub fn removed_share(&self) -> f64 {
        self.on_removed as f64 / self.on.max(1) as f64
    }
}

/// Compares `labels` with the grid-minimum ground of `cloud`: returns more
/// than `above_m` over their cell's lowest return should be kept, returns
/// within `on_m` of it removed. Cells with fewer than `min_points` returns
/// are left out (one return is its own minimum). A reference, not the truth:
/// a cell wholly covered by a car roof has the roof as its minimum.
pub fn ground_check(
    cloud: &PointCloud,
    labels: &[PointClass],
    cell_m: f32,
    above_m: f32,
    on_m: f32,
    min_points: usize,
) -> GroundCheck {
    use std::collections::HashMap;
    let key = |x: f32, y: f32| ((x / cell_m).floor() as i64, (y / cell_m).floor() as i64);
    let mut cells: HashMap<(i64, i64), (f32, usize)> = HashMap::new();
    for p in cloud.returns() {
        let e = cells.entry(key(p.x, p.y)).or_insert((f32::INFINITY, 0));
        e.0 = e.0.min(p.z);
        e.1 += 1;
    }
    let mut c = GroundCheck {
        above: 0,
        above_kept: 0,
        on: 0,
        on_removed: 0,
    };
    for (p, l) in cloud.points.iter().zip(labels) {
        if !p.is_return() {
            continue;
        }
        let (ground, n) = cells[&key(p.x, p.y)];
        if n < min_points {
            continue;
        }
        let h = p.z - ground;
        if h > above_m {
            c.above += 1;
            c.above_kept += usize::from(*l == PointClass::Obstacle);
        } else if h <= on_m {
            c.on += 1;
            c.on_removed += usize::from(*l == PointClass::Ground);
        }
    }
    c
}
