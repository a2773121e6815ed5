//! PCL as the reference for NDT: runs PCL 1.13's `pcl_ndt3d` (Debian's
//! `pcl-tools`, a thin driver around `pcl::NormalDistributionsTransform`)
//! on a map and a scan we write, and reads back its final transform.
//!
//! The tool registers its second file to its first from the identity and
//! prints the 4×4 transform. It filters the scan through an
//! `ApproximateVoxelGrid` first; we pass a 1 mm leaf, so the scan it
//! matches is the one we downsampled (points are ≥ 0.1 m apart).
//!
//! The cases are built here too, so the test and `tandem-bench ndt` share
//! them: a real scan is its own map, and the scan is a random half of its
//! returns with 2 cm noise, moved by a known random transform and
//! voxel-downsampled as the agent would.
use anyhow::{bail, Context};
use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;
use tandem_pointcloud::{Point, PointCloud};

/// The tool, from `$TANDEM_PCL_NDT3D` or the `PATH`.
pub fn tool() -> Option<PathBuf> {
    crate::pcl::tool_from("TANDEM_PCL_NDT3D", "pcl_ndt3d")
}

/// `[localization]` of `config/vehicle.toml`.
pub fn localization_params() -> anyhow::Result<tandem_localization::LocalizationParams> {
    crate::pcl::vehicle_config_section("localization")
}

/// The parameters passed to the tool.
#[derive(Debug, Clone, Copy)]
pub struct PclNdtParams {
    /// `-r`, m.
    pub resolution_m: f64,
    /// `-s`.
    pub step_size: f64,
    /// `-t`: PCL 1.13 stops when the last step's squared translation is at
    /// most this, m².
    pub epsilon: f64,
    /// `-i`.
    pub iterations: usize,
}

/// One run of the tool.
#[derive(Debug, Clone)]
pub struct PclNdt {
    /// The scan's pose in the map frame.
    pub pose: Isometry3<f64>,
    /// Wall time of the process, ms (loading, voxelising, matching).
    pub wall_ms: f64,
}

fn write_cloud(path: &Path, points: &[[f32; 3]]) -> anyhow::Result<()> {
    let cloud = PointCloud::unorganised(points.iter().map(|p| Point::at(p[0], p[1], p[2])).collect());
    std::fs::write(path, tandem_pointcloud::pcd::write(&cloud, true)?).with_context(|| path.display().to_string())
}

/// Writes `map` and `scan` to `dir` (created) and registers the scan with
/// PCL from the identity. With `scan = None` the tool only loads the map
/// (the baseline of the timing).
pub fn ndt(map: &[[f32; 3]], scan: Option<&[[f32; 3]]>, p: &PclNdtParams, dir: &Path) -> anyhow::Result<PclNdt> {
    let tool = tool().context("pcl_ndt3d not found (Debian package pcl-tools)")?;
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    let map_file = dir.join("map.pcd");
    if !map_file.exists() {
        write_cloud(&map_file, map)?;
    }
    let mut cmd = Command::new(&tool);
    cmd.current_dir(dir)
        .args(["-r", &p.resolution_m.to_string(), "-s", &p.step_size.to_string()])
        .args([
            "-t",
            &p.epsilon.to_string(),
            "-i",
            &p.iterations.to_string(),
            "-f",
            "0.001",
        ])
        .arg("map.pcd");
    if let Some(scan) = scan {
        write_cloud(&dir.join("scan.pcd"), scan)?;
        cmd.arg("scan.pcd");
    }
    let start = Instant::now();
    let out = cmd.output().with_context(|| tool.display().to_string())?;
    let wall_ms = start.elapsed().as_secs_f64() * 1e3;
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    if !out.status.success() {
        bail!(
            "{} failed ({}): {text}{}",
            tool.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let pose = if scan.is_some() {
        let m = matrix(&text).with_context(|| format!("no 4×4 transform in: {text}"))?;
        isometry(&m)
    } else {
        Isometry3::identity()
    };
    Ok(PclNdt { pose, wall_ms })
}

/// The 4×4 matrix the tool prints between the scan's `width:` line and
/// `saving result to`.
fn matrix(text: &str) -> Option<Matrix4<f64>> {
    let lines: Vec<&str> = text.lines().collect();
    let end = lines.iter().position(|l| l.starts_with("saving result to"))?;
    let rows = lines.get(end.checked_sub(4)?..end)?;
    let mut m = Matrix4::zeros();
    for (r, line) in rows.iter().enumerate() {
        let v: Vec<f64> = line.split_whitespace().map(str::parse).collect::<Result<_, _>>().ok()?;
        if v.len() != 4 {
            return None;
        }
        for (c, x) in v.into_iter().enumerate() {
            m[(r, c)] = x;
        }
    }
    Some(m)
}

/// The nearest isometry of a printed (float, rounded) rigid transform.
fn isometry(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

/// A registration case.
#[derive(Debug, Clone)]
pub struct NdtCase {
    /// What it is.
    pub name: String,
    /// The map points.
    pub map: Vec<[f32; 3]>,
    /// The scan, downsampled, in its own frame.
    pub scan: Vec<[f32; 3]>,
    /// The scan's true pose in the map frame.
    pub truth: Isometry3<f64>,
}

/// `n` cases from one real scan (returns only), seeded: a random half of
/// the returns with 2 cm noise, seen from a pose within ±0.5 m (x, y),
/// ±0.1 m (z), ±1° (roll, pitch) and ±3° (yaw) of the map's origin.
pub fn cases_from_scan(name: &str, cloud: &PointCloud, n: usize, seed: u64, leaf_m: f64) -> Vec<NdtCase> {
    let map: Vec<[f32; 3]> = cloud.returns().map(|p| [p.x, p.y, p.z]).collect();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, 0.02).expect("a valid σ");
    (0..n)
        .map(|k| {
            let deg = std::f64::consts::PI / 180.0;
            let p = Vector6::new(
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.5..0.5),
                rng.gen_range(-0.1..0.1),
                rng.gen_range(-1.0..1.0) * deg,
                rng.gen_range(-1.0..1.0) * deg,
                rng.gen_range(-3.0..3.0) * deg,
            );
            let truth = tandem_localization::pose::isometry(&p);
            let inv = truth.inverse();
            let mut seen: Vec<Vector3<f64>> = Vec::with_capacity(map.len() / 2 + 1);
            for q in &map {
                if rng.gen_bool(0.5) {
                    let q = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64)
                        + Vector3::from_fn(|_, _| noise.sample(&mut rng));
                    seen.push((inv * Point3::from(q)).coords);
                }
            }
            let scan = tandem_localization::downsample::voxel_downsample(&seen, leaf_m)
                .iter()
                .map(|v| [v.x as f32, v.y as f32, v.z as f32])
                .collect();
            NdtCase {
                name: format!("{name} #{k}"),
                map: map.clone(),
                scan,
                truth,
            }
        })
        .collect()
}

/// f32 points as the matcher takes them.
pub fn as_f64(points: &[[f32; 3]]) -> Vec<Vector3<f64>> {
    points
        .iter()
        .map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64))
        .collect()
}

/// Translation (m) and rotation (rad) between two poses.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_printed_transform_is_read() {
        let text = "map.pcd width: 10 height: 1\nsaving first model to map.pcd\nscan.pcd width: 5 height: 1\n\
            1 0 0 0.5\n0 1 0 -0.25\n0 0 1 0\n0 0 0 1\nsaving result to scan.pcd\n";
        let m = matrix(text).unwrap();
        let iso = isometry(&m);
        assert_eq!(iso.translation.vector, Vector3::new(0.5, -0.25, 0.0));
        assert!(matrix("nothing").is_none());
    }
}
