//! Shapes of clusters: an L-shape box for vehicle-sized clusters, a circle
//! for pedestrian-sized ones, the convex hull for the rest, as Autoware's
//! `shape_estimation`.
//!
//! - **L-shape**: the search-based fitting of Zhang et al., "Efficient
//!   L-Shape Fitting for Vehicle Detection Using Laser Scanners" (IV 2017),
//!   with their closeness criterion: every heading in [0°, 90°) at
//!   `l_shape_step_deg` is scored by Σ 1 / max(d, `closeness_min_m`), d the
//!   distance of each point to the nearer of the two rectangle edges it is
//!   closest to along each axis; the best heading gives the rectangle.
//! - **Vehicle corrector**: a visible side shorter than a car's minimum is
//!   grown to the default size away from the sensor (Autoware's
//!   `CarCorrector`: width 1.2–2.5 m, length 3.0–5.8 m, defaults at the
//!   middle of each range), since a LiDAR sees at most two sides of a car.
//! - **Size class**: from the box alone (no detector): a footprint of at most
//!   `pedestrian_max_extent_m` and a height in `pedestrian_height_m` is
//!   pedestrian-sized; a longest side within the corrector's length range
//!   (or its width range, when only the end of a car is seen) and a height in
//!   `vehicle_height_m` is vehicle-sized; the rest is unknown. In the loop
//!   the detector gives classes; this is what a scan alone supports.
use parry2d_f64::math::Point as P2;
use tandem_pointcloud::PointCloud;

/// `[perception.shape]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct ShapeParams {
    /// Heading step of the L-shape search, degrees (1).
    pub l_shape_step_deg: f64,
    /// Floor of the closeness distance, metres (0.01, Zhang et al.'s d0).
    pub closeness_min_m: f64,
    /// Car width range, metres (Autoware: 1.2–2.5).
    pub car_width_m: [f64; 2],
    /// Car length range, metres (Autoware: 3.0–5.8).
    pub car_length_m: [f64; 2],
    /// Height range of a vehicle-sized cluster, metres.
    pub vehicle_height_m: [f64; 2],
    /// Largest footprint side of a pedestrian-sized cluster, metres.
    pub pedestrian_max_extent_m: f64,
    /// Height range of a pedestrian-sized cluster, metres.
    pub pedestrian_height_m: [f64; 2],
}

/// What a cluster's size says it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SizeClass {
    /// Car-sized (box, corrected).
    Vehicle,
    /// Person-sized (circle).
    Pedestrian,
    /// Anything else (convex hull).
    Unknown,
}

impl SizeClass {
    /// Lower-case name, as in `objects.json`.
    pub fn name(self) -> &'static str {
        match self {
            SizeClass::Vehicle => "vehicle",
            SizeClass::Pedestrian => "pedestrian",
            SizeClass::Unknown => "unknown",
        }
    }
}

/// An oriented rectangle in the ground plane.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Rect {
    /// Centre, metres.
    pub center: [f64; 2],
    /// Side along `yaw`, metres (the longer one after fitting).
    pub length: f64,
    /// Side across, metres.
    pub width: f64,
    /// Heading of the length side, radians, in (-π/2, π/2].
    pub yaw: f64,
}

impl Rect {
    /// Corners, counter-clockwise.
    pub fn corners(&self) -> [[f64; 2]; 4] {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let (hl, hw) = (self.length / 2.0, self.width / 2.0);
        [(hl, hw), (-hl, hw), (-hl, -hw), (hl, -hw)]
            .map(|(a, b)| [self.center[0] + a * c - b * s, self.center[1] + a * s + b * c])
    }

    /// Area, m².
    pub fn area(&self) -> f64 {
        self.length * self.width
    }
}

/// A cluster's estimated shape.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Shaped {
    /// Size class.
    pub class: SizeClass,
    /// The box (for a circle: the square around it; for a hull: the L-shape
    /// rectangle around it).
    pub rect: Rect,
    /// Circle radius, metres, for pedestrian-sized clusters.
    pub radius: Option<f64>,
    /// Convex hull, counter-clockwise, for unknown clusters.
    pub hull: Vec<[f64; 2]>,
    /// Lowest and highest return, metres (sensor frame).
    pub z_range: [f64; 2],
    /// Returns in the cluster.
    pub points: usize,
}

/// Best L-shape rectangle of `xy` points (at least one), by the closeness
/// criterion.
pub fn l_shape(xy: &[[f64; 2]], p: &ShapeParams) -> Rect {
    l_shape_with_hull(xy, &convex_hull(xy), p)
}

/// [`l_shape`] given the points' convex hull: the rectangle's sides at any
/// heading touch hull vertices, so the search finds each heading's bounds
/// from the hull and passes over every point once, for the score.
fn l_shape_with_hull(xy: &[[f64; 2]], hull: &[[f64; 2]], p: &ShapeParams) -> Rect {
    let steps = (90.0 / p.l_shape_step_deg.max(0.01)).round().max(1.0) as usize;
    // A degenerate hull (one point, a line) may leave extremes out.
    let hull = if hull.len() >= 3 { hull } else { xy };
    let search = Search::new(xy, hull);
    let mut best = (f64::NEG_INFINITY, 0.0);
    for k in 0..steps {
        let theta = (k as f64 * p.l_shape_step_deg).to_radians();
        let score = search.closeness(theta, p.closeness_min_m);
        if score > best.0 {
            best = (score, theta);
        }
    }
    rectangle(xy, best.1)
}

/// Lanes of the search's inner loop: whole chunks of this many points let
/// the compiler turn it into SIMD instructions.
const LANES: usize = 8;

/// The L-shape search's working set: the points and the hull's vertices
/// relative to the points' mean, as `f32` columns, the points' padded to
/// whole [`LANES`] chunks. The search scores every heading over every point
/// (the hot loop of the shape stage); `f32` columns let it run as SIMD.
/// Relative to the mean, `f32` resolves a cluster of a few metres to about
/// a micrometre, four orders below Zhang et al.'s d0 (1 cm); only headings
/// whose scores tie to `f32` rounding can order differently than in `f64`.
/// The chosen rectangle is computed in `f64`.
struct Search {
    x: Vec<f32>,
    y: Vec<f32>,
    /// 1 for a point, 0 for the padding (copies of the first point).
    weight: Vec<f32>,
    hull_x: Vec<f32>,
    hull_y: Vec<f32>,
}

impl Search {
    fn new(xy: &[[f64; 2]], hull: &[[f64; 2]]) -> Self {
        let n = xy.len();
        let mean = xy
            .iter()
            .fold([0.0, 0.0], |a, q| [a[0] + q[0] / n as f64, a[1] + q[1] / n as f64]);
        let padded = n.div_ceil(LANES) * LANES;
        let column = |pts: &[[f64; 2]], k: usize, len: usize| {
            let mut v: Vec<f32> = pts.iter().map(|q| (q[k] - mean[k]) as f32).collect();
            v.resize(len, v[0]);
            v
        };
        let mut weight = vec![1.0; n];
        weight.resize(padded, 0.0);
        Search {
            x: column(xy, 0, padded),
            y: column(xy, 1, padded),
            weight,
            hull_x: column(hull, 0, hull.len()),
            hull_y: column(hull, 1, hull.len()),
        }
    }

    /// Zhang et al.'s closeness score of heading `theta`.
    fn closeness(&self, theta: f64, d0: f64) -> f64 {
        let (c, s) = (theta.cos() as f32, theta.sin() as f32);
        // The same arithmetic as the points' below, so the bounds are theirs.
        let (mut lo1, mut hi1, mut lo2, mut hi2) = (f32::INFINITY, f32::NEG_INFINITY, f32::INFINITY, f32::NEG_INFINITY);
        for (&x, &y) in self.hull_x.iter().zip(&self.hull_y) {
            let (u, v) = (x * c + y * s, y * c - x * s);
            (lo1, hi1, lo2, hi2) = (min(lo1, u), max(hi1, u), min(lo2, v), max(hi2, v));
        }
        let d0 = d0 as f32;
        let mut sum = [0.0f32; LANES];
        for ((x, y), w) in lanes(&self.x).zip(lanes(&self.y)).zip(lanes(&self.weight)) {
            for l in 0..LANES {
                let (u, v) = (x[l] * c + y[l] * s, y[l] * c - x[l] * s);
                // A point may round a hair outside the hull's bounds: d ≥ d0
                // holds either way.
                let d1 = min(hi1 - u, u - lo1);
                let d2 = min(hi2 - v, v - lo2);
                sum[l] += w[l] / max(min(d1, d2), d0);
            }
        }
        sum.iter().map(|&v| v as f64).sum()
    }
}

/// A padded column as whole chunks of [`LANES`].
fn lanes(v: &[f32]) -> impl Iterator<Item = &[f32; LANES]> {
    v.chunks_exact(LANES).map(|c| c.try_into().expect("a whole chunk"))
}

/// `a.min(b)` for numbers that are not NaN, in the form SIMD `min` takes.
#[inline(always)]
fn min(a: f32, b: f32) -> f32 {
    if a < b {
        a
    } else {
        b
    }
}

/// `a.max(b)` for numbers that are not NaN, in the form SIMD `max` takes.
#[inline(always)]
fn max(a: f32, b: f32) -> f32 {
    if a > b {
        a
    } else {
        b
    }
}

fn bounds(v: &[f64]) -> (f64, f64) {
    v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| {
        (lo.min(x), hi.max(x))
    })
}

/// The rectangle of heading `theta` around the points, length the longer side.
fn rectangle(xy: &[[f64; 2]], theta: f64) -> Rect {
    let (c, s) = (theta.cos(), theta.sin());
    let (min1, max1) = bounds(&xy.iter().map(|q| q[0] * c + q[1] * s).collect::<Vec<_>>());
    let (min2, max2) = bounds(&xy.iter().map(|q| -q[0] * s + q[1] * c).collect::<Vec<_>>());
    let (m1, m2) = ((min1 + max1) / 2.0, (min2 + max2) / 2.0);
    let center = [m1 * c - m2 * s, m1 * s + m2 * c];
    let (l1, l2) = (max1 - min1, max2 - min2);
    if l1 >= l2 {
        Rect {
            center,
            length: l1,
            width: l2,
            yaw: wrap_half(theta),
        }
    } else {
        Rect {
            center,
            length: l2,
            width: l1,
            yaw: wrap_half(theta + std::f64::consts::FRAC_PI_2),
        }
    }
}

/// Angle into (-π/2, π/2]: a box's heading is known up to a half turn.
pub fn wrap_half(a: f64) -> f64 {
    let pi = std::f64::consts::PI;
    let mut x = a.rem_euclid(pi);
    if x > pi / 2.0 {
        x -= pi;
    }
    x
}

/// Grows a car's box seen from the sensor at the origin: each side below
/// its minimum becomes the default, extended away from the sensor.
/// When only an end is seen (the longer visible side is short for a car's
/// length but fits its width, the other side thin), that side is the width.
pub fn correct_vehicle(r: Rect, p: &ShapeParams) -> Rect {
    let mid = |range: [f64; 2]| (range[0] + range[1]) / 2.0;
    let e1 = [r.yaw.cos(), r.yaw.sin()];
    let e2 = [-r.yaw.sin(), r.yaw.cos()];
    let end_seen = r.length < p.car_length_m[0] && r.length <= p.car_width_m[1] && r.width < p.car_width_m[0];
    let ((len_axis, len), (wid_axis, wid)) = if end_seen {
        ((e2, r.width), (e1, r.length))
    } else {
        ((e1, r.length), (e2, r.width))
    };
    let yaw = wrap_half(len_axis[1].atan2(len_axis[0]));
    let mut out = Rect {
        center: r.center,
        length: len,
        width: wid,
        yaw,
    };
    let axes = [(len_axis, len, p.car_length_m), (wid_axis, wid, p.car_width_m)];
    for (k, (axis, size, range)) in axes.into_iter().enumerate() {
        if size >= range[0] {
            continue;
        }
        let grown = mid(range);
        // Away from the sensor: the side the centre lies on, seen from it.
        let along = r.center[0] * axis[0] + r.center[1] * axis[1];
        let shift = (grown - size) / 2.0 * if along >= 0.0 { 1.0 } else { -1.0 };
        out.center = [out.center[0] + shift * axis[0], out.center[1] + shift * axis[1]];
        if k == 0 {
            out.length = grown;
        } else {
            out.width = grown;
        }
    }
    if out.width > out.length {
        out = Rect {
            length: out.width,
            width: out.length,
            yaw: wrap_half(out.yaw + std::f64::consts::FRAC_PI_2),
            ..out
        };
    }
    out
}

/// The shape of the cluster `indices` of `cloud`.
pub fn estimate(cloud: &PointCloud, indices: &[usize], p: &ShapeParams) -> Shaped {
    let xy: Vec<[f64; 2]> = indices
        .iter()
        .map(|&i| [cloud.points[i].x as f64, cloud.points[i].y as f64])
        .collect();
    let (zlo, zhi) = bounds(&indices.iter().map(|&i| cloud.points[i].z as f64).collect::<Vec<_>>());
    let height = zhi - zlo;
    let hull = convex_hull(&xy);
    let fitted = l_shape_with_hull(&xy, &hull, p);
    let within = |v: f64, r: [f64; 2]| (r[0]..=r[1]).contains(&v);
    let pedestrian = fitted.length <= p.pedestrian_max_extent_m && within(height, p.pedestrian_height_m);
    let vehicle = !pedestrian
        && within(height, p.vehicle_height_m)
        && fitted.length <= p.car_length_m[1]
        && fitted.width <= p.car_width_m[1]
        && fitted.length >= p.car_width_m[0];
    let (class, rect, radius, hull) = if pedestrian {
        let (c, r) = seen_cylinder(&xy);
        let square = Rect {
            center: c,
            length: 2.0 * r,
            width: 2.0 * r,
            yaw: 0.0,
        };
        (SizeClass::Pedestrian, square, Some(r), Vec::new())
    } else if vehicle {
        (SizeClass::Vehicle, correct_vehicle(fitted, p), None, Vec::new())
    } else {
        (SizeClass::Unknown, fitted, None, hull)
    };
    Shaped {
        class,
        rect,
        radius,
        hull,
        z_range: [zlo, zhi],
        points: indices.len(),
    }
}

/// Centre and radius of an upright cylinder (a person) from the returns on
/// the side facing the sensor at the origin. The radius is half the extent
/// across the line of sight. The returns' centroid lies π/4 · r short of
/// the axis: returns spaced evenly across the line of sight on a half circle
/// sit at a mean depth of r · E[cos φ] = π r / 4 in front of the centre. So
/// the centre is the centroid moved that far away from the sensor.
pub fn seen_cylinder(xy: &[[f64; 2]]) -> ([f64; 2], f64) {
    let n = xy.len() as f64;
    let c = xy.iter().fold([0.0, 0.0], |a, q| [a[0] + q[0] / n, a[1] + q[1] / n]);
    let d = c[0].hypot(c[1]);
    if d < 1e-6 {
        let r = xy.iter().map(|q| (q[0] - c[0]).hypot(q[1] - c[1])).fold(0.0, f64::max);
        return (c, r);
    }
    let (u, v) = ([c[0] / d, c[1] / d], [-c[1] / d, c[0] / d]);
    let (lo, hi) = bounds(&xy.iter().map(|q| q[0] * v[0] + q[1] * v[1]).collect::<Vec<_>>());
    let r = (hi - lo) / 2.0;
    let shift = std::f64::consts::FRAC_PI_4 * r;
    ([c[0] + shift * u[0], c[1] + shift * u[1]], r)
}

/// Convex hull, counter-clockwise (parry's); fewer than three points are
/// their own hull (parry asserts at least two).
pub fn convex_hull(xy: &[[f64; 2]]) -> Vec<[f64; 2]> {
    if xy.len() < 3 {
        return xy.to_vec();
    }
    let pts: Vec<P2<f64>> = xy.iter().map(|q| P2::new(q[0], q[1])).collect();
    parry2d_f64::transformation::convex_hull(&pts)
        .into_iter()
        .map(|q| [q.x, q.y])
        .collect()
}

/// Intersection over union of two rectangles in the ground plane.
pub fn bev_iou(a: &Rect, b: &Rect) -> f64 {
    let area = polygon_area(&clip(&a.corners(), &b.corners()));
    let union = a.area() + b.area() - area;
    if union > 0.0 {
        area / union
    } else {
        0.0
    }
}

/// `subject` clipped to the convex counter-clockwise `window`
/// (Sutherland–Hodgman).
fn clip(subject: &[[f64; 2]], window: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out = subject.to_vec();
    for i in 0..window.len() {
        let (a, b) = (window[i], window[(i + 1) % window.len()]);
        let side = |q: [f64; 2]| (b[0] - a[0]) * (q[1] - a[1]) - (b[1] - a[1]) * (q[0] - a[0]);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (sp, sq) = (side(p), side(q));
            if sp >= 0.0 {
                out.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out
}

/// Area of a simple polygon (shoelace), m².
fn polygon_area(poly: &[[f64; 2]]) -> f64 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum::<f64>()
        .abs()
        / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_pointcloud::Point;

    /// The two sides of a car a sensor at the origin sees: an L of returns.
    fn l_of(center: [f64; 2], yaw: f64, l: f64, w: f64) -> Vec<[f64; 2]> {
        let r = Rect {
            center,
            length: l,
            width: w,
            yaw,
        };
        let c = r.corners();
        // The corner nearest the origin and its two edges.
        let k = (0..4)
            .min_by(|&i, &j| c[i][0].hypot(c[i][1]).total_cmp(&c[j][0].hypot(c[j][1])))
            .unwrap();
        let (near, a, b) = (c[k], c[(k + 1) % 4], c[(k + 3) % 4]);
        let mut out = Vec::new();
        for t in 0..=40 {
            let f = t as f64 / 40.0;
            out.push([near[0] + f * (a[0] - near[0]), near[1] + f * (a[1] - near[1])]);
            out.push([near[0] + f * (b[0] - near[0]), near[1] + f * (b[1] - near[1])]);
        }
        out
    }

    /// The closeness criterion as written, in `f64`, over every point.
    fn closeness_f64(xy: &[[f64; 2]], theta: f64, d0: f64) -> f64 {
        let (c, s) = (theta.cos(), theta.sin());
        let along: Vec<[f64; 2]> = xy.iter().map(|q| [q[0] * c + q[1] * s, -q[0] * s + q[1] * c]).collect();
        let (lo, hi) = (0..2)
            .map(|k| bounds(&along.iter().map(|a| a[k]).collect::<Vec<_>>()))
            .fold((vec![], vec![]), |(mut lo, mut hi), (l, h)| {
                lo.push(l);
                hi.push(h);
                (lo, hi)
            });
        along
            .iter()
            .map(|a| {
                let d1 = (hi[0] - a[0]).min(a[0] - lo[0]);
                let d2 = (hi[1] - a[1]).min(a[1] - lo[1]);
                1.0 / d1.min(d2).max(d0)
            })
            .sum()
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(300))]
        /// The `f32` SIMD search, bounds from the hull, picks a heading whose
        /// `f64` closeness over every point is the best to within 10⁻⁴ of
        /// it: a tie at most, never a worse rectangle. Clusters of 1 to 300
        /// points (so padding and one-point hulls occur), noisy L-shapes and
        /// plain scatter, anywhere within 60 m.
        #[test]
        fn the_simd_search_scores_as_the_f64_criterion(
            centre in proptest::array::uniform2(-60.0f64..60.0),
            yaw in 0.0f64..std::f64::consts::PI,
            size in proptest::array::uniform2(0.2f64..5.0),
            noise in proptest::collection::vec(proptest::array::uniform2(-0.05f64..0.05), 1..300),
            scatter in proptest::bool::ANY,
        ) {
            let p = crate::configured().shape;
            let base = l_of(centre, yaw, size[0], size[1]);
            let xy: Vec<[f64; 2]> = noise
                .iter()
                .enumerate()
                .map(|(i, e)| {
                    let q = base[i % base.len()];
                    let k = if scatter { 20.0 * size[0] } else { 1.0 };
                    [q[0] + k * e[0], q[1] + k * e[1]]
                })
                .collect();
            let chosen = l_shape(&xy, &p).yaw;
            let steps = (90.0 / p.l_shape_step_deg).round() as usize;
            let scores: Vec<(f64, f64)> = (0..steps)
                .map(|k| {
                    let theta = (k as f64 * p.l_shape_step_deg).to_radians();
                    (theta, closeness_f64(&xy, theta, p.closeness_min_m))
                })
                .collect();
            let best = scores.iter().map(|s| s.1).fold(f64::NEG_INFINITY, f64::max);
            // The chosen heading is one of the searched ones, or that plus 90°.
            let found = scores
                .iter()
                .find(|(theta, _)| {
                    let d = wrap_half(chosen - theta);
                    d.abs() < 1e-9 || (d.abs() - std::f64::consts::FRAC_PI_2).abs() < 1e-9
                })
                .map(|s| s.1);
            let score = found.expect("the chosen heading is a searched one");
            proptest::prop_assert!(score >= best * (1.0 - 1e-4), "chose {score}, best {best}");
        }
    }

    /// One or two points are their own hull (parry asserts two or more) and
    /// still give a rectangle around them.
    #[test]
    fn one_and_two_points_fit_without_a_panic() {
        let p = crate::configured().shape;
        let one = l_shape(&[[3.0, 4.0]], &p);
        assert_eq!((one.center, one.length, one.width), ([3.0, 4.0], 0.0, 0.0));
        let two = l_shape(&[[0.0, 0.0], [2.0, 0.0]], &p);
        assert!((two.length - 2.0).abs() < 1e-9 && two.width.abs() < 1e-9, "{two:?}");
        assert_eq!(convex_hull(&[[1.0, 1.0]]), vec![[1.0, 1.0]]);
    }

    #[test]
    fn l_shape_recovers_the_heading_and_size_of_a_seen_l() {
        for yaw_deg in [0.0_f64, 17.0, 45.0, 71.0, -30.0] {
            let yaw = yaw_deg.to_radians();
            let xy = l_of([10.0, 3.0], yaw, 4.2, 1.8);
            let r = l_shape(&xy, &crate::configured().shape);
            let err = wrap_half(r.yaw - yaw).abs().to_degrees();
            assert!(err <= 1.0, "yaw {yaw_deg}°: fitted {}°", r.yaw.to_degrees());
            assert!((r.length - 4.2).abs() < 0.1 && (r.width - 1.8).abs() < 0.1, "{r:?}");
            let truth = Rect {
                center: [10.0, 3.0],
                length: 4.2,
                width: 1.8,
                yaw,
            };
            assert!(bev_iou(&r, &truth) > 0.9, "{}", bev_iou(&r, &truth));
        }
    }

    #[test]
    fn the_corrector_grows_a_seen_end_away_from_the_sensor() {
        // Only the rear (1.7 m wide, 0.3 m deep) of a car ahead is seen.
        let seen = Rect {
            center: [10.0, 0.0],
            length: 1.7,
            width: 0.3,
            yaw: std::f64::consts::FRAC_PI_2,
        };
        let r = correct_vehicle(seen, &crate::configured().shape);
        assert!((r.length - 4.4).abs() < 1e-9 && (r.width - 1.7).abs() < 1e-9, "{r:?}");
        assert!(wrap_half(r.yaw).abs() < 1e-9, "length now along x: {r:?}");
        assert!((r.center[0] - 12.05).abs() < 1e-9, "grown away from the sensor: {r:?}");
    }

    #[test]
    fn a_person_seen_from_one_side_is_centred_on_the_axis() {
        // Returns of a 0.3 m cylinder at (10, 2), one every 0.05° of
        // azimuth from the origin: only the facing half circle.
        let (cx, cy, r) = (10.0_f64, 2.0_f64, 0.3_f64);
        let mut xy = Vec::new();
        for k in 0..2000 {
            let az = (cy / cx).atan() - 0.05 + k as f64 * 0.00005;
            let (dx, dy) = (az.cos(), az.sin());
            // Ray-circle intersection, nearer root.
            let b = dx * cx + dy * cy;
            let disc = b * b - (cx * cx + cy * cy - r * r);
            if disc >= 0.0 {
                let t = b - disc.sqrt();
                xy.push([t * dx, t * dy]);
            }
        }
        assert!(xy.len() > 100);
        let (c, radius) = seen_cylinder(&xy);
        assert!((radius - r).abs() < 0.01, "radius {radius}");
        assert!((c[0] - cx).hypot(c[1] - cy) < 0.03, "centre {c:?}");
    }

    #[test]
    fn iou_of_known_overlaps() {
        let a = Rect {
            center: [0.0, 0.0],
            length: 2.0,
            width: 2.0,
            yaw: 0.0,
        };
        assert!((bev_iou(&a, &a) - 1.0).abs() < 1e-9);
        let b = Rect {
            center: [1.0, 0.0],
            ..a
        };
        assert!((bev_iou(&a, &b) - 1.0 / 3.0).abs() < 1e-9);
        let far = Rect {
            center: [5.0, 0.0],
            ..a
        };
        assert_eq!(bev_iou(&a, &far), 0.0);
    }

    #[test]
    fn classes_by_size() {
        let mut pts = Vec::new();
        // A person: 0.5 m across, 1.7 m tall.
        for i in 0..50 {
            let a = i as f32 * std::f32::consts::TAU / 50.0;
            pts.push(Point::at(5.0 + 0.25 * a.cos(), 0.25 * a.sin(), -1.7 + 0.034 * i as f32));
        }
        // A wall: 12 m long.
        for i in 0..120 {
            pts.push(Point::at(
                20.0,
                -6.0 + 0.1 * i as f32,
                -1.0 + 0.01 * (i % 20) as f32 * 10.0,
            ));
        }
        let cloud = PointCloud::unorganised(pts);
        let p = crate::configured().shape;
        let person = estimate(&cloud, &(0..50).collect::<Vec<_>>(), &p);
        assert_eq!(person.class, SizeClass::Pedestrian);
        assert!((person.radius.unwrap() - 0.25).abs() < 0.01);
        let wall = estimate(&cloud, &(50..170).collect::<Vec<_>>(), &p);
        assert_eq!(wall.class, SizeClass::Unknown);
        assert!(wall.hull.len() >= 2);
        let car: Vec<[f64; 2]> = l_of([8.0, -3.0], 0.3, 4.0, 1.7);
        let car_cloud = PointCloud::unorganised(
            car.iter()
                .enumerate()
                .map(|(i, q)| Point::at(q[0] as f32, q[1] as f32, -1.7 + 1.4 * (i % 2) as f32))
                .collect(),
        );
        let idx: Vec<usize> = (0..car_cloud.len()).collect();
        assert_eq!(estimate(&car_cloud, &idx, &p).class, SizeClass::Vehicle);
    }
}
