//! Raw float point files: KITTI `.bin` and nuScenes `.pcd.bin`.
use super::{CloudError, Format, Point, PointCloud};

/// Which raw layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layout {
    /// x, y, z, reflectance (0–1).
    Kitti,
    /// x, y, z, intensity (0–255), ring index.
    Nuscenes,
}

impl Layout {
    fn floats(self) -> usize {
        match self {
            Layout::Kitti => 4,
            Layout::Nuscenes => 5,
        }
    }

    fn format(self) -> Format {
        match self {
            Layout::Kitti => Format::Kitti,
            Layout::Nuscenes => Format::Nuscenes,
        }
    }
}

/// Parses little-endian `f32` records of `layout` (unorganised).
pub fn read(bytes: &[u8], layout: Layout) -> Result<PointCloud, CloudError> {
    let point_bytes = 4 * layout.floats();
    if !bytes.len().is_multiple_of(point_bytes) {
        return Err(CloudError::Truncated {
            format: layout.format(),
            bytes: bytes.len(),
            point_bytes,
        });
    }
    let points = bytes
        .chunks_exact(point_bytes)
        .map(|rec| {
            let f = |i: usize| f32::from_le_bytes([rec[4 * i], rec[4 * i + 1], rec[4 * i + 2], rec[4 * i + 3]]);
            let ring = match layout {
                // A ring index stored as a float; anything else is not a ring.
                Layout::Nuscenes if f(4).is_finite() && f(4) >= 0.0 && f(4) <= u16::MAX as f32 => f(4) as u16,
                _ => 0,
            };
            Point {
                x: f(0),
                y: f(1),
                z: f(2),
                intensity: f(3),
                ring,
                time_s: 0.0,
            }
        })
        .collect();
    Ok(PointCloud::unorganised(points))
}

/// Encodes `cloud` in `layout` (the inverse of [`read`]).
pub fn write(cloud: &PointCloud, layout: Layout) -> Vec<u8> {
    let mut out = Vec::with_capacity(cloud.len() * 4 * layout.floats());
    for p in &cloud.points {
        let mut fields = vec![p.x, p.y, p.z, p.intensity];
        if layout == Layout::Nuscenes {
            fields.push(p.ring as f32);
        }
        for f in fields {
            out.extend_from_slice(&f.to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_and_nuscenes_round_trip() {
        let cloud = PointCloud::unorganised(vec![
            Point {
                x: 1.0,
                y: -2.0,
                z: 0.5,
                intensity: 0.25,
                ring: 0,
                time_s: 0.0,
            },
            Point {
                x: 3.0,
                y: 4.0,
                z: -1.0,
                intensity: 0.75,
                ring: 0,
                time_s: 0.0,
            },
        ]);
        assert_eq!(read(&write(&cloud, Layout::Kitti), Layout::Kitti).unwrap(), cloud);
        let mut ringed = cloud.clone();
        ringed.points[1].ring = 31;
        assert_eq!(
            read(&write(&ringed, Layout::Nuscenes), Layout::Nuscenes).unwrap(),
            ringed
        );
    }

    #[test]
    fn a_partial_record_is_an_error() {
        let bytes = write(&PointCloud::unorganised(vec![Point::at(1.0, 2.0, 3.0)]), Layout::Kitti);
        let err = read(&bytes[..15], Layout::Kitti).unwrap_err();
        assert!(
            matches!(
                err,
                CloudError::Truncated {
                    bytes: 15,
                    point_bytes: 16,
                    ..
                }
            ),
            "{err}"
        );
        assert!(
            read(&bytes, Layout::Nuscenes).is_err(),
            "16 bytes are not a 20-byte nuScenes point"
        );
        assert!(read(&[], Layout::Kitti).unwrap().is_empty());
    }
}
