//! Experiment plots: each planner's trajectory among the pedestrians for one
//! seed, and the speed profiles.
use super::run::RunResult;
use plotters::prelude::*;
use std::path::Path;
use tandem_common::geometry::Vec2;

pub use tandem_common::plot::register_font;

const COLOURS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

type PlotResult = Result<(), Box<dyn std::error::Error>>;

/// Trajectories (left) and speed over time (right) of `runs` (one per
/// planner, same seed), with the lane edges and the pedestrians' paths.
pub fn plot_runs(out: &Path, title: &str, edges: &[Vec<Vec2>], runs: &[&RunResult]) -> PlotResult {
    register_font()?;
    let root = BitMapBackend::new(out, (1600, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let (left, right) = root.split_horizontally(1000);
    let pts = edges
        .iter()
        .flatten()
        .copied()
        .chain(runs.iter().flat_map(|r| r.trace.iter().map(|s| s.ego)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in pts {
        (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
    }
    let span = (x1 - x0).max(y1 - y0) + 4.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let h = span * 0.55;
    let mut map = ChartBuilder::on(&left)
        .caption(
            "ego rear axle (colour per planner), pedestrians grey",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - h / 2.0..cy + h / 2.0)?;
    map.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    for e in edges {
        map.draw_series(LineSeries::new(e.iter().map(|p| (p.x, p.y)), BLACK.stroke_width(2)))?;
    }
    if let Some(first) = runs.first() {
        let n = first.trace.first().map(|s| s.pedestrians.len()).unwrap_or(0);
        for i in 0..n {
            map.draw_series(LineSeries::new(
                first
                    .trace
                    .iter()
                    .filter_map(|s| s.pedestrians.get(i))
                    .map(|p| (p.x, p.y)),
                RGBColor(150, 150, 150).stroke_width(1),
            ))?;
        }
    }
    for (i, r) in runs.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        map.draw_series(LineSeries::new(
            r.trace.iter().map(|s| (s.ego.x, s.ego.y)),
            c.stroke_width(3),
        ))?
        .label(r.planner.clone())
        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3)));
    }
    map.configure_series_labels()
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()?;
    let t_max = runs
        .iter()
        .flat_map(|r| r.trace.last())
        .map(|s| s.t_s)
        .fold(1.0, f64::max);
    let v_max = runs
        .iter()
        .flat_map(|r| r.trace.iter())
        .map(|s| s.speed_mps)
        .fold(1.0, f64::max)
        * 1.15;
    let mut speed = ChartBuilder::on(&right)
        .caption("speed", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..v_max)?;
    speed.configure_mesh().x_desc("time [s]").y_desc("speed [m/s]").draw()?;
    for (i, r) in runs.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        speed
            .draw_series(LineSeries::new(
                r.trace.iter().map(|s| (s.t_s, s.speed_mps)),
                c.stroke_width(2),
            ))?
            .label(r.planner.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    speed
        .configure_series_labels()
        .background_style(WHITE)
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}
