//! PCL as the reference for the Euclidean clustering: runs PCL 1.13's
//! `pcl_cluster_extraction` (Debian's `pcl-tools`, a thin driver around
//! `pcl::EuclideanClusterExtraction` with a `pcl::search::KdTree`) on a cloud
//! we write, and reads its clusters back as indices into that cloud.
//!
//! The tool writes each cluster to `<out>N.pcd` (ASCII, 8 significant
//! digits) and prints the time of the k-d tree build plus the extraction as
//! `[done, T ms : N clusters]`. Its points are matched back to ours by
//! position (within 1 mm; exact duplicates are handed out in turn).
use anyhow::{anyhow, bail, Context};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use tandem_pointcloud::{Point, PointCloud};

/// The tool, from `$TANDEM_PCL_CLUSTER_EXTRACTION` or the `PATH`.
pub fn tool() -> Option<PathBuf> {
    tool_from("TANDEM_PCL_CLUSTER_EXTRACTION", "pcl_cluster_extraction")
}

/// A PCL tool: the path in `$env`, else `name` on the `PATH`.
pub fn tool_from(env: &str, name: &str) -> Option<PathBuf> {
    if let Some(p) = std::env::var_os(env) {
        return Some(PathBuf::from(p));
    }
    std::env::var_os("PATH").and_then(|path| std::env::split_paths(&path).map(|d| d.join(name)).find(|p| p.is_file()))
}

/// Section `name` of `config/vehicle.toml`, deserialised.
pub fn vehicle_config_section<T: serde::de::DeserializeOwned>(name: &str) -> anyhow::Result<T> {
    let path = crate::repo_root().join("config/vehicle.toml");
    let text = std::fs::read_to_string(&path).with_context(|| path.display().to_string())?;
    let mut doc: toml::Table = toml::from_str(&text).with_context(|| path.display().to_string())?;
    let section = doc
        .remove(name)
        .with_context(|| format!("{}: no [{name}]", path.display()))?;
    section
        .try_into()
        .with_context(|| format!("{}: [{name}]", path.display()))
}

/// `[perception]` of `config/vehicle.toml`, the configured parameters.
pub fn perception_params() -> anyhow::Result<tandem_perception::PerceptionParams> {
    vehicle_config_section("perception")
}

/// The obstacle returns of a scan file (ground removed with `params`, the
/// sensor `sensor_height_m` above its foot), as the clustering sees them in
/// 3-D.
pub fn obstacle_points(
    file: &Path,
    params: &tandem_perception::PerceptionParams,
    sensor_height_m: f32,
) -> anyhow::Result<Vec<[f32; 3]>> {
    use tandem_perception::{ground, PointClass};
    let cloud = tandem_pointcloud::read(file, None).with_context(|| file.display().to_string())?;
    let mut g = params.ground;
    g.sensor_height_m = sensor_height_m;
    let labels = ground::classify(&cloud, &g);
    Ok(cloud
        .points
        .iter()
        .zip(&labels)
        .filter(|(_, l)| **l == PointClass::Obstacle)
        .map(|(p, _)| [p.x, p.y, p.z])
        .collect())
}

/// One run of PCL's clustering.
#[derive(Debug, Clone)]
pub struct PclClusters {
    /// Clusters as sorted indices into the input, sorted by first index
    /// (the order of `tandem_perception::cluster::euclidean_clusters`).
    pub clusters: Vec<Vec<usize>>,
    /// PCL's own time of the k-d tree build and the extraction, ms.
    pub compute_ms: f64,
}

/// Clusters `points` with PCL: `tolerance` in metres, clusters of
/// `min..=max` points, files in `dir` (created, left for inspection).
pub fn clusters(
    points: &[[f32; 3]],
    tolerance: f32,
    min: usize,
    max: usize,
    dir: &Path,
) -> anyhow::Result<PclClusters> {
    let tool = tool().context("pcl_cluster_extraction not found (Debian package pcl-tools)")?;
    std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    for old in std::fs::read_dir(dir)? {
        let old = old?.path();
        if old.extension().is_some_and(|e| e == "pcd") {
            std::fs::remove_file(&old)?;
        }
    }
    let input = dir.join("input.pcd");
    let cloud = PointCloud::unorganised(points.iter().map(|p| Point::at(p[0], p[1], p[2])).collect());
    std::fs::write(&input, tandem_pointcloud::pcd::write(&cloud, true)?)?;
    let out = Command::new(&tool)
        .arg(&input)
        .arg(dir.join("cluster.pcd"))
        .args(["-tolerance", &tolerance.to_string()])
        .args(["-min", &min.to_string(), "-max", &max.to_string()])
        .output()
        .with_context(|| tool.display().to_string())?;
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    if !out.status.success() {
        bail!("{} failed ({}): {text}", tool.display(), out.status);
    }
    let (compute_ms, n) = compute_line(&text).with_context(|| format!("no `[done, T ms : N clusters]` in: {text}"))?;
    let index = PositionIndex::new(points);
    let mut used = vec![false; points.len()];
    let mut clusters = Vec::with_capacity(n);
    for k in 0..n {
        let file = dir.join(format!("cluster{k}.pcd"));
        let c = tandem_pointcloud::read(&file, Some(tandem_pointcloud::Format::Pcd))
            .with_context(|| file.display().to_string())?;
        let mut members = Vec::with_capacity(c.len());
        for p in &c.points {
            let i = index
                .take(points, &mut used, [p.x, p.y, p.z])
                .ok_or_else(|| anyhow!("{}: point {:?} is not in the input", file.display(), [p.x, p.y, p.z]))?;
            members.push(i);
        }
        members.sort_unstable();
        clusters.push(members);
    }
    clusters.sort_by_key(|c| c[0]);
    Ok(PclClusters { clusters, compute_ms })
}

/// `(T, N)` of the tool's `[done, T ms : N clusters]` line.
fn compute_line(text: &str) -> Option<(f64, usize)> {
    let line = text.lines().find(|l| l.contains(" clusters]"))?;
    let rest = &line[line.find("[done, ")? + 7..];
    let (ms, rest) = rest.split_once(" ms : ")?;
    let n = rest.split_whitespace().next()?;
    Some((ms.trim().parse().ok()?, n.parse().ok()?))
}

/// Input points by 1 mm cell, to find a printed point's index.
struct PositionIndex {
    cells: HashMap<[i64; 3], Vec<usize>>,
}

const CELL_M: f32 = 1e-3;

impl PositionIndex {
    fn new(points: &[[f32; 3]]) -> Self {
        let mut cells: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
        for (i, p) in points.iter().enumerate() {
            cells.entry(cell(*p)).or_default().push(i);
        }
        Self { cells }
    }

    /// The nearest unused input point within one cell of `q`, marked used.
    fn take(&self, points: &[[f32; 3]], used: &mut [bool], q: [f32; 3]) -> Option<usize> {
        let c = cell(q);
        let mut best: Option<(f32, usize)> = None;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    let Some(v) = self.cells.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) else {
                        continue;
                    };
                    for &i in v.iter().filter(|&&i| !used[i]) {
                        let d: f32 = (0..3).map(|k| (points[i][k] - q[k]).powi(2)).sum();
                        if d <= CELL_M * CELL_M && best.is_none_or(|(bd, bi)| (d, i) < (bd, bi)) {
                            best = Some((d, i));
                        }
                    }
                }
            }
        }
        let (_, i) = best?;
        used[i] = true;
        Some(i)
    }
}

fn cell(p: [f32; 3]) -> [i64; 3] {
    p.map(|v| (v / CELL_M).floor() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_compute_line_is_read() {
        let text = "> Loading in.pcd [done, 3.1 ms : 900 points]\n> Computing [done, 29312.6 ms : 118 clusters]\n";
        assert_eq!(compute_line(text), Some((29312.6, 118)));
        assert_eq!(compute_line("nothing"), None);
    }

    #[test]
    fn printed_points_find_their_index_and_duplicates_are_handed_out_in_turn() {
        let pts = [[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0004, 2.0, 3.0], [5.0, 5.0, 5.0]];
        let index = PositionIndex::new(&pts);
        let mut used = vec![false; pts.len()];
        assert_eq!(index.take(&pts, &mut used, [1.0, 2.0, 3.0]), Some(0));
        assert_eq!(index.take(&pts, &mut used, [1.0, 2.0, 3.0]), Some(1));
        assert_eq!(index.take(&pts, &mut used, [1.0003, 2.0, 3.0]), Some(2));
        assert_eq!(index.take(&pts, &mut used, [1.0, 2.0, 3.0]), None, "all three used");
        assert_eq!(index.take(&pts, &mut used, [9.0, 9.0, 9.0]), None);
    }
}
