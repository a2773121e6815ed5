//! `vehicle map build` and `vehicle map check`: the point-cloud map of a
//! scenario's static world, made the way a mapping run makes one.
//!
//! The simulated car drives the scenario's route at a constant speed, its
//! LiDAR scanning; every return is placed in the map frame with the true
//! pose of its own column (a mapping run gets these poses from SLAM or
//! RTK + IMU post-processing). Returns on pedestrians and cyclists, and on
//! temporary traffic control (cones, barriers: a construction zone is what
//! the map does not know), are left out by their ground-truth labels (a
//! real run removes them by other means, or maps before the works began);
//! returns beyond `max_range_m` are dropped, and the rest is
//! voxel-downsampled to `leaf_m` and written as binary PCD (readable by PCL
//! and CloudCompare). Scenery and parked cars stay: they are the map.
use crate::world::World;
use anyhow::{bail, Context};
use nalgebra::Vector3;
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use tandem_common::geometry::Pose2;
use tandem_pointcloud::{Point, PointCloud};
use tandem_sim::actors::ActorClass;
use tandem_types::EgoState;

/// The mapping drive's defaults (`vehicle map build` and the map an
/// `ndt-ekf` run makes for itself): voxel leaf, m.
pub const DEFAULT_LEAF_M: f64 = 0.2;
/// ... speed, m/s.
pub const DEFAULT_SPEED_MPS: f64 = 5.0;
/// ... longest mapped range, m.
pub const DEFAULT_MAX_RANGE_M: f64 = 60.0;

/// Options of `vehicle map build`.
#[derive(Debug, Clone)]
pub struct MapBuildOptions {
    /// Where the PCD goes (a PNG of it goes next to it).
    pub out: PathBuf,
    /// Voxel leaf of the map, m.
    pub leaf_m: f64,
    /// Speed of the mapping drive, m/s.
    pub speed_mps: f64,
    /// Returns farther than this from the sensor are not mapped, m.
    pub max_range_m: f64,
}

/// What a map build made.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MapBuildReport {
    /// The scenario.
    pub scenario: String,
    /// Scans accumulated.
    pub scans: usize,
    /// Returns kept before downsampling.
    pub returns: usize,
    /// Returns on pedestrians, cyclists, cones and barriers, left out.
    pub dynamic_returns: usize,
    /// Points written.
    pub points: usize,
    /// The PCD.
    pub file: PathBuf,
    /// The picture.
    pub png: PathBuf,
}

/// The returns of a mapping drive, in the map frame.
#[derive(Debug, Clone)]
pub struct MappingDrive {
    /// The kept returns.
    pub points: Vec<Vector3<f64>>,
    /// Scans accumulated.
    pub scans: usize,
    /// Returns on pedestrians, cyclists, cones and barriers, left out.
    pub dynamic_returns: usize,
}

/// Drives the route of `world` at `speed_mps` and keeps every static return
/// within `max_range_m` of the sensor.
pub fn mapping_drive(world: &mut World, speed_mps: f64, max_range_m: f64) -> anyhow::Result<MappingDrive> {
    if !(speed_mps > 0.0 && max_range_m > 0.0) {
        bail!("the mapping speed and range must be positive");
    }
    if !world.sim.params().sensors.lidar.enabled {
        bail!("the map is built from LiDAR scans: sim.sensors.lidar.enabled is false");
    }
    let path = world.sim.path().clone();
    let (s0, s1) = (world.scenario.ego.s_m, world.sim.goal_s_m());
    let dt = 0.1;
    let mut s = s0;
    let mut out = MappingDrive {
        points: Vec::new(),
        scans: 0,
        dynamic_returns: 0,
    };
    let bar = indicatif::ProgressBar::new(((s1 - s0) / (speed_mps * dt)).ceil().max(1.0) as u64);
    while s <= s1 {
        let dynamic: HashSet<u32> = world
            .sim
            .objects()
            .iter()
            .filter(|o| {
                matches!(
                    o.class,
                    ActorClass::Pedestrian | ActorClass::Cyclist | ActorClass::Cone | ActorClass::Barrier
                )
            })
            .map(|o| o.id)
            .collect();
        let ego = EgoState {
            pose: Pose2 {
                p: path.frenet_to_xy(s, 0.0),
                yaw: path.heading_at(s),
            },
            speed_mps,
            ..EgoState::default()
        };
        let obs = world.sim.step_measured(dt, ego);
        for scan in &obs.sensors.lidar {
            out.scans += 1;
            for b in 0..scan.beams {
                for c in 0..scan.columns {
                    let Some(local) = scan.point(b, c) else { continue };
                    if local[0].hypot(local[1]) > max_range_m {
                        continue;
                    }
                    if dynamic.contains(&scan.labels[b * scan.columns + c]) {
                        out.dynamic_returns += 1;
                        continue;
                    }
                    let w = scan.world_point(b, c).expect("a return has a world point");
                    out.points.push(Vector3::new(w[0], w[1], w[2]));
                }
            }
        }
        s += speed_mps * dt;
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Drives the route of `world` and writes its map.
pub fn build(mut world: World, opts: &MapBuildOptions) -> anyhow::Result<MapBuildReport> {
    if !(opts.leaf_m.is_finite() && opts.leaf_m > 0.0) {
        bail!("--leaf-m must be positive");
    }
    let MappingDrive {
        points,
        scans,
        dynamic_returns,
    } = mapping_drive(&mut world, opts.speed_mps, opts.max_range_m)?;
    let returns = points.len();
    let map = tandem_localization::downsample::voxel_downsample(&points, opts.leaf_m);
    let cloud = PointCloud::unorganised(
        map.iter()
            .map(|p| Point::at(p.x as f32, p.y as f32, p.z as f32))
            .collect(),
    );
    if let Some(dir) = opts.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| dir.display().to_string())?;
    }
    let bytes = tandem_pointcloud::pcd::write(&cloud, true)?;
    std::fs::write(&opts.out, bytes).with_context(|| opts.out.display().to_string())?;
    let png = opts.out.with_extension("png");
    plot(&cloud, &world.scenario.name, &png).map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
    Ok(MapBuildReport {
        scenario: world.scenario.name.clone(),
        scans,
        returns,
        dynamic_returns,
        points: cloud.len(),
        file: opts.out.clone(),
        png,
    })
}

/// What `vehicle map check` reports of a map file.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MapCheck {
    /// The file.
    pub file: PathBuf,
    /// All points.
    pub points: usize,
    /// Finite points off the origin.
    pub returns: usize,
    /// Bounds of the returns, m: [x, y, z] low and high.
    pub min_m: [f64; 3],
    /// See `min_m`.
    pub max_m: [f64; 3],
    /// Points per m² over the occupied 1 m cells of the ground plane.
    pub density_per_m2: f64,
    /// Occupied 1 m cells.
    pub occupied_m2: usize,
    /// NDT voxels of `[localization.map]` the map gives.
    pub ndt_voxels: usize,
    /// Memory of those voxels, MB.
    pub ndt_memory_mb: f64,
}

/// Reads a map (or any point cloud) and says what it holds.
pub fn check(file: &Path, params: &tandem_localization::MapParams) -> anyhow::Result<MapCheck> {
    let cloud = tandem_pointcloud::read(file, None).with_context(|| file.display().to_string())?;
    let pts = tandem_localization::ndt::points_of(&cloud);
    if pts.is_empty() {
        bail!("{}: no returns in {} points", file.display(), cloud.len());
    }
    let mut min = [f64::INFINITY; 3];
    let mut max = [f64::NEG_INFINITY; 3];
    let mut cells = HashSet::new();
    for p in &pts {
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
        cells.insert((p.x.floor() as i64, p.y.floor() as i64));
    }
    let map = tandem_localization::NdtMap::build(&pts, *params)
        .with_context(|| format!("{}: as an NDT map", file.display()))?;
    Ok(MapCheck {
        file: file.to_owned(),
        points: cloud.len(),
        returns: pts.len(),
        min_m: min,
        max_m: max,
        density_per_m2: pts.len() as f64 / cells.len() as f64,
        occupied_m2: cells.len(),
        ndt_voxels: map.voxels().len(),
        ndt_memory_mb: map.memory_bytes() as f64 / 1e6,
    })
}

/// A top-down picture of the map, height as grey (dark: high).
fn plot(cloud: &PointCloud, name: &str, out: &Path) -> Result<(), Box<dyn std::error::Error>> {
    use plotters::prelude::*;
    tandem_common::plot::register_font()?;
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in cloud.returns() {
        x0 = x0.min(p.x as f64);
        x1 = x1.max(p.x as f64);
        y0 = y0.min(p.y as f64);
        y1 = y1.max(p.y as f64);
    }
    let half = ((x1 - x0).max(y1 - y0) / 2.0 + 2.0).max(5.0);
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let root = BitMapBackend::new(out, (1400, 1400)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{name}: point-cloud map, top view (darker = higher)"),
            ("sans-serif", 18),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - half..cx + half, cy - half..cy + half)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    let mut sorted: Vec<&Point> = cloud.returns().collect();
    // Low points first, so structure is drawn over the ground.
    sorted.sort_by(|a, b| a.z.total_cmp(&b.z));
    chart.draw_series(sorted.iter().map(|p| {
        let g = (200.0 - (p.z as f64).clamp(0.0, 10.0) * 18.0) as u8;
        Pixel::new((p.x as f64, p.y as f64), RGBColor(g, g, g))
    }))?;
    root.present()?;
    Ok(())
}
