//! Plots of a run: the driven path over the lane bounds, and speed over
//! time, both coloured by mode.
use plotters::prelude::*;
use std::path::Path;
use tandem_common::geometry::Vec2;
use tandem_common::msg::Mode;

/// One state sample of the run.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Vehicle time, s.
    pub t_s: f64,
    /// Position, m.
    pub p: Vec2,
    /// Speed, m/s.
    pub speed_mps: f64,
    /// Mode (`msg::Mode` as i32).
    pub mode: i32,
}

/// An event worth marking on both plots (a request, a hand-back).
#[derive(Debug, Clone)]
pub struct Mark {
    /// Vehicle time, s.
    pub t_s: f64,
    /// What happened.
    pub label: String,
}

fn mode_colour(mode: i32) -> RGBColor {
    match Mode::try_from(mode).unwrap_or(Mode::Unspecified) {
        Mode::Autonomous => RGBColor(31, 119, 180),
        Mode::Remote => RGBColor(255, 127, 14),
        Mode::SafeStop => RGBColor(214, 39, 40),
        Mode::AssistanceRequested => RGBColor(148, 103, 189),
        _ => RGBColor(127, 127, 127),
    }
}

fn register_font() -> anyhow::Result<()> {
    tandem_common::plot::register_font().map_err(|e| anyhow::anyhow!(e))
}

/// Writes a PNG with the path over `bounds` (lane bounds) and speed over
/// time, both coloured by mode, with `marks` on both (a dot on the path
/// where the car was, a line on the speed plot).
pub fn plot_run(
    out: &Path,
    title: &str,
    bounds: &[Vec<Vec2>],
    samples: &[Sample],
    marks: &[Mark],
) -> anyhow::Result<()> {
    register_font()?;
    let root = BitMapBackend::new(out, (1400, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 22))?;
    let (left, right) = root.split_horizontally(700);

    let pts = bounds.iter().flatten().chain(samples.iter().map(|s| &s.p));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for p in pts {
        (x0, x1, y0, y1) = (x0.min(p.x), x1.max(p.x), y0.min(p.y), y1.max(p.y));
    }
    // Equal scale on both axes.
    let span = (x1 - x0).max(y1 - y0) + 4.0;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let mut map = ChartBuilder::on(&left)
        .caption("path (lane bounds grey)", ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(cx - span / 2.0..cx + span / 2.0, cy - span / 2.0..cy + span / 2.0)?;
    map.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    for b in bounds {
        map.draw_series(LineSeries::new(b.iter().map(|p| (p.x, p.y)), RGBColor(160, 160, 160)))?;
    }
    for w in samples.windows(2) {
        map.draw_series(LineSeries::new(
            [(w[0].p.x, w[0].p.y), (w[1].p.x, w[1].p.y)],
            mode_colour(w[0].mode).stroke_width(3),
        ))?;
    }

    let at = |t: f64| {
        samples
            .iter()
            .min_by(|a, b| (a.t_s - t).abs().total_cmp(&(b.t_s - t).abs()))
    };
    for m in marks {
        if let Some(s) = at(m.t_s) {
            map.draw_series([Circle::new((s.p.x, s.p.y), 6, BLACK.filled())])?;
            map.draw_series([Text::new(m.label.clone(), (s.p.x, s.p.y), ("sans-serif", 14))])?;
        }
    }

    let t_max = samples.last().map(|s| s.t_s).unwrap_or(1.0).max(1.0);
    let v_max = samples.iter().map(|s| s.speed_mps).fold(1.0, f64::max) * 1.1;
    let mut speed = ChartBuilder::on(&right)
        .caption(
            "speed (blue autonomous, purple asking for help, orange remote, red SafeStop)",
            ("sans-serif", 16),
        )
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0.0..t_max, 0.0..v_max)?;
    speed
        .configure_mesh()
        .x_desc("vehicle time [s]")
        .y_desc("speed [m/s]")
        .draw()?;
    for w in samples.windows(2) {
        speed.draw_series(LineSeries::new(
            [(w[0].t_s, w[0].speed_mps), (w[1].t_s, w[1].speed_mps)],
            mode_colour(w[0].mode).stroke_width(2),
        ))?;
    }
    for (i, m) in marks.iter().enumerate() {
        speed.draw_series(LineSeries::new([(m.t_s, 0.0), (m.t_s, v_max)], BLACK.stroke_width(1)))?;
        // Staggered: marks a second apart would print over each other.
        let y = v_max * (0.95 - 0.06 * (i % 3) as f64);
        speed.draw_series([Text::new(m.label.clone(), (m.t_s, y), ("sans-serif", 14))])?;
    }
    root.present()?;
    Ok(())
}
