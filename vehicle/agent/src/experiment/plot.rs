//! Experiment plots: each planner's trajectory among the pedestrians for one
//! seed, and the speed profiles.
use super::run::{ActiveOutput, RunResult};
use plotters::coord::types::RangedCoordf64;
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
    let egos: Vec<Vec2> = runs.iter().flat_map(|r| r.trace.iter().map(|s| s.ego)).collect();
    let mut map = map_chart(
        &left,
        "ego rear axle (colour per planner), pedestrians grey",
        edges,
        &egos,
    )?;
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

/// A square x–y chart on `area` around the lane `edges` and the ego
/// positions `egos`, with the mesh and the edges drawn.
type MapChart<'a, 'b> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn map_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    edges: &[Vec<Vec2>],
    egos: &[Vec2],
) -> Result<MapChart<'a, 'b>, Box<dyn std::error::Error>> {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in edges.iter().flatten().chain(egos) {
        (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
    }
    let span = (x1 - x0).max(y1 - y0) + 4.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let h = span * 0.55;
    let mut map = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - h / 2.0..cy + h / 2.0)?;
    map.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    for e in edges {
        map.draw_series(LineSeries::new(e.iter().map(|p| (p.x, p.y)), BLACK.stroke_width(2)))?;
    }
    Ok(map)
}

fn output_colour(o: ActiveOutput) -> RGBColor {
    match o {
        ActiveOutput::NoPlan => RGBColor(0, 0, 0),
        ActiveOutput::Guided => COLOURS[0],
        ActiveOutput::Unguided => COLOURS[1],
        ActiveOutput::Braking => COLOURS[3],
        ActiveOutput::Committed => COLOURS[4],
        ActiveOutput::Rule => COLOURS[2],
    }
}

/// One run with a collision: the ego's path among the pedestrians' paths
/// (left) and its speed over time (right), both coloured by the planner
/// output that was driving, the first contact marked.
pub fn plot_collision(out: &Path, edges: &[Vec<Vec2>], r: &RunResult) -> PlotResult {
    register_font()?;
    let Some(contact) = r.contacts.first() else {
        return Ok(());
    };
    let root = BitMapBackend::new(out, (1600, 650)).into_drawing_area();
    root.fill(&WHITE)?;
    let title = format!(
        "{} with {} pedestrians, seed {}: contact at {:.1} s, ego {:.2} m/s ({}), driving: {} {}, prediction error {:.2} m, object moving {:.1} s, escape: {}",
        r.planner,
        r.pedestrians,
        r.seed,
        contact.t_s,
        contact.ego_speed_mps,
        if contact.moving { "moving" } else { "stopped" },
        contact.output.name(),
        contact.homotopy_class,
        contact.prediction_error_m,
        contact.moving_for_s,
        contact.escape.name()
    );
    let root = root.titled(&title, ("sans-serif", 18))?;
    let (left, right) = root.split_horizontally(1000);
    let egos: Vec<Vec2> = r.trace.iter().map(|s| s.ego).collect();
    let mut map = map_chart(
        &left,
        "ego rear axle: blue guided, orange unguided, red braking, purple committed, green rule; pedestrians grey",
        edges,
        &egos,
    )?;
    let n = r.trace.first().map(|s| s.pedestrians.len()).unwrap_or(0);
    for i in 0..n {
        map.draw_series(LineSeries::new(
            r.trace.iter().filter_map(|s| s.pedestrians.get(i)).map(|p| (p.x, p.y)),
            RGBColor(150, 150, 150).stroke_width(1),
        ))?;
    }
    for w in r.trace.windows(2) {
        let c = output_colour(w[1].output);
        map.draw_series(LineSeries::new(
            [(w[0].ego.x, w[0].ego.y), (w[1].ego.x, w[1].ego.y)],
            c.stroke_width(3),
        ))?;
    }
    let at = r
        .trace
        .iter()
        .min_by(|a, b| (a.t_s - contact.t_s).abs().total_cmp(&(b.t_s - contact.t_s).abs()));
    if let Some(s) = at {
        map.draw_series(std::iter::once(Cross::new((s.ego.x, s.ego.y), 8, RED.stroke_width(3))))?;
        for p in &s.pedestrians {
            map.draw_series(std::iter::once(Circle::new((p.x, p.y), 4, BLACK.filled())))?;
        }
    }
    let t_max = r.trace.last().map(|s| s.t_s).unwrap_or(1.0).max(1.0);
    let v_max = r.trace.iter().map(|s| s.speed_mps).fold(1.0, f64::max) * 1.15;
    let mut speed = ChartBuilder::on(&right)
        .caption(
            "speed, coloured by the output driving; contact: red line",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..v_max)?;
    speed.configure_mesh().x_desc("time [s]").y_desc("speed [m/s]").draw()?;
    for w in r.trace.windows(2) {
        let c = output_colour(w[1].output);
        speed.draw_series(LineSeries::new(
            [(w[0].t_s, w[0].speed_mps), (w[1].t_s, w[1].speed_mps)],
            c.stroke_width(2),
        ))?;
    }
    for c in &r.contacts {
        speed.draw_series(LineSeries::new([(c.t_s, 0.0), (c.t_s, v_max)], RED.stroke_width(1)))?;
    }
    root.present()?;
    Ok(())
}
