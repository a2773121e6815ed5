//! PCD v0.7 through the `pcd-rs` crate.
//!
//! Fields read: `x`, `y`, `z` (required); `intensity` (or `i`,
//! `reflectance`); `ring` (or `channel`); `time` in seconds (or `t` in
//! nanoseconds, as Ouster writes it). Other fields (`rgb`, normals, padding)
//! are skipped. Written: `x y z intensity ring time` (F32 ×4, U16, F32).
use super::{CloudError, Point, PointCloud};
use pcd_rs::{DataKind, DynReader, DynRecord, DynWriter, Field, FieldDef, Schema, ValueKind, WriterInit};
use std::io::Cursor;

/// Which point attribute a PCD field fills.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Slot {
    X,
    Y,
    Z,
    Intensity,
    Ring,
    TimeS,
    TimeNs,
}

fn slot_of(name: &str) -> Option<Slot> {
    Some(match name {
        "x" => Slot::X,
        "y" => Slot::Y,
        "z" => Slot::Z,
        "intensity" | "i" | "reflectance" => Slot::Intensity,
        "ring" | "channel" => Slot::Ring,
        "time" => Slot::TimeS,
        "t" => Slot::TimeNs,
        _ => return None,
    })
}

/// Parses a PCD file's bytes.
pub fn read(bytes: &[u8]) -> Result<PointCloud, CloudError> {
    let reader = DynReader::from_bytes(bytes)?;
    let meta = reader.meta().clone();
    let defs = &meta.field_defs.fields;
    let slots: Vec<Option<Slot>> = defs.iter().map(|d| slot_of(&d.name)).collect();
    for (def, slot) in defs.iter().zip(&slots) {
        if slot.is_some() && def.count != 1 {
            return Err(CloudError::BadField {
                field: def.name.clone(),
                count: def.count,
                kind: format!("{:?}", def.kind),
            });
        }
    }
    for (field, want) in [("x", Slot::X), ("y", Slot::Y), ("z", Slot::Z)] {
        if !slots.contains(&Some(want)) {
            let fields = defs.iter().map(|d| d.name.as_str()).collect::<Vec<_>>().join(" ");
            return Err(CloudError::MissingField { field, fields });
        }
    }
    let mut points = Vec::with_capacity(meta.num_points as usize);
    for record in reader {
        let record = record?;
        let mut p = Point::default();
        for (value, slot) in record.0.iter().zip(&slots) {
            let (Some(slot), Some(v)) = (slot, scalar(value)) else {
                continue;
            };
            match slot {
                Slot::X => p.x = v as f32,
                Slot::Y => p.y = v as f32,
                Slot::Z => p.z = v as f32,
                Slot::Intensity => p.intensity = v as f32,
                Slot::Ring => p.ring = v.clamp(0.0, u16::MAX as f64) as u16,
                Slot::TimeS => p.time_s = v as f32,
                Slot::TimeNs => p.time_s = (v * 1e-9) as f32,
            }
        }
        points.push(p);
    }
    if points.len() as u64 != meta.num_points {
        return Err(CloudError::PointCount {
            declared: meta.num_points,
            found: points.len(),
        });
    }
    let (width, height) = if meta.width * meta.height == meta.num_points && meta.height > 1 {
        (meta.width as usize, meta.height as usize)
    } else {
        (points.len(), 1)
    };
    Ok(PointCloud { points, width, height })
}

/// The first value of a one-value field, as f64.
fn scalar(field: &Field) -> Option<f64> {
    Some(match field {
        Field::I8(v) => *v.first()? as f64,
        Field::I16(v) => *v.first()? as f64,
        Field::I32(v) => *v.first()? as f64,
        Field::I64(v) => *v.first()? as f64,
        Field::U8(v) => *v.first()? as f64,
        Field::U16(v) => *v.first()? as f64,
        Field::U32(v) => *v.first()? as f64,
        Field::U64(v) => *v.first()? as f64,
        Field::F32(v) => *v.first()? as f64,
        Field::F64(v) => *v.first()?,
    })
}

/// Encodes `cloud` as PCD v0.7 (`binary` or `ascii`), keeping its
/// organisation; PCL and CloudCompare read the result.
pub fn write(cloud: &PointCloud, binary: bool) -> Result<Vec<u8>, CloudError> {
    let field = |name: &str, kind| FieldDef {
        name: name.into(),
        kind,
        count: 1,
    };
    let schema = Schema {
        fields: vec![
            field("x", ValueKind::F32),
            field("y", ValueKind::F32),
            field("z", ValueKind::F32),
            field("intensity", ValueKind::F32),
            field("ring", ValueKind::U16),
            field("time", ValueKind::F32),
        ],
    };
    let organised = cloud.width * cloud.height == cloud.len() && cloud.height > 1;
    let (width, height) = if organised {
        (cloud.width as u64, cloud.height as u64)
    } else {
        (cloud.len() as u64, 1)
    };
    let mut out = Cursor::new(Vec::new());
    let mut writer: DynWriter<_> = WriterInit {
        width,
        height,
        viewpoint: Default::default(),
        data_kind: if binary { DataKind::Binary } else { DataKind::Ascii },
        schema: Some(schema),
        version: None,
    }
    .build_from_writer(&mut out)?;
    for p in &cloud.points {
        writer.push(&DynRecord(vec![
            Field::F32(vec![p.x]),
            Field::F32(vec![p.y]),
            Field::F32(vec![p.z]),
            Field::F32(vec![p.intensity]),
            Field::U16(vec![p.ring]),
            Field::F32(vec![p.time_s]),
        ]))?;
    }
    writer.finish()?;
    Ok(out.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PointCloud {
        PointCloud {
            points: (0..6)
                .map(|i| Point {
                    x: i as f32 * 0.5,
                    y: -(i as f32),
                    z: 0.25,
                    intensity: 10.0 * i as f32,
                    ring: i / 3,
                    time_s: 1e-3 * i as f32,
                })
                .collect(),
            width: 3,
            height: 2,
        }
    }

    #[test]
    fn binary_and_ascii_round_trip_keep_the_organisation() {
        for binary in [true, false] {
            let bytes = write(&sample(), binary).unwrap();
            assert_eq!(read(&bytes).unwrap(), sample(), "binary: {binary}");
        }
    }

    #[test]
    fn ascii_xyz_intensity_as_autoware_writes_it() {
        let text = "# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n\
                    WIDTH 2\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n-0 0 0 128.0\n1.5 -2 0.25 7\n";
        let cloud = read(text.as_bytes()).unwrap();
        assert_eq!(cloud.len(), 2);
        assert!(!cloud.points[0].is_return(), "the origin is a non-return");
        assert_eq!(
            cloud.points[1],
            Point {
                x: 1.5,
                y: -2.0,
                z: 0.25,
                intensity: 7.0,
                ring: 0,
                time_s: 0.0
            }
        );
        assert_eq!(cloud.returns().count(), 1);
    }

    #[test]
    fn bad_files_are_errors_not_panics() {
        let bytes = write(&sample(), true).unwrap();
        let cut = &bytes[..bytes.len() - 5];
        assert!(read(cut).is_err(), "a truncated binary PCD");
        let no_z = "VERSION 0.7\nFIELDS x y rgb\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\n\
                    VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2 3\n";
        let err = read(no_z.as_bytes()).unwrap_err();
        assert!(matches!(err, CloudError::MissingField { field: "z", .. }), "{err}");
        assert!(err.to_string().contains("x y rgb"), "{err}");
        let bad_type = no_z.replace("TYPE F F F", "TYPE F F Q");
        assert!(read(bad_type.as_bytes()).is_err(), "an unknown field type");
        let short = no_z
            .replace("POINTS 1", "POINTS 2")
            .replace("WIDTH 1", "WIDTH 2")
            .replace("x y rgb", "x y z");
        assert!(read(short.as_bytes()).is_err(), "fewer points than declared");
        assert!(read(b"").is_err(), "an empty file");
        assert!(read(b"not a pcd at all\n").is_err());
    }
}
