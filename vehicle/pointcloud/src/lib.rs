//! Point clouds: the [`PointCloud`] every perception and localization stage
//! takes, and its file formats.
//!
//! - PCD v0.7 (ASCII, binary, binary_compressed) through the `pcd-rs` crate,
//!   read and written ([`pcd`]);
//! - KITTI Velodyne `.bin`: four little-endian `f32` per point (x, y, z,
//!   reflectance) ([`raw`]);
//! - nuScenes `.pcd.bin`: five `f32` per point (x, y, z, intensity, ring
//!   index) ([`raw`]).
//!
//! Points are kept as the file has them, non-returns (NaN, or the origin in
//! organised clouds) included, so an organised cloud keeps its rows; the
//! stages that need returns only call [`PointCloud::returns`].
pub mod pcd;
pub mod raw;

use std::path::Path;

/// One LiDAR return.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point {
    /// Position in the sensor frame (x forward, y left, z up), metres.
    pub x: f32,
    /// See `x`.
    pub y: f32,
    /// See `x`.
    pub z: f32,
    /// Return intensity or reflectance, in the sensor's own unit (0 when the
    /// file has none).
    pub intensity: f32,
    /// Laser (beam) index, 0 = lowest, when known; 0 otherwise.
    pub ring: u16,
    /// Firing time relative to the scan start, seconds (0 when unknown).
    pub time_s: f32,
}

impl Point {
    /// A point at (x, y, z) with no intensity, ring or time.
    pub fn at(x: f32, y: f32, z: f32) -> Self {
        Self {
            x,
            y,
            z,
            ..Self::default()
        }
    }

    /// A return: finite coordinates, not the origin (the non-return of
    /// organised clouds).
    pub fn is_return(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.z.is_finite() && (self.x, self.y, self.z) != (0.0, 0.0, 0.0)
    }

    /// Distance from the sensor in the ground plane, metres.
    pub fn range_xy(&self) -> f32 {
        self.x.hypot(self.y)
    }
}

/// A scan or a map: points, and the organisation if the source had one.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    /// The points, row-major for an organised cloud.
    pub points: Vec<Point>,
    /// Columns of an organised cloud; the point count for an unorganised one.
    pub width: usize,
    /// Rows (beams) of an organised cloud; 1 for an unorganised one.
    pub height: usize,
}

impl PointCloud {
    /// An unorganised cloud of `points`.
    pub fn unorganised(points: Vec<Point>) -> Self {
        let width = points.len();
        Self {
            points,
            width,
            height: 1,
        }
    }

    /// Number of points, non-returns included.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// No points at all.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The returns only (see [`Point::is_return`]).
    pub fn returns(&self) -> impl Iterator<Item = &Point> {
        self.points.iter().filter(|p| p.is_return())
    }
}

/// The file formats read here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// PCD v0.7.
    Pcd,
    /// KITTI Velodyne `.bin` (x, y, z, reflectance as `f32`).
    Kitti,
    /// nuScenes `.pcd.bin` (x, y, z, intensity, ring as `f32`).
    Nuscenes,
}

impl Format {
    /// The format a file name implies: `.pcd.bin` nuScenes, `.bin` KITTI,
    /// `.pcd` PCD.
    pub fn guess(path: &Path) -> Option<Format> {
        let name = path.file_name()?.to_str()?.to_ascii_lowercase();
        if name.ends_with(".pcd.bin") {
            Some(Format::Nuscenes)
        } else if name.ends_with(".bin") {
            Some(Format::Kitti)
        } else if name.ends_with(".pcd") {
            Some(Format::Pcd)
        } else {
            None
        }
    }
}

impl std::str::FromStr for Format {
    type Err = CloudError;
    fn from_str(s: &str) -> Result<Self, CloudError> {
        match s {
            "pcd" => Ok(Format::Pcd),
            "kitti" => Ok(Format::Kitti),
            "nuscenes" => Ok(Format::Nuscenes),
            other => Err(CloudError::UnknownFormat(other.to_string())),
        }
    }
}

/// Why a cloud could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum CloudError {
    /// The file could not be opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The format name is not one of pcd, kitti, nuscenes.
    #[error("unknown point cloud format {0:?} (pcd, kitti, nuscenes)")]
    UnknownFormat(String),
    /// The file name does not say the format.
    #[error("{0}: cannot tell the format from the name (.pcd, .bin, .pcd.bin); pass --format")]
    UnknownExtension(String),
    /// A raw float file whose length is not a whole number of points.
    #[error("{format:?} data of {bytes} bytes is not a whole number of {point_bytes}-byte points (truncated?)")]
    Truncated {
        /// The format.
        format: Format,
        /// The data length.
        bytes: usize,
        /// Bytes per point.
        point_bytes: usize,
    },
    /// The PCD header or data is malformed (from `pcd-rs`).
    #[error("PCD: {0}")]
    Pcd(#[from] ::pcd_rs::Error),
    /// A PCD without the named coordinate field.
    #[error("PCD has no {field:?} field (fields: {fields})")]
    MissingField {
        /// The missing field.
        field: &'static str,
        /// The fields the file has.
        fields: String,
    },
    /// A PCD field of a type that cannot hold the named quantity.
    #[error("PCD field {field:?} has {count} values of {kind}; expected one number")]
    BadField {
        /// The field.
        field: String,
        /// Its declared count.
        count: u64,
        /// Its declared type.
        kind: String,
    },
    /// The PCD declares a different point count than it holds.
    #[error("PCD declares {declared} points but holds {found} (truncated?)")]
    PointCount {
        /// POINTS in the header.
        declared: u64,
        /// Points read.
        found: usize,
    },
}

/// Reads a cloud from `path` in `format`, or in the format its name implies.
pub fn read(path: &Path, format: Option<Format>) -> Result<PointCloud, CloudError> {
    let shown = path.display().to_string();
    let format = match format.or_else(|| Format::guess(path)) {
        Some(f) => f,
        None => return Err(CloudError::UnknownExtension(shown)),
    };
    let bytes = std::fs::read(path).map_err(|source| CloudError::Io { path: shown, source })?;
    match format {
        Format::Pcd => pcd::read(&bytes),
        Format::Kitti => raw::read(&bytes, raw::Layout::Kitti),
        Format::Nuscenes => raw::read(&bytes, raw::Layout::Nuscenes),
    }
}
