//! A synthetic perspective camera rendered from the simulated world: the
//! pixels behind the video stream to the tower when no real camera is
//! configured. Pure and deterministic: same inputs, same bytes.
//!
//! Two parts:
//! - [`GroundRaster`]: a top-down class raster of the road surface (off-road,
//!   pavement, road, kerb, lane marking), built once from the Lanelet2 map
//!   over the map's bounding box plus a margin; everything outside is
//!   off-road.
//! - [`CameraRenderer`]: a pinhole camera mounted on the vehicle. It
//!   precomputes, per pixel, where the pixel's ray meets the ground in the
//!   vehicle frame (pixels above the horizon get a sky gradient); pixels that
//!   cover a long stretch of ground near the horizon get two or four sample
//!   rays. A frame then costs two multiply-adds and three table look-ups per
//!   sample: the precomputed ground points are moved by the ego pose into
//!   raster cells. Objects are drawn on top as shaded prisms (boxes, and
//!   12-sided cylinders and cones) far to near (painter's algorithm), clipped
//!   at the near plane.
//!
//! Frames: the vehicle frame is the rear axle's (the ego pose), x forward,
//! y left, z up. The camera looks along its yaw (positive left) and pitch
//! (positive down); square pixels; output is packed RGB24, row-major, the
//! top-left pixel first.
//!
//! The top [`CameraParams::reserved_top_rows`] rows carry no objects: the
//! media pipeline stamps a timestamp code over them. No colour of the scene
//! is pure yellow (255, 255, 0): the tower draws its overlay in yellow.
//!
//! Known limits: flat ground; anti-aliasing only along pixel columns near the
//! horizon (object edges and far lines running towards the camera are
//! point-sampled); the ego body is not drawn (the default mount's lowest ray
//! meets the ground 3.8 m ahead of the rear axle, just past the bonnet);
//! objects are ordered by the distance of their centres, so two long objects
//! side by side can be drawn in the wrong order; shadows are a dark patch
//! under each object, not cast by the sun; line types are inferred from the
//! map's topology (the loaded map keeps no way tags), see [`GroundRaster`].
use crate::actors::{ActorClass, ObjectTruth};
use crate::collision::Footprint;
use std::collections::{HashMap, HashSet};
use tandem_common::geometry::{Pose2, Vec2};
use tandem_common::lanelet2::{Lanelet, LaneletMap};

/// Camera or ground raster parameters that cannot be used, or a frame buffer
/// of the wrong size.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// Width or height is zero or above [`MAX_IMAGE_SIDE_PX`].
    #[error(
        "camera {name}: image size {width_px}×{height_px} px must be between 1 and {MAX_IMAGE_SIDE_PX} on each side"
    )]
    ImageSize {
        /// Camera name.
        name: String,
        /// Requested width, pixels.
        width_px: u32,
        /// Requested height, pixels.
        height_px: u32,
    },
    /// The horizontal field of view is outside (1°, 170°).
    #[error("camera {name}: horizontal field of view {hfov_deg}° is outside (1°, 170°)")]
    FieldOfView {
        /// Camera name.
        name: String,
        /// Requested field of view, degrees.
        hfov_deg: f64,
    },
    /// The mount pose is not finite, below the ground or pitched beyond ±89°.
    #[error("camera {name}: {what}")]
    Mount {
        /// Camera name.
        name: String,
        /// What is wrong.
        what: String,
    },
    /// The output buffer does not hold exactly one RGB24 frame.
    #[error("frame buffer holds {got} bytes, one RGB24 frame is {expected} (width × height × 3)")]
    BufferSize {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
    /// The ground raster cannot be built.
    #[error("ground raster: {0}")]
    Raster(String),
}

/// Largest accepted image side, pixels (keeps `width × height × 3` far from
/// overflow and a renderer's tables below 1 GB).
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;

// ---------------------------------------------------------------------------
// Parameters
// ---------------------------------------------------------------------------

/// One camera (an entry of the camera rig).
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct CameraParams {
    /// Name, e.g. `front`: labels the stream.
    pub name: String,
    /// Mount position ahead of the rear axle, metres.
    pub x_m: f64,
    /// Mount position left of the centre line, metres.
    pub y_m: f64,
    /// Mount height above the ground, metres (> 0).
    pub z_m: f64,
    /// Viewing direction, degrees counter-clockwise from straight ahead
    /// (positive looks left).
    pub yaw_deg: f64,
    /// Tilt of the optical axis, degrees, positive looking down (|pitch| < 89°).
    pub pitch_deg: f64,
    /// Horizontal field of view, degrees, in (1°, 170°); the vertical one
    /// follows from the aspect ratio (square pixels).
    pub hfov_deg: f64,
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
}

/// Default rig mount: on the roof above the windscreen of the Prius-class
/// body (wheelbase 2.70 m, height 1.47 m), metres ahead of the rear axle.
const RIG_X_M: f64 = 1.5;
/// Default rig mount height, metres (lens just below the roof line).
const RIG_Z_M: f64 = 1.4;
/// Lateral offset of the side cameras from the centre line, metres.
const RIG_SIDE_Y_M: f64 = 0.3;
/// Yaw of the side cameras, degrees: with a 75° field of view they overlap
/// the front camera by 25° and reach 87.5° to the side.
const RIG_SIDE_YAW_DEG: f64 = 50.0;
/// Pitch of the rig, degrees down: the optical axis meets the ground 10 m ahead.
const RIG_PITCH_DEG: f64 = 8.0;
/// Horizontal field of view of the rig, degrees.
const RIG_HFOV_DEG: f64 = 75.0;
/// Image size of the rig, pixels (360p: three streams fit a 5G uplink).
const RIG_WIDTH_PX: u32 = 640;
/// Image height of the rig, pixels.
const RIG_HEIGHT_PX: u32 = 360;

impl CameraParams {
    fn rig(name: &str, y_m: f64, yaw_deg: f64) -> Self {
        Self {
            name: name.into(),
            x_m: RIG_X_M,
            y_m,
            z_m: RIG_Z_M,
            yaw_deg,
            pitch_deg: RIG_PITCH_DEG,
            hfov_deg: RIG_HFOV_DEG,
            width_px: RIG_WIDTH_PX,
            height_px: RIG_HEIGHT_PX,
        }
    }

    /// The front camera of the default rig: roof, centre line, straight ahead.
    pub fn front() -> Self {
        Self::rig("front", 0.0, 0.0)
    }

    /// The front-left camera of the default rig, looking 50° left.
    pub fn front_left() -> Self {
        Self::rig("front_left", RIG_SIDE_Y_M, RIG_SIDE_YAW_DEG)
    }

    /// The front-right camera of the default rig, looking 50° right.
    pub fn front_right() -> Self {
        Self::rig("front_right", -RIG_SIDE_Y_M, -RIG_SIDE_YAW_DEG)
    }

    /// The default rig: front, front-left, front-right.
    pub fn default_rig() -> Vec<Self> {
        vec![Self::front(), Self::front_left(), Self::front_right()]
    }

    /// Rows at the top of the frame left free of scene objects for the
    /// timestamp code the media pipeline stamps over them: 2·⌊width/40⌋.
    pub fn reserved_top_rows(&self) -> u32 {
        2 * (self.width_px / 40)
    }

    /// Bytes of one RGB24 frame.
    pub fn frame_len(&self) -> usize {
        self.width_px as usize * self.height_px as usize * 3
    }

    fn validate(&self) -> Result<(), CameraError> {
        let side = 1..=MAX_IMAGE_SIDE_PX;
        if !side.contains(&self.width_px) || !side.contains(&self.height_px) {
            return Err(CameraError::ImageSize {
                name: self.name.clone(),
                width_px: self.width_px,
                height_px: self.height_px,
            });
        }
        if !(self.hfov_deg > 1.0 && self.hfov_deg < 170.0) {
            return Err(CameraError::FieldOfView {
                name: self.name.clone(),
                hfov_deg: self.hfov_deg,
            });
        }
        let mount = |what: String| CameraError::Mount {
            name: self.name.clone(),
            what,
        };
        if ![self.x_m, self.y_m, self.z_m, self.yaw_deg, self.pitch_deg]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(mount("mount pose is not finite".into()));
        }
        if self.z_m <= 0.0 {
            return Err(mount(format!("mount height {} m must be above the ground", self.z_m)));
        }
        if self.pitch_deg.abs() >= 89.0 {
            return Err(mount(format!("pitch {}° must be within ±89°", self.pitch_deg)));
        }
        Ok(())
    }
}

/// How the ground raster is built (units in the names).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct GroundRasterParams {
    /// Cell size, metres.
    pub resolution_m: f64,
    /// Off-road margin around the map's bounding box, metres.
    pub margin_m: f64,
    /// Largest raster accepted, cells (one byte each).
    pub max_cells: usize,
    /// Width of painted lines, metres.
    pub line_width_m: f64,
    /// Length of a dash of a dashed lane line, metres.
    pub dash_length_m: f64,
    /// Gap between dashes, metres.
    pub dash_gap_m: f64,
    /// Width of the kerb band outside a road edge, metres.
    pub kerb_width_m: f64,
    /// Gap between a free road edge and its edge line, metres.
    pub edge_line_inset_m: f64,
}

impl Default for GroundRasterParams {
    fn default() -> Self {
        Self {
            // 5 cm: a 12 cm line is two to three cells wide.
            resolution_m: 0.05,
            margin_m: 30.0,
            // 64 MB: a 400 m × 400 m map at 5 cm.
            max_cells: 64 << 20,
            // German urban road markings (RMS): 12 cm lines, 3 m dashes, 6 m gaps.
            line_width_m: 0.12,
            dash_length_m: 3.0,
            dash_gap_m: 6.0,
            kerb_width_m: 0.3,
            edge_line_inset_m: 0.15,
        }
    }
}

impl GroundRasterParams {
    fn validate(&self) -> Result<(), CameraError> {
        let positive = [
            ("resolution_m", self.resolution_m),
            ("line_width_m", self.line_width_m),
            ("dash_length_m", self.dash_length_m),
            ("dash_gap_m", self.dash_gap_m),
            ("kerb_width_m", self.kerb_width_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(CameraError::Raster(format!("{name} = {v} must be positive")));
            }
        }
        for (name, v) in [
            ("margin_m", self.margin_m),
            ("edge_line_inset_m", self.edge_line_inset_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(CameraError::Raster(format!("{name} = {v} must not be negative")));
            }
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------
// Ground raster
// ---------------------------------------------------------------------------

/// Surface class of one ground cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum GroundClass {
    /// Grass or verge: everything that is not mapped.
    OffRoad = 0,
    /// Walkway lanelets (paving).
    Pavement = 1,
    /// Road asphalt: every lanelet that is not a walkway.
    Road = 2,
    /// Kerb or road edge: a light grey band outside a road edge.
    Kerb = 3,
    /// White painted line.
    Marking = 4,
}

impl GroundClass {
    const ALL: [GroundClass; 5] = [
        GroundClass::OffRoad,
        GroundClass::Pavement,
        GroundClass::Road,
        GroundClass::Kerb,
        GroundClass::Marking,
    ];
}

/// Side of a texture tile, cells; a power of two so look-ups wrap with a mask.
const TEXTURE_TILE_CELLS: usize = 256;
/// Lattice spacings of the two value-noise octaves, cells (0.8 m and 0.2 m
/// at 5 cm): coarse enough not to sparkle in the distance, fine enough to
/// give the operator a sense of motion over plain asphalt.
const TEXTURE_OCTAVE_CELLS: [usize; 2] = [16, 4];
/// Weights of the octaves.
const TEXTURE_OCTAVE_WEIGHTS: [f64; 2] = [0.65, 0.35];
/// Texture levels (5 bits: the palette index is `class << 5 | shade`).
const TEXTURE_LEVELS: u8 = 32;

/// A top-down class raster of the road surface, built once from a Lanelet2
/// map, plus a small tiled brightness texture.
///
/// Painted from bottom to top: walkway lanelets (pavement), then every other
/// lanelet (road), then kerbs (never over road), then lines. The map keeps no
/// way tags, so line types come from the topology, bound by bound of every
/// road lanelet (not crosswalks):
/// - shared, in the same orientation, with another road lanelet (a lane
///   beside in the same direction): dashed lane line;
/// - shared reversed with a road lanelet (the opposing lane): solid centre line;
/// - shared with a walkway: kerb;
/// - shared with nothing: kerb outside, solid edge line inside.
///
/// Bounds are matched by their node id sequences (the Lanelet2 convention);
/// bounds that coincide in geometry only are treated as free edges.
#[derive(Debug, Clone)]
pub struct GroundRaster {
    /// World position of the outer corner of cell (0, 0).
    origin: Vec2,
    resolution_m: f64,
    cols: usize,
    rows: usize,
    /// Class per cell, row-major from `origin` (+x along a row, +y across rows).
    cells: Vec<u8>,
    /// Brightness shade per cell, `0..TEXTURE_LEVELS`, tiled.
    texture: Vec<u8>,
}

/// What a lanelet bound is painted as.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BoundKind {
    Dashed,
    Solid,
    Kerb,
    KerbAndEdgeLine,
}

/// One bound to paint, in the driving direction of its lanelet.
struct BoundLine {
    points: Vec<Vec2>,
    /// +1 if the far side of the road (outwards) is to the left of `points`, −1 if to the right.
    outward: f64,
    kind: BoundKind,
}

fn is_walkway(l: &Lanelet) -> bool {
    matches!(l.subtype.as_str(), "walkway" | "shared_walkway" | "stairs")
}

/// Lanelets whose bounds carry road markings: asphalt lanes, not crosswalks.
fn has_markings(l: &Lanelet) -> bool {
    !is_walkway(l) && l.subtype != "crosswalk"
}

fn classify_bounds(map: &LaneletMap) -> Vec<BoundLine> {
    let mut by_nodes: HashMap<&[i64], Vec<i64>> = HashMap::new();
    for l in map.lanelets.values() {
        by_nodes.entry(&l.left_nodes).or_default().push(l.id);
        by_nodes.entry(&l.right_nodes).or_default().push(l.id);
    }
    let mut painted_lines: HashSet<Vec<i64>> = HashSet::new();
    let mut out = Vec::new();
    for l in map.lanelets.values().filter(|l| has_markings(l)) {
        for (nodes, points, outward) in [(&l.left_nodes, &l.left, 1.0), (&l.right_nodes, &l.right, -1.0)] {
            let reversed: Vec<i64> = nodes.iter().rev().copied().collect();
            let others = |key: &[i64]| -> Vec<&Lanelet> {
                by_nodes
                    .get(key)
                    .into_iter()
                    .flatten()
                    .filter(|id| **id != l.id)
                    .map(|id| &map.lanelets[id])
                    .collect()
            };
            let (same, opposite) = (others(nodes), others(&reversed));
            let kind = if same.iter().any(|m| has_markings(m)) {
                BoundKind::Dashed
            } else if opposite.iter().any(|m| has_markings(m)) {
                BoundKind::Solid
            } else if !same.is_empty() || !opposite.is_empty() {
                BoundKind::Kerb
            } else {
                BoundKind::KerbAndEdgeLine
            };
            // A line between two lanes is seen from both: paint it once, so
            // the dashes keep one phase.
            if matches!(kind, BoundKind::Dashed | BoundKind::Solid) {
                let key = if **nodes <= *reversed { nodes.clone() } else { reversed };
                if !painted_lines.insert(key) {
                    continue;
                }
            }
            out.push(BoundLine {
                points: points.clone(),
                outward,
                kind,
            });
        }
    }
    out
}

/// The polyline moved `d` metres to its left (negative: right), with mitred
/// vertices (the mitre limited to twice the offset at sharp corners).
fn offset_polyline(points: &[Vec2], d: f64) -> Vec<Vec2> {
    let normal = |i: usize| -> Option<Vec2> {
        let t = points[i + 1].minus(points[i]);
        let len = t.norm();
        (len > 1e-12).then(|| Vec2::new(-t.y / len, t.x / len))
    };
    let n = points.len();
    (0..n)
        .map(|i| {
            let before = if i > 0 { normal(i - 1) } else { None };
            let after = if i + 1 < n { normal(i) } else { None };
            let m = match (before, after) {
                (Some(a), Some(b)) => {
                    let s = a.plus(b);
                    let len = s.norm();
                    if len < 1e-9 {
                        b
                    } else {
                        let m = s.scale(1.0 / len);
                        m.scale(1.0 / m.dot(b).max(0.5))
                    }
                }
                (Some(a), None) => a,
                (None, Some(b)) => b,
                (None, None) => Vec2::default(),
            };
            points[i].plus(m.scale(d))
        })
        .collect()
}

/// A stable 64-bit mix (SplitMix64's finaliser): the texture is a fixed
/// function of the cell, not a random draw.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Periodic value noise in [0, 1) on a lattice of `spacing` cells that tiles
/// every [`TEXTURE_TILE_CELLS`].
fn value_noise(x: usize, y: usize, spacing: usize, octave: u64) -> f64 {
    let n = TEXTURE_TILE_CELLS / spacing;
    let lattice = |i: usize, j: usize| -> f64 {
        let h = mix64(((i % n) as u64) | ((j % n) as u64) << 20 | octave << 40);
        (h >> 11) as f64 / (1u64 << 53) as f64
    };
    let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
    let (i, j) = (x / spacing, y / spacing);
    let fx = smooth((x % spacing) as f64 / spacing as f64);
    let fy = smooth((y % spacing) as f64 / spacing as f64);
    let bottom = lattice(i, j) * (1.0 - fx) + lattice(i + 1, j) * fx;
    let top = lattice(i, j + 1) * (1.0 - fx) + lattice(i + 1, j + 1) * fx;
    bottom * (1.0 - fy) + top * fy
}

fn texture_tile() -> Vec<u8> {
    let mut tile = Vec::with_capacity(TEXTURE_TILE_CELLS * TEXTURE_TILE_CELLS);
    for y in 0..TEXTURE_TILE_CELLS {
        for x in 0..TEXTURE_TILE_CELLS {
            let v: f64 = TEXTURE_OCTAVE_CELLS
                .iter()
                .zip(TEXTURE_OCTAVE_WEIGHTS)
                .enumerate()
                .map(|(k, (spacing, w))| w * value_noise(x, y, *spacing, k as u64))
                .sum();
            tile.push(((v * f64::from(TEXTURE_LEVELS)) as u8).min(TEXTURE_LEVELS - 1));
        }
    }
    tile
}

impl GroundRaster {
    /// Rasterises the map's lanelets (see the type's documentation).
    pub fn from_map(map: &LaneletMap, params: &GroundRasterParams) -> Result<Self, CameraError> {
        params.validate()?;
        let mut lo = Vec2::new(f64::INFINITY, f64::INFINITY);
        let mut hi = Vec2::new(f64::NEG_INFINITY, f64::NEG_INFINITY);
        for p in map.lanelets.values().flat_map(|l| l.left.iter().chain(&l.right)) {
            lo = Vec2::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Vec2::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        if !(lo.x.is_finite() && lo.y.is_finite() && hi.x.is_finite() && hi.y.is_finite()) {
            return Err(CameraError::Raster("the map has no lanelets with finite points".into()));
        }
        let (res, margin) = (params.resolution_m, params.margin_m);
        let origin = Vec2::new(lo.x - margin, lo.y - margin);
        let cols = ((hi.x - lo.x + 2.0 * margin) / res).ceil().max(1.0);
        let rows = ((hi.y - lo.y + 2.0 * margin) / res).ceil().max(1.0);
        if cols * rows > params.max_cells as f64 {
            return Err(CameraError::Raster(format!(
                "{cols}×{rows} cells at {res} m exceed max_cells = {}: use a coarser resolution_m",
                params.max_cells
            )));
        }
        let (cols, rows) = (cols as usize, rows as usize);
        let mut raster = GroundRaster {
            origin,
            resolution_m: res,
            cols,
            rows,
            cells: vec![GroundClass::OffRoad as u8; cols * rows],
            texture: texture_tile(),
        };
        let outline = |l: &Lanelet| -> Vec<Vec2> { l.left.iter().chain(l.right.iter().rev()).copied().collect() };
        // Roads after walkways: where they overlap, the road wins.
        for l in map.lanelets.values().filter(|l| is_walkway(l)) {
            raster.fill_polygon(&outline(l), GroundClass::Pavement);
        }
        for l in map.lanelets.values().filter(|l| !is_walkway(l)) {
            raster.fill_polygon(&outline(l), GroundClass::Road);
        }
        let bounds = classify_bounds(map);
        let half_line = 0.5 * params.line_width_m;
        for b in bounds
            .iter()
            .filter(|b| matches!(b.kind, BoundKind::Kerb | BoundKind::KerbAndEdgeLine))
        {
            let half_kerb = 0.5 * params.kerb_width_m;
            let centre = offset_polyline(&b.points, b.outward * half_kerb);
            raster.stroke(&centre, half_kerb, None, GroundClass::Kerb, true);
        }
        let dash = (params.dash_length_m, params.dash_gap_m);
        for b in &bounds {
            match b.kind {
                BoundKind::Dashed => raster.stroke(&b.points, half_line, Some(dash), GroundClass::Marking, false),
                BoundKind::Solid => raster.stroke(&b.points, half_line, None, GroundClass::Marking, false),
                BoundKind::KerbAndEdgeLine => {
                    let inset = -b.outward * (params.edge_line_inset_m + half_line);
                    let line = offset_polyline(&b.points, inset);
                    raster.stroke(&line, half_line, None, GroundClass::Marking, false);
                }
                BoundKind::Kerb => {}
            }
        }
        Ok(raster)
    }

    /// Cell size, metres.
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Raster size, cells (columns along world x, rows along world y).
    pub fn size_cells(&self) -> (usize, usize) {
        (self.cols, self.rows)
    }

    /// The class at a world position; off-road outside the raster.
    pub fn class_at(&self, p: Vec2) -> GroundClass {
        let cx = (p.x - self.origin.x) / self.resolution_m;
        let cy = (p.y - self.origin.y) / self.resolution_m;
        if cx >= 0.0 && cy >= 0.0 && cx < self.cols as f64 && cy < self.rows as f64 {
            GroundClass::ALL[self.cells[cy as usize * self.cols + cx as usize] as usize]
        } else {
            GroundClass::OffRoad
        }
    }

    /// Cell centre coordinate of column/row `i` along one axis.
    fn centre(&self, origin: f64, i: usize) -> f64 {
        origin + (i as f64 + 0.5) * self.resolution_m
    }

    /// Cell index range whose centres lie in `[lo, hi]` along one axis.
    fn index_range(&self, origin: f64, lo: f64, hi: f64, n: usize) -> std::ops::Range<usize> {
        let first = ((lo - origin) / self.resolution_m - 0.5).ceil().max(0.0);
        let last = ((hi - origin) / self.resolution_m - 0.5).floor().min(n as f64 - 1.0);
        if last < first {
            0..0
        } else {
            first as usize..last as usize + 1
        }
    }

    /// Sets every cell whose centre is inside `poly` (even-odd rule), row by row.
    fn fill_polygon(&mut self, poly: &[Vec2], class: GroundClass) {
        if poly.len() < 3 {
            return;
        }
        let (ymin, ymax) = poly
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.y), b.max(p.y)));
        let mut xs = Vec::new();
        for row in self.index_range(self.origin.y, ymin, ymax, self.rows) {
            let y = self.centre(self.origin.y, row);
            xs.clear();
            for (i, a) in poly.iter().enumerate() {
                let b = poly[(i + 1) % poly.len()];
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                for col in self.index_range(self.origin.x, pair[0], pair[1], self.cols) {
                    self.cells[row * self.cols + col] = class as u8;
                }
            }
        }
    }

    /// Sets every cell whose centre lies within `radius` of the polyline,
    /// only on the dashes if `dash` (length, gap) is given (measured along the
    /// polyline from its start), never over road if `keep_road`.
    fn stroke(&mut self, points: &[Vec2], radius: f64, dash: Option<(f64, f64)>, class: GroundClass, keep_road: bool) {
        let mut s0 = 0.0;
        for seg in points.windows(2) {
            let (a, b) = (seg[0], seg[1]);
            let d = b.minus(a);
            let len2 = d.dot(d);
            let len = len2.sqrt();
            let rows = self.index_range(self.origin.y, a.y.min(b.y) - radius, a.y.max(b.y) + radius, self.rows);
            let cols = self.index_range(self.origin.x, a.x.min(b.x) - radius, a.x.max(b.x) + radius, self.cols);
            for row in rows {
                let y = self.centre(self.origin.y, row);
                for col in cols.clone() {
                    let p = Vec2::new(self.centre(self.origin.x, col), y);
                    let t = if len2 > 0.0 {
                        (p.minus(a).dot(d) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    if p.dist(a.plus(d.scale(t))) > radius {
                        continue;
                    }
                    if let Some((on, off)) = dash {
                        if (s0 + t * len).rem_euclid(on + off) >= on {
                            continue;
                        }
                    }
                    let cell = &mut self.cells[row * self.cols + col];
                    if !(keep_road && *cell == GroundClass::Road as u8) {
                        *cell = class as u8;
                    }
                }
            }
            s0 += len;
        }
    }
}

// ---------------------------------------------------------------------------
// Look: colours, light, fog
// ---------------------------------------------------------------------------

type Rgb = [u8; 3];

/// Base colour and texture amplitude (± fraction of the base) per ground class.
const GROUND_LOOK: [(Rgb, f64); 5] = [
    ([74, 112, 52], 0.20),   // off-road: grass
    ([150, 146, 138], 0.08), // pavement
    ([84, 86, 90], 0.10),    // asphalt
    ([165, 165, 160], 0.05), // kerb
    ([232, 232, 226], 0.03), // white paint
];
/// Sky colour at the horizon and the colour distant ground fades into.
const HAZE: Rgb = [196, 206, 216];
/// Sky colour overhead.
const ZENITH: Rgb = [92, 140, 205];
/// Elevation at which the sky reaches the zenith colour, degrees.
const SKY_GRADIENT_DEG: f64 = 35.0;
/// Ground beyond this distance from the camera is haze, metres.
const MAX_GROUND_RANGE_M: f64 = 300.0;
/// Fog distance of the squared-exponential fog (1 − e^−(d/L)²), metres:
/// 2 % at 20 m, 10 % at 50 m, 36 % at 100 m; scaled to 100 % at
/// [`MAX_GROUND_RANGE_M`] so the ground meets the horizon without a seam.
const FOG_DISTANCE_M: f64 = 150.0;
/// Fog weights are in 1/256.
const FOG_ONE: u16 = 256;
/// Ground length a pixel may cover along its column before it gets 2 sample
/// rays (4 beyond twice this), metres. Near the horizon one row spans metres
/// of road; one sample per pixel there turns curves into staircases and makes
/// dashes flicker (which also costs video bitrate).
const SUPERSAMPLE_FOOTPRINT_M: f64 = 0.5;
/// Most sample rays per pixel.
const MAX_SAMPLES: usize = 4;
/// Near clipping plane, metres in front of the lens.
const NEAR_PLANE_M: f64 = 0.05;
/// Direction towards the sun in the map frame (azimuth 225°, elevation 45°).
const SUN_AZIMUTH_DEG: f64 = 225.0;
/// Elevation of the sun, degrees.
const SUN_ELEVATION_DEG: f64 = 45.0;
/// Brightness of a face turned away from the sun (sky light), fraction.
const AMBIENT: f64 = 0.55;
/// Brightness added by the sun on a face facing it, fraction.
const DIFFUSE: f64 = 0.45;
/// Brightness kept under an object's contact shadow, in 1/256.
const SHADOW_KEEP: u16 = 150;
/// Contact shadow size relative to the footprint.
const SHADOW_SCALE: f64 = 1.15;
/// Sides of the prisms that stand for discs (pedestrians, cones).
const DISC_SIDES: usize = 12;

/// A vertical slice of an object: a prism (or frustum) over the footprint
/// scaled by `scale_bottom` at `z_bottom` and `scale_top` at `z_top`.
struct Part {
    /// Bottom height, fraction of the object's height.
    z_bottom: f64,
    /// Top height, fraction of the object's height.
    z_top: f64,
    /// Footprint scale (along, across the heading) at the bottom.
    scale_bottom: [f64; 2],
    /// Footprint scale at the top.
    scale_top: [f64; 2],
    /// Surface colour.
    colour: Rgb,
}

const fn part(z: [f64; 2], scale_bottom: [f64; 2], scale_top: [f64; 2], colour: Rgb) -> Part {
    Part {
        z_bottom: z[0],
        z_top: z[1],
        scale_bottom,
        scale_top,
        colour,
    }
}

const FULL: [f64; 2] = [1.0, 1.0];
/// Pedestrians: red legs, orange-red torso, skin-coloured head.
const PEDESTRIAN_LEGS: Rgb = [160, 40, 30];
const PEDESTRIAN_TORSO: Rgb = [228, 78, 36];
const PEDESTRIAN: [Part; 3] = [
    part([0.0, 0.47], [0.7, 0.7], [0.7, 0.7], PEDESTRIAN_LEGS),
    part([0.47, 0.85], FULL, FULL, PEDESTRIAN_TORSO),
    part([0.87, 1.0], [0.45, 0.45], [0.45, 0.45], [215, 170, 140]),
];
/// Cyclists: a blue bicycle and rider.
const CYCLIST: [Part; 2] = [
    part([0.0, 0.5], [1.0, 0.5], [1.0, 0.5], [30, 70, 170]),
    part([0.5, 1.0], [0.35, 0.9], [0.35, 0.9], [50, 110, 225]),
];
/// Parked cars: dark body, darker glass cabin with sloped windows.
const CAR: [Part; 2] = [
    part([0.0, 0.5], FULL, FULL, [48, 52, 60]),
    part([0.5, 1.0], [0.85, 0.95], [0.55, 0.85], [28, 34, 44]),
];
const BARRIER_RED: Rgb = [200, 35, 35];
const BARRIER_WHITE: Rgb = [235, 235, 235];
/// Barriers: red and white bands.
const BARRIER: [Part; 4] = [
    part([0.0, 0.25], FULL, FULL, BARRIER_RED),
    part([0.25, 0.5], FULL, FULL, BARRIER_WHITE),
    part([0.5, 0.75], FULL, FULL, BARRIER_RED),
    part([0.75, 1.0], FULL, FULL, BARRIER_WHITE),
];
const CONE_ORANGE: Rgb = [245, 105, 20];
/// Cones: an orange frustum (top radius 20 % of the base) with a white band.
const CONE: [Part; 3] = [
    part([0.0, 0.45], FULL, [0.64, 0.64], CONE_ORANGE),
    part([0.45, 0.7], [0.64, 0.64], [0.44, 0.44], [240, 240, 240]),
    part([0.7, 1.0], [0.44, 0.44], [0.2, 0.2], CONE_ORANGE),
];
/// Walls: concrete.
const WALL: [Part; 1] = [part([0.0, 1.0], FULL, FULL, [160, 155, 148])];

fn parts_of(class: ActorClass) -> &'static [Part] {
    match class {
        ActorClass::Pedestrian => &PEDESTRIAN,
        ActorClass::Cyclist => &CYCLIST,
        ActorClass::Car => &CAR,
        ActorClass::Barrier => &BARRIER,
        ActorClass::Cone => &CONE,
        // The simulator places no unclassed actors; drawn as a block.
        ActorClass::Wall | ActorClass::Unknown => &WALL,
    }
}

/// Fog weight at `distance_m` from the camera, in 1/256.
fn fog_weight(distance_m: f64) -> u16 {
    let f = |d: f64| 1.0 - (-(d / FOG_DISTANCE_M).powi(2)).exp();
    let w = (f(distance_m) / f(MAX_GROUND_RANGE_M)).clamp(0.0, 1.0);
    (w * f64::from(FOG_ONE)).round() as u16
}

fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    std::array::from_fn(|k| (f64::from(a[k]) * (1.0 - t) + f64::from(b[k]) * t).round() as u8)
}

/// A surface colour lit by `brightness` and faded by fog weight `fog` (1/256).
fn lit(colour: Rgb, brightness: f64, fog: u16) -> Rgb {
    let t = f64::from(fog) / f64::from(FOG_ONE);
    std::array::from_fn(|k| {
        let c = (f64::from(colour[k]) * brightness).min(255.0);
        (c * (1.0 - t) + f64::from(HAZE[k]) * t).round() as u8
    })
}

// ---------------------------------------------------------------------------
// Renderer
// ---------------------------------------------------------------------------

/// Where one sample ray of a pixel meets the ground, in the vehicle frame.
#[derive(Debug, Clone, Copy)]
struct GroundSample {
    x_m: f32,
    y_m: f32,
    /// Fog weight in 1/256.
    fog: u16,
}

/// The ground samples of one pixel: the next `hits` of the renderer's
/// `samples` (stored pixel after pixel), out of `total` sample rays (the
/// others miss the ground and show the pixel's background colour).
#[derive(Debug, Clone, Copy)]
struct PixelSamples {
    hits: u8,
    total: u8,
}

type V3 = [f64; 3];

fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// How a polygon is painted.
#[derive(Debug, Clone, Copy)]
enum Paint {
    Solid(Rgb),
    /// Multiply what is there by the factor (1/256).
    Darken(u16),
}

/// Per-frame scratch for polygon drawing (no allocation per face).
#[derive(Default)]
struct Scratch {
    camera: Vec<V3>,
    clipped: Vec<V3>,
    pixels: Vec<[f64; 2]>,
    bottom: Vec<V3>,
    top: Vec<V3>,
}

/// A synthetic camera: ground from a [`GroundRaster`], objects as shaded
/// prisms, packed RGB24 out.
#[derive(Debug, Clone)]
pub struct CameraRenderer {
    params: CameraParams,
    width: usize,
    height: usize,
    reserved_rows: usize,
    focal_px: f64,
    /// Lens position in the vehicle frame, metres.
    mount: V3,
    /// Optical axis, image right and image up in the vehicle frame (unit vectors).
    forward: V3,
    right: V3,
    up: V3,
    pixels: Vec<PixelSamples>,
    samples: Vec<GroundSample>,
    /// Sky or haze colour seen by the pixel's rays that miss the ground.
    background: Vec<Rgb>,
    /// Ground colour per `class << 5 | shade`.
    palette: Vec<Rgb>,
}

impl CameraRenderer {
    /// Checks the parameters and precomputes the ground ray of every pixel.
    pub fn new(params: &CameraParams) -> Result<Self, CameraError> {
        params.validate()?;
        let (width, height) = (params.width_px as usize, params.height_px as usize);
        let focal_px = 0.5 * width as f64 / (0.5 * params.hfov_deg.to_radians()).tan();
        let (sy, cy) = params.yaw_deg.to_radians().sin_cos();
        let (sp, cp) = params.pitch_deg.to_radians().sin_cos();
        let forward = [cp * cy, cp * sy, -sp];
        let right = [sy, -cy, 0.0];
        let up = cross(right, forward);
        let mount = [params.x_m, params.y_m, params.z_m];

        // The ray through image point (u, v) (pixels, y down) and where it
        // meets the ground within range: (x, y, distance) in metres.
        let ray = |u: f64, v: f64| -> V3 {
            let (a, b) = (
                (u - 0.5 * width as f64) / focal_px,
                (v - 0.5 * height as f64) / focal_px,
            );
            std::array::from_fn(|k| forward[k] + a * right[k] - b * up[k])
        };
        let ground = |d: V3| -> Option<(f64, f64, f64)> {
            let t = -mount[2] / d[2];
            let distance = t * dot(d, d).sqrt();
            (d[2] < 0.0 && distance <= MAX_GROUND_RANGE_M).then(|| (mount[0] + t * d[0], mount[1] + t * d[1], distance))
        };
        let mut pixels = Vec::with_capacity(width * height);
        let mut samples = Vec::with_capacity(width * height);
        let mut background = Vec::with_capacity(width * height);
        for j in 0..height {
            for i in 0..width {
                let u = i as f64 + 0.5;
                let centre = ray(u, j as f64 + 0.5);
                let elevation_deg = (centre[2] / dot(centre, centre).sqrt()).asin().to_degrees().max(0.0);
                let t = (elevation_deg / SKY_GRADIENT_DEG).min(1.0).sqrt();
                background.push(if ground(centre).is_some() {
                    HAZE
                } else {
                    mix(HAZE, ZENITH, t)
                });
                // Ground length the pixel covers along its column.
                let footprint_m = match (ground(ray(u, j as f64)), ground(ray(u, j as f64 + 1.0))) {
                    (Some(a), Some(b)) => (a.0 - b.0).hypot(a.1 - b.1),
                    _ => f64::INFINITY,
                };
                let total = if footprint_m > 2.0 * SUPERSAMPLE_FOOTPRINT_M {
                    MAX_SAMPLES
                } else if footprint_m > SUPERSAMPLE_FOOTPRINT_M {
                    2
                } else {
                    1
                };
                let before = samples.len();
                for s in 0..total {
                    let v = j as f64 + (s as f64 + 0.5) / total as f64;
                    if let Some((x, y, distance)) = ground(ray(u, v)) {
                        samples.push(GroundSample {
                            x_m: x as f32,
                            y_m: y as f32,
                            fog: fog_weight(distance),
                        });
                    }
                }
                pixels.push(PixelSamples {
                    hits: (samples.len() - before) as u8,
                    total: total as u8,
                });
            }
        }

        let mut palette = vec![[0u8; 3]; 256];
        for (class, (base, amplitude)) in GROUND_LOOK.iter().enumerate() {
            for shade in 0..TEXTURE_LEVELS {
                let v = f64::from(shade) / f64::from(TEXTURE_LEVELS - 1) * 2.0 - 1.0;
                palette[class << 5 | shade as usize] = lit(*base, 1.0 + amplitude * v, 0);
            }
        }
        Ok(Self {
            params: params.clone(),
            width,
            height,
            reserved_rows: params.reserved_top_rows() as usize,
            focal_px,
            mount,
            forward,
            right,
            up,
            pixels,
            samples,
            background,
            palette,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &CameraParams {
        &self.params
    }

    /// Bytes of one frame (`width × height × 3`).
    pub fn frame_len(&self) -> usize {
        self.width * self.height * 3
    }

    /// Renders one frame as packed RGB24 into `out` (exactly
    /// [`frame_len`](Self::frame_len) bytes): the ground seen from `ego` (the
    /// rear-axle pose in the map frame) and `objects` on it.
    pub fn render(
        &self,
        raster: &GroundRaster,
        ego: Pose2,
        objects: &[ObjectTruth],
        out: &mut [u8],
    ) -> Result<(), CameraError> {
        if out.len() != self.frame_len() {
            return Err(CameraError::BufferSize {
                expected: self.frame_len(),
                got: out.len(),
            });
        }
        self.render_ground(raster, ego, out);
        self.render_objects(ego, objects, out);
        Ok(())
    }

    fn render_ground(&self, raster: &GroundRaster, ego: Pose2, out: &mut [u8]) {
        // Vehicle frame → raster cell coordinates: (R(yaw)·p + ego − origin) / resolution.
        // f32 is ample: 2^24 cells of 5 cm is 800 km.
        let inv = 1.0 / raster.resolution_m;
        let (s, c) = ego.yaw.sin_cos();
        let (a00, a01, a10, a11) = ((c * inv) as f32, (-s * inv) as f32, (s * inv) as f32, (c * inv) as f32);
        let b0 = ((ego.p.x - raster.origin.x) * inv) as f32;
        let b1 = ((ego.p.y - raster.origin.y) * inv) as f32;
        let (cols, rows) = (raster.cols as f32, raster.rows as f32);
        let mask = TEXTURE_TILE_CELLS as i32 - 1;
        let shift = TEXTURE_TILE_CELLS.trailing_zeros();
        let haze = HAZE.map(u32::from);
        let colour = |s: &GroundSample| -> [u32; 3] {
            let cx = a00 * s.x_m + a01 * s.y_m + b0;
            let cy = a10 * s.x_m + a11 * s.y_m + b1;
            // Truncation, not floor: negative coordinates are outside anyway,
            // and the texture only needs to be continuous, not exact, there.
            let (ix, iy) = (cx as i32, cy as i32);
            let class = if cx >= 0.0 && cy >= 0.0 && cx < cols && cy < rows {
                raster.cells[iy as usize * raster.cols + ix as usize]
            } else {
                GroundClass::OffRoad as u8
            };
            let shade = raster.texture[(((iy & mask) as usize) << shift) | (ix & mask) as usize];
            let base = self.palette[usize::from(class) << 5 | usize::from(shade)];
            let w = u32::from(s.fog);
            let k = u32::from(FOG_ONE) - w;
            std::array::from_fn(|ch| (u32::from(base[ch]) * k + haze[ch] * w) >> 8)
        };
        // Samples are stored pixel after pixel: walk them alongside the pixels.
        let mut samples = self.samples.iter();
        for ((px, p), bg) in out.chunks_exact_mut(3).zip(&self.pixels).zip(&self.background) {
            if p.total == 1 {
                match (p.hits == 1).then(|| samples.next()).flatten() {
                    Some(s) => {
                        let c = colour(s);
                        px.copy_from_slice(&[c[0] as u8, c[1] as u8, c[2] as u8]);
                    }
                    None => px.copy_from_slice(bg),
                }
                continue;
            }
            let misses = u32::from(p.total - p.hits);
            let mut sum: [u32; 3] = std::array::from_fn(|ch| u32::from(bg[ch]) * misses);
            for s in samples.by_ref().take(usize::from(p.hits)) {
                let c = colour(s);
                for ch in 0..3 {
                    sum[ch] += c[ch];
                }
            }
            let total = u32::from(p.total);
            px.copy_from_slice(&[(sum[0] / total) as u8, (sum[1] / total) as u8, (sum[2] / total) as u8]);
        }
    }

    fn render_objects(&self, ego: Pose2, objects: &[ObjectTruth], out: &mut [u8]) {
        let (s, c) = ego.yaw.sin_cos();
        let to_vehicle = |p: Vec2| {
            let d = p.minus(ego.p);
            Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
        };
        let (se, ce) = SUN_ELEVATION_DEG.to_radians().sin_cos();
        let sun_azimuth = SUN_AZIMUTH_DEG.to_radians() - ego.yaw;
        let sun = [ce * sun_azimuth.cos(), ce * sun_azimuth.sin(), se];

        // Far to near; ties by id so the order never depends on the input order.
        let mut order: Vec<(f64, u32, usize)> = objects
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let q = to_vehicle(o.pose.p);
                ((q.x - self.mount[0]).hypot(q.y - self.mount[1]), o.id, k)
            })
            .collect();
        order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));

        let mut scratch = Scratch::default();
        for (distance, _, k) in order {
            let o = &objects[k];
            let reach = o.footprint.bounding_radius_m();
            if !(distance.is_finite() && o.height_m.is_finite() && o.height_m > 0.0)
                || distance - reach > MAX_GROUND_RANGE_M
            {
                continue;
            }
            let centre = to_vehicle(o.pose.p);
            let rel = sub([centre.x, centre.y, 0.5 * o.height_m], self.mount);
            // Wholly behind the lens: nothing to clip, skip.
            if dot(rel, self.forward) < -(reach + o.height_m) {
                continue;
            }
            let yaw = o.pose.yaw - ego.yaw;
            let outline = footprint_outline(&o.footprint);
            let place = |local: Vec2, scale: [f64; 2], z: f64| -> V3 {
                let (sy, cy) = yaw.sin_cos();
                let (x, y) = (local.x * scale[0], local.y * scale[1]);
                [centre.x + cy * x - sy * y, centre.y + sy * x + cy * y, z]
            };
            scratch.bottom.clear();
            scratch
                .bottom
                .extend(outline.iter().map(|p| place(*p, [SHADOW_SCALE; 2], 0.0)));
            let shadow = std::mem::take(&mut scratch.bottom);
            self.draw_polygon(&shadow, Paint::Darken(SHADOW_KEEP), out, &mut scratch);
            scratch.bottom = shadow;

            // Stacked parts, farthest in height from the lens first: a part
            // nearer the lens's height can hide one beyond it, never the reverse.
            let parts = parts_of(o.class);
            let mut part_order: Vec<(f64, usize)> = parts
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    let (z0, z1) = (p.z_bottom * o.height_m, p.z_top * o.height_m);
                    let gap = (z0 - self.mount[2]).max(self.mount[2] - z1).max(0.0);
                    (gap, i)
                })
                .collect();
            part_order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
            for (_, i) in part_order {
                let p = &parts[i];
                self.draw_part(p, o.height_m, &outline, &place, sun, out, &mut scratch);
            }
        }
    }

    /// Draws the faces of one prism or frustum that face the lens (a convex
    /// solid: they never overlap, so their order does not matter).
    #[allow(clippy::too_many_arguments)]
    fn draw_part(
        &self,
        p: &Part,
        height_m: f64,
        outline: &[Vec2],
        place: &dyn Fn(Vec2, [f64; 2], f64) -> V3,
        sun: V3,
        out: &mut [u8],
        sc: &mut Scratch,
    ) {
        let (z0, z1) = (p.z_bottom * height_m, p.z_top * height_m);
        let mut bottom = std::mem::take(&mut sc.bottom);
        let mut top = std::mem::take(&mut sc.top);
        bottom.clear();
        top.clear();
        bottom.extend(outline.iter().map(|q| place(*q, p.scale_bottom, z0)));
        top.extend(outline.iter().map(|q| place(*q, p.scale_top, z1)));
        let n = outline.len();
        let mut face = Vec::with_capacity(n.max(4));
        let draw = |this: &Self, face: &[V3], normal: V3, out: &mut [u8], sc: &mut Scratch| {
            let len = dot(normal, normal).sqrt();
            if len < 1e-12 {
                return;
            }
            let centroid: V3 = std::array::from_fn(|k| face.iter().map(|v| v[k]).sum::<f64>() / face.len() as f64);
            let to_lens = sub(this.mount, centroid);
            if dot(normal, to_lens) <= 0.0 {
                return; // back face
            }
            let brightness = AMBIENT + DIFFUSE * (dot(normal, sun) / len).max(0.0);
            let fog = fog_weight(dot(to_lens, to_lens).sqrt());
            this.draw_polygon(face, Paint::Solid(lit(p.colour, brightness, fog)), out, sc);
        };
        for i in 0..n {
            let j = (i + 1) % n;
            face.clear();
            face.extend([bottom[i], bottom[j], top[j], top[i]]);
            // Outline counter-clockwise: (along the edge) × (up the side) points out.
            let normal = cross(sub(bottom[j], bottom[i]), sub(top[i], bottom[i]));
            draw(self, &face, normal, out, sc);
        }
        if self.mount[2] > z1 {
            draw(self, &top, [0.0, 0.0, 1.0], out, sc);
        }
        if z0 > 0.0 && self.mount[2] < z0 {
            draw(self, &bottom, [0.0, 0.0, -1.0], out, sc);
        }
        sc.bottom = bottom;
        sc.top = top;
    }

    /// Projects a convex polygon given in the vehicle frame, clipped at the
    /// near plane, and paints the pixels whose centres it covers.
    fn draw_polygon(&self, poly: &[V3], paint: Paint, out: &mut [u8], sc: &mut Scratch) {
        sc.camera.clear();
        sc.camera.extend(poly.iter().map(|p| {
            let r = sub(*p, self.mount);
            [dot(r, self.forward), dot(r, self.right), dot(r, self.up)]
        }));
        // Sutherland–Hodgman against depth ≥ NEAR_PLANE_M.
        sc.clipped.clear();
        for (i, a) in sc.camera.iter().enumerate() {
            let b = sc.camera[(i + 1) % sc.camera.len()];
            let (a_in, b_in) = (a[0] >= NEAR_PLANE_M, b[0] >= NEAR_PLANE_M);
            if a_in {
                sc.clipped.push(*a);
            }
            if a_in != b_in {
                let t = (NEAR_PLANE_M - a[0]) / (b[0] - a[0]);
                sc.clipped.push(std::array::from_fn(|k| a[k] + t * (b[k] - a[k])));
            }
        }
        if sc.clipped.len() < 3 {
            return;
        }
        let (cx, cy) = (0.5 * self.width as f64, 0.5 * self.height as f64);
        sc.pixels.clear();
        sc.pixels.extend(
            sc.clipped
                .iter()
                .map(|q| [cx + self.focal_px * q[1] / q[0], cy - self.focal_px * q[2] / q[0]]),
        );
        self.fill_convex(&sc.pixels, paint, out);
    }

    /// Paints the pixels whose centres lie inside a convex polygon (pixel
    /// coordinates, y down), below the reserved rows.
    fn fill_convex(&self, pts: &[[f64; 2]], paint: Paint, out: &mut [u8]) {
        let (vmin, vmax) = pts.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p[1]), b.max(p[1]))
        });
        let first = (vmin - 0.5).ceil().max(self.reserved_rows as f64);
        let last = (vmax - 0.5).floor().min(self.height as f64 - 1.0);
        if first.is_nan() || last.is_nan() || first > last {
            return;
        }
        for j in first as usize..=last as usize {
            let y = j as f64 + 0.5;
            let (mut xl, mut xr) = (f64::INFINITY, f64::NEG_INFINITY);
            for (k, a) in pts.iter().enumerate() {
                let b = pts[(k + 1) % pts.len()];
                if (a[1] <= y) != (b[1] <= y) {
                    let x = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                    xl = xl.min(x);
                    xr = xr.max(x);
                }
            }
            // Pixel centres in [xl, xr).
            let i0 = (xl - 0.5).ceil().max(0.0);
            let i1 = ((xr - 0.5).ceil() - 1.0).min(self.width as f64 - 1.0);
            if i0.is_nan() || i1.is_nan() || i0 > i1 {
                continue;
            }
            let row = &mut out[3 * (j * self.width + i0 as usize)..3 * (j * self.width + i1 as usize + 1)];
            match paint {
                Paint::Solid(rgb) => {
                    for px in row.chunks_exact_mut(3) {
                        px.copy_from_slice(&rgb);
                    }
                }
                Paint::Darken(keep) => {
                    for v in row.iter_mut() {
                        *v = ((u32::from(*v) * u32::from(keep)) >> 8) as u8;
                    }
                }
            }
        }
    }
}

/// The footprint's outline in its own frame (x along the heading),
/// counter-clockwise.
fn footprint_outline(f: &Footprint) -> Vec<Vec2> {
    match *f {
        Footprint::Box {
            half_length_m: l,
            half_width_m: w,
        } => vec![Vec2::new(l, -w), Vec2::new(l, w), Vec2::new(-l, w), Vec2::new(-l, -w)],
        Footprint::Disc { radius_m } => (0..DISC_SIDES)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / DISC_SIDES as f64;
                Vec2::new(radius_m * a.cos(), radius_m * a.sin())
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn map(name: &str) -> LaneletMap {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../config/maps")
            .join(name);
        LaneletMap::load(&path, None).unwrap()
    }

    fn track_raster() -> GroundRaster {
        GroundRaster::from_map(&map("tandem_test_track.osm"), &GroundRasterParams::default()).unwrap()
    }

    /// Ego on the test track's first straight (lane centre y = 0, heading +x).
    const EGO: Pose2 = Pose2 {
        p: Vec2::new(5.0, 0.0),
        yaw: 0.0,
    };

    fn render(cam: &CameraParams, raster: &GroundRaster, ego: Pose2, objects: &[ObjectTruth]) -> Vec<u8> {
        let r = CameraRenderer::new(cam).unwrap();
        let mut out = vec![0; r.frame_len()];
        r.render(raster, ego, objects, &mut out).unwrap();
        out
    }

    fn pixel(img: &[u8], cam: &CameraParams, i: usize, j: usize) -> Rgb {
        let k = 3 * (j * cam.width_px as usize + i);
        [img[k], img[k + 1], img[k + 2]]
    }

    fn is_pedestrian_colour(p: Rgb) -> bool {
        let [r, g, b] = p.map(u32::from);
        r > 70 && r > 2 * g && r > 2 * b
    }

    fn is_white(p: Rgb) -> bool {
        p.iter().all(|c| *c >= 200)
    }

    /// A pedestrian `ahead_m` in front of the front camera's lens, on the ego's centre line.
    fn pedestrian_ahead(ahead_m: f64) -> ObjectTruth {
        ObjectTruth {
            id: 7,
            class: ActorClass::Pedestrian,
            pose: Pose2 {
                p: Vec2::new(EGO.p.x + RIG_X_M + ahead_m, EGO.p.y),
                yaw: 0.0,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Disc { radius_m: 0.3 },
            height_m: 1.75,
            uncertainty: None,
        }
    }

    #[test]
    fn camera_raster_classes_follow_the_track_topology() {
        let r = track_raster();
        // One 3.5 m lane between y = −1.75 and y = 1.75, nothing beside it:
        // both bounds are free edges, kerb outside, edge line inside.
        assert_eq!(r.class_at(Vec2::new(10.0, 0.0)), GroundClass::Road);
        let line_offset = 0.15 + 0.06;
        assert_eq!(r.class_at(Vec2::new(10.0, 1.75 - line_offset)), GroundClass::Marking);
        assert_eq!(r.class_at(Vec2::new(10.0, -1.75 + line_offset)), GroundClass::Marking);
        assert_eq!(r.class_at(Vec2::new(10.0, 1.75 + 0.15)), GroundClass::Kerb);
        assert_eq!(r.class_at(Vec2::new(10.0, -1.75 - 0.15)), GroundClass::Kerb);
        assert_eq!(r.class_at(Vec2::new(10.0, 5.0)), GroundClass::OffRoad);
        assert_eq!(
            r.class_at(Vec2::new(-1e4, 0.0)),
            GroundClass::OffRoad,
            "outside the raster"
        );
    }

    #[test]
    fn camera_raster_paints_dashed_lanes_solid_centre_lines_and_kerbs_at_walkways() {
        // Town: two opposing lanes sharing a centre line, walkways beside.
        let m = map("tandem_town.osm");
        let r = GroundRaster::from_map(&m, &GroundRasterParams::default()).unwrap();
        let lanes = classify_bounds(&m);
        assert!(lanes.iter().any(|b| b.kind == BoundKind::Solid));
        assert!(lanes.iter().any(|b| b.kind == BoundKind::Kerb));
        assert!(!lanes.iter().any(|b| b.kind == BoundKind::KerbAndEdgeLine));
        let centre = &m.lanelets[&2001].left;
        let mid = centre[0].plus(centre[1]).scale(0.5);
        assert_eq!(r.class_at(mid), GroundClass::Marking);

        // Two lanes in one direction: the shared bound is dashed.
        let osm = r#"<osm>
          <node id="1"><tag k="local_x" v="0"/><tag k="local_y" v="3.5"/></node>
          <node id="2"><tag k="local_x" v="30"/><tag k="local_y" v="3.5"/></node>
          <node id="4"><tag k="local_x" v="0"/><tag k="local_y" v="0"/></node>
          <node id="5"><tag k="local_x" v="30"/><tag k="local_y" v="0"/></node>
          <node id="7"><tag k="local_x" v="0"/><tag k="local_y" v="-3.5"/></node>
          <node id="8"><tag k="local_x" v="30"/><tag k="local_y" v="-3.5"/></node>
          <way id="10"><nd ref="1"/><nd ref="2"/></way>
          <way id="11"><nd ref="4"/><nd ref="5"/></way>
          <way id="12"><nd ref="7"/><nd ref="8"/></way>
          <relation id="100"><member type="way" ref="11" role="left"/><member type="way" ref="12" role="right"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
          <relation id="200"><member type="way" ref="10" role="left"/><member type="way" ref="11" role="right"/><tag k="type" v="lanelet"/><tag k="subtype" v="road"/></relation>
        </osm>"#;
        let m = LaneletMap::parse(osm, Path::new("two_lanes.osm"), None).unwrap();
        let r = GroundRaster::from_map(&m, &GroundRasterParams::default()).unwrap();
        assert_eq!(r.class_at(Vec2::new(1.5, 0.0)), GroundClass::Marking, "on a dash");
        assert_eq!(r.class_at(Vec2::new(6.0, 0.0)), GroundClass::Road, "in a gap");
        assert_eq!(r.class_at(Vec2::new(10.5, 0.0)), GroundClass::Marking, "next dash");
    }

    #[test]
    fn camera_render_is_deterministic() {
        let raster = track_raster();
        let objects = [pedestrian_ahead(8.0)];
        for cam in CameraParams::default_rig() {
            let a = render(&cam, &raster, EGO, &objects);
            let b = render(&cam, &raster, EGO, &objects);
            assert!(a == b, "{}: same inputs, same bytes", cam.name);
        }
    }

    #[test]
    fn camera_sees_a_pedestrian_ahead_and_not_when_facing_away() {
        let raster = track_raster();
        let objects = [pedestrian_ahead(8.0)];
        let front = CameraParams::front();
        let img = render(&front, &raster, EGO, &objects);
        let (w, h) = (front.width_px as usize, front.height_px as usize);
        let centre = pixel(&img, &front, w / 2, h / 2);
        assert!(is_pedestrian_colour(centre), "centre pixel {centre:?}");
        let empty = render(&front, &raster, EGO, &[]);
        assert!(!is_pedestrian_colour(pixel(&empty, &front, w / 2, h / 2)));

        let rear = CameraParams {
            name: "rear".into(),
            yaw_deg: 180.0,
            ..CameraParams::front()
        };
        for cam in [rear, CameraParams::front_left(), CameraParams::front_right()] {
            let with = render(&cam, &raster, EGO, &objects);
            let without = render(&cam, &raster, EGO, &[]);
            assert!(with == without, "{}: the pedestrian is out of view", cam.name);
            assert!(!with.chunks_exact(3).any(|p| is_pedestrian_colour([p[0], p[1], p[2]])));
        }
    }

    #[test]
    fn camera_shows_asphalt_ahead_and_a_lane_marking_below_the_horizon() {
        let raster = track_raster();
        let cam = CameraParams::front();
        let img = render(&cam, &raster, EGO, &[]);
        let (w, h) = (cam.width_px as usize, cam.height_px as usize);
        let [r, g, b] = pixel(&img, &cam, w / 2, h * 3 / 4).map(i32::from);
        let (base, amplitude) = GROUND_LOOK[GroundClass::Road as usize];
        assert!((r - g).abs() <= 8 && (g - b).abs() <= 10, "grey: {r} {g} {b}");
        let lo = (f64::from(base[0]) * (1.0 - amplitude)).floor() as i32 - 2;
        let hi = (f64::from(base[2]) * (1.0 + amplitude)).ceil() as i32 + 2;
        assert!((lo..=hi).contains(&r) && (lo..=hi).contains(&b), "asphalt: {r} {g} {b}");
        let white = (h / 2..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .filter(|&(i, j)| is_white(pixel(&img, &cam, i, j)))
            .count();
        assert!(white > 100, "{white} white pixels in the lower half");
        // Both edge lines: white on the left and on the right of the image.
        let bottom = h - 10;
        assert!((0..w / 2).any(|i| is_white(pixel(&img, &cam, i, bottom))));
        assert!((w / 2..w).any(|i| is_white(pixel(&img, &cam, i, bottom))));
    }

    #[test]
    fn camera_image_is_not_uniform_and_never_pure_yellow() {
        let raster = track_raster();
        let objects = [
            pedestrian_ahead(8.0),
            ObjectTruth {
                id: 8,
                class: ActorClass::Cone,
                pose: Pose2 {
                    p: Vec2::new(EGO.p.x + 12.0, 1.0),
                    yaw: 0.0,
                },
                velocity: Vec2::default(),
                footprint: Footprint::Disc { radius_m: 0.2 },
                height_m: 0.75,
                uncertainty: None,
            },
            ObjectTruth {
                id: 9,
                class: ActorClass::Car,
                pose: Pose2 {
                    p: Vec2::new(EGO.p.x + 20.0, -1.0),
                    yaw: 0.3,
                },
                velocity: Vec2::default(),
                footprint: Footprint::Box {
                    half_length_m: 2.25,
                    half_width_m: 0.9,
                },
                height_m: 1.5,
                uncertainty: None,
            },
        ];
        let mut colours = HashSet::new();
        for cam in CameraParams::default_rig() {
            let img = render(&cam, &raster, EGO, &objects);
            for p in img.chunks_exact(3) {
                assert_ne!(p, [255, 255, 0], "{}: pure yellow is the tower's overlay", cam.name);
                colours.insert([p[0], p[1], p[2]]);
            }
        }
        assert!(colours.len() > 200, "{} distinct colours", colours.len());
    }

    #[test]
    fn camera_leaves_the_timestamp_rows_to_the_sky() {
        // A tall wall right in front of the lens fills the frame except the reserved rows.
        let raster = track_raster();
        let wall = ObjectTruth {
            id: 1,
            class: ActorClass::Wall,
            pose: Pose2 {
                p: Vec2::new(EGO.p.x + RIG_X_M + 2.0, 0.0),
                yaw: 0.0,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Box {
                half_length_m: 0.2,
                half_width_m: 20.0,
            },
            height_m: 20.0,
            uncertainty: None,
        };
        let cam = CameraParams::front();
        let with = render(&cam, &raster, EGO, &[wall]);
        let without = render(&cam, &raster, EGO, &[]);
        let reserved = cam.reserved_top_rows() as usize * cam.width_px as usize * 3;
        assert_eq!(reserved, 32 * 640 * 3);
        assert!(with[..reserved] == without[..reserved]);
        assert!(with[reserved..] != without[reserved..]);
    }

    #[test]
    fn camera_clips_objects_at_the_near_plane() {
        // A car straddling the lens: parts behind it are clipped, no panic, something drawn.
        let raster = track_raster();
        let car = ObjectTruth {
            id: 1,
            class: ActorClass::Car,
            pose: Pose2 {
                p: Vec2::new(EGO.p.x + RIG_X_M, 0.0),
                yaw: 0.0,
            },
            velocity: Vec2::default(),
            footprint: Footprint::Box {
                half_length_m: 3.0,
                half_width_m: 1.0,
            },
            height_m: 1.5,
            uncertainty: None,
        };
        let cam = CameraParams::front();
        assert!(render(&cam, &raster, EGO, &[car]) != render(&cam, &raster, EGO, &[]));
    }

    #[test]
    fn camera_rejects_bad_params_and_wrong_buffers() {
        let ok = CameraParams::front();
        let bad = [
            CameraParams {
                width_px: 0,
                ..ok.clone()
            },
            CameraParams {
                height_px: 0,
                ..ok.clone()
            },
            CameraParams {
                hfov_deg: 1.0,
                ..ok.clone()
            },
            CameraParams {
                hfov_deg: 170.0,
                ..ok.clone()
            },
            CameraParams {
                hfov_deg: f64::NAN,
                ..ok.clone()
            },
            CameraParams { z_m: 0.0, ..ok.clone() },
            CameraParams {
                pitch_deg: 90.0,
                ..ok.clone()
            },
            CameraParams {
                x_m: f64::INFINITY,
                ..ok.clone()
            },
        ];
        for p in bad {
            assert!(CameraRenderer::new(&p).is_err(), "{p:?}");
        }
        assert!(matches!(
            CameraRenderer::new(&CameraParams {
                width_px: 0,
                ..ok.clone()
            }),
            Err(CameraError::ImageSize { .. })
        ));
        let r = CameraRenderer::new(&ok).unwrap();
        let raster = track_raster();
        let mut short = vec![0; r.frame_len() - 1];
        assert_eq!(
            r.render(&raster, EGO, &[], &mut short),
            Err(CameraError::BufferSize {
                expected: 640 * 360 * 3,
                got: 640 * 360 * 3 - 1
            })
        );
        let coarse = GroundRasterParams {
            resolution_m: 0.0,
            ..Default::default()
        };
        assert!(GroundRaster::from_map(&map("tandem_test_track.osm"), &coarse).is_err());
        let tiny = GroundRasterParams {
            max_cells: 1000,
            ..Default::default()
        };
        assert!(GroundRaster::from_map(&map("tandem_test_track.osm"), &tiny).is_err());
    }

    #[test]
    fn camera_params_deserialize_with_units_and_reject_unknown_fields() {
        let p: CameraParams = toml::from_str(
            r#"name = "front"
               x_m = 1.5
               y_m = 0.0
               z_m = 1.4
               yaw_deg = 0.0
               pitch_deg = 8.0
               hfov_deg = 75.0
               width_px = 640
               height_px = 360"#,
        )
        .unwrap();
        assert_eq!(p, CameraParams::front());
        assert!(toml::from_str::<CameraParams>("name = \"x\"\nfocal = 3").is_err());
    }

    /// Release timing: `cargo nextest run --release -p tandem-vehicle
    /// --run-ignored only --no-capture -E 'test(camera_render_timing)'`.
    #[test]
    #[ignore]
    fn camera_render_timing() {
        let raster = GroundRaster::from_map(&map("tandem_town.osm"), &GroundRasterParams::default()).unwrap();
        let objects: Vec<ObjectTruth> = (0..20)
            .map(|i| ObjectTruth {
                id: i,
                class: [
                    ActorClass::Pedestrian,
                    ActorClass::Car,
                    ActorClass::Cone,
                    ActorClass::Cyclist,
                ][i as usize % 4],
                pose: Pose2 {
                    p: Vec2::new(10.0 + 4.0 * f64::from(i), 2.0 * f64::from(i % 3) - 2.0),
                    yaw: 0.1 * f64::from(i),
                },
                velocity: Vec2::default(),
                footprint: if i % 2 == 0 {
                    Footprint::Disc { radius_m: 0.3 }
                } else {
                    Footprint::Box {
                        half_length_m: 2.2,
                        half_width_m: 0.9,
                    }
                },
                height_m: 1.6,
                uncertainty: None,
            })
            .collect();
        let cams: Vec<CameraRenderer> = CameraParams::default_rig()
            .iter()
            .map(|p| CameraRenderer::new(p).unwrap())
            .collect();
        let mut out = vec![0; cams[0].frame_len()];
        // The machine is shared: minimum and median wall time over batches,
        // and this thread's time on the CPU (Linux schedstat, nanoseconds).
        let cpu_ns = || -> Option<f64> {
            let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
            stat.split_whitespace().next()?.parse().ok()
        };
        let cpu_start = cpu_ns();
        let (batches, frames_per_batch) = (20, 10);
        let mut batch_ms: Vec<f64> = (0..batches)
            .map(|batch| {
                let start = std::time::Instant::now();
                for f in 0..frames_per_batch {
                    let ego = Pose2 {
                        p: Vec2::new(2.0 + 0.2 * f64::from(batch * frames_per_batch + f), -1.75),
                        yaw: 0.0,
                    };
                    for c in &cams {
                        c.render(&raster, ego, &objects, &mut out).unwrap();
                    }
                }
                start.elapsed().as_secs_f64() * 1e3 / (frames_per_batch as usize * cams.len()) as f64
            })
            .collect();
        let frames = (batches * frames_per_batch) as usize * cams.len();
        let cpu_ms = cpu_start
            .zip(cpu_ns())
            .map(|(a, b)| format!("{:.2}", (b - a) * 1e-6 / frames as f64));
        batch_ms.sort_by(f64::total_cmp);
        println!(
            "camera render: {:.2} ms min, {:.2} ms median wall, {} ms on the CPU per 640×360 frame with 20 objects",
            batch_ms[0],
            batch_ms[batch_ms.len() / 2],
            cpu_ms.unwrap_or_else(|| "?".into())
        );
    }
}
