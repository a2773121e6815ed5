//! Cubic splines in time: smoothing a guidance path through its graph nodes
//! and resampling it at the MPC's steps.
//!
//! x(t) and y(t) are natural cubic splines (zero second derivative at both
//! ends), either through the path's nodes (interior nodes closer in time
//! than a minimum gap to the previous kept node dropped first, which removes
//! the kinks a visibility graph makes when two nodes are nearly
//! simultaneous) or through the piecewise-linear path sampled at uniform
//! times, which overshoots less the closer the knots.
use tandem_common::geometry::Vec2;

/// A natural cubic spline y(t) through strictly increasing knots.
#[derive(Debug, Clone, PartialEq)]
pub struct CubicSpline {
    t: Vec<f64>,
    // y(t) = a + b·h + c·h² + d·h³ with h = t - t_i on [t_i, t_i+1].
    a: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    d: Vec<f64>,
}

impl CubicSpline {
    /// The natural cubic spline through (t_i, y_i); `None` unless there are
    /// at least two knots, as many values as knots, and the knots strictly
    /// increase.
    pub fn natural(t: &[f64], y: &[f64]) -> Option<Self> {
        let n = t.len();
        if n < 2 || y.len() != n || !t.windows(2).all(|w| w[1] > w[0]) {
            return None;
        }
        let h: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
        // Second derivatives m_i with m_0 = m_{n-1} = 0: tridiagonal system
        // h_{i-1} m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_i m_{i+1} = rhs_i.
        let mut m = vec![0.0; n];
        if n > 2 {
            let k = n - 2;
            let mut diag = vec![0.0; k];
            let mut upper = vec![0.0; k];
            let mut rhs = vec![0.0; k];
            for j in 0..k {
                let i = j + 1;
                diag[j] = 2.0 * (h[i - 1] + h[i]);
                upper[j] = h[i];
                rhs[j] = 6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]);
            }
            // Thomas algorithm (the matrix is strictly diagonally dominant).
            for j in 1..k {
                let w = h[j] / diag[j - 1];
                diag[j] -= w * upper[j - 1];
                rhs[j] -= w * rhs[j - 1];
            }
            m[k] = rhs[k - 1] / diag[k - 1];
            for j in (0..k - 1).rev() {
                m[j + 1] = (rhs[j] - upper[j] * m[j + 2]) / diag[j];
            }
        }
        let mut a = Vec::with_capacity(n - 1);
        let mut b = Vec::with_capacity(n - 1);
        let mut c = Vec::with_capacity(n - 1);
        let mut d = Vec::with_capacity(n - 1);
        for i in 0..n - 1 {
            a.push(y[i]);
            b.push((y[i + 1] - y[i]) / h[i] - h[i] * (2.0 * m[i] + m[i + 1]) / 6.0);
            c.push(m[i] / 2.0);
            d.push((m[i + 1] - m[i]) / (6.0 * h[i]));
        }
        Some(Self {
            t: t.to_vec(),
            a,
            b,
            c,
            d,
        })
    }

    /// Value at `t`; the end cubics extend beyond the knots.
    pub fn eval(&self, t: f64) -> f64 {
        let i = match self.t.binary_search_by(|v| v.total_cmp(&t)) {
            Ok(i) => i,
            Err(i) => i.saturating_sub(1),
        }
        .min(self.a.len() - 1);
        let h = t - self.t[i];
        self.a[i] + h * (self.b[i] + h * (self.c[i] + h * self.d[i]))
    }
}

/// Piecewise-linear interpolation of the (time, position) `nodes` (times
/// increasing) at `times`, clamped to the first and last node.
pub fn linear_resample(nodes: &[(f64, Vec2)], times: &[f64]) -> Vec<Vec2> {
    times
        .iter()
        .map(|&t| {
            if nodes.len() == 1 || t <= nodes[0].0 {
                return nodes[0].1;
            }
            let i = nodes.partition_point(|(tn, _)| *tn <= t);
            if i >= nodes.len() {
                return nodes[nodes.len() - 1].1;
            }
            let ((ta, pa), (tb, pb)) = (nodes[i - 1], nodes[i]);
            let u = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
            pa.plus(pb.minus(pa).scale(u))
        })
        .collect()
}

/// Natural cubic splines x(t), y(t) through `nodes` (times increasing),
/// evaluated at `times`. Interior nodes closer than `min_gap_s` in time to
/// the previously kept node, or to the last node, are dropped before
/// fitting. Falls back to [`linear_resample`] if fewer than three nodes
/// remain.
pub fn spline_resample(nodes: &[(f64, Vec2)], times: &[f64], min_gap_s: f64) -> Vec<Vec2> {
    if nodes.len() < 3 {
        return linear_resample(nodes, times);
    }
    let end = nodes[nodes.len() - 1];
    let mut kept = vec![nodes[0]];
    for &n in &nodes[1..nodes.len() - 1] {
        if n.0 - kept[kept.len() - 1].0 >= min_gap_s && end.0 - n.0 >= min_gap_s {
            kept.push(n);
        }
    }
    kept.push(end);
    if kept.len() < 3 {
        return linear_resample(nodes, times);
    }
    let t: Vec<f64> = kept.iter().map(|n| n.0).collect();
    let xs: Vec<f64> = kept.iter().map(|n| n.1.x).collect();
    let ys: Vec<f64> = kept.iter().map(|n| n.1.y).collect();
    match (CubicSpline::natural(&t, &xs), CubicSpline::natural(&t, &ys)) {
        (Some(sx), Some(sy)) => times.iter().map(|&tk| Vec2::new(sx.eval(tk), sy.eval(tk))).collect(),
        _ => linear_resample(nodes, times),
    }
}

/// Natural cubic splines x(t), y(t) through the piecewise-linear path
/// `nodes` sampled every (about) `spacing_s` from its first to its last
/// time, evaluated at `times`: the closer the knots, the closer to the
/// linear path (less overshoot) and the sharper its corners.
pub fn spline_resample_uniform(nodes: &[(f64, Vec2)], times: &[f64], spacing_s: f64) -> Vec<Vec2> {
    let (t0, t1) = (nodes[0].0, nodes[nodes.len() - 1].0);
    if spacing_s.is_nan() || spacing_s <= 0.0 || t1 <= t0 {
        return linear_resample(nodes, times);
    }
    let n = ((t1 - t0) / spacing_s).ceil().max(1.0) as usize;
    let knots: Vec<f64> = (0..=n).map(|i| t0 + (t1 - t0) * i as f64 / n as f64).collect();
    let pts = linear_resample(nodes, &knots);
    let xs: Vec<f64> = pts.iter().map(|p| p.x).collect();
    let ys: Vec<f64> = pts.iter().map(|p| p.y).collect();
    match (CubicSpline::natural(&knots, &xs), CubicSpline::natural(&knots, &ys)) {
        (Some(sx), Some(sy)) => times.iter().map(|&tk| Vec2::new(sx.eval(tk), sy.eval(tk))).collect(),
        _ => linear_resample(nodes, times),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_spline_interpolates_and_reproduces_lines() {
        let t = [0.0, 0.5, 2.0, 3.0, 7.0];
        let y: Vec<f64> = t.iter().map(|t| 3.0 - 2.0 * t).collect();
        let s = CubicSpline::natural(&t, &y).unwrap();
        for x in [0.0, 0.1, 1.3, 2.0, 5.5, 7.0] {
            assert!((s.eval(x) - (3.0 - 2.0 * x)).abs() < 1e-12, "{x}");
        }
        let y = [0.0, 1.0, -1.0, 2.0, 0.0];
        let s = CubicSpline::natural(&t, &y).unwrap();
        for (ti, yi) in t.iter().zip(y) {
            assert!((s.eval(*ti) - yi).abs() < 1e-12);
        }
        // Natural end conditions: the second derivative vanishes at the ends.
        let d2 = |x: f64| (s.eval(x + 1e-4) - 2.0 * s.eval(x) + s.eval(x - 1e-4)) / 1e-8;
        assert!(d2(1e-4).abs() < 1e-2 && d2(7.0 - 1e-4).abs() < 1e-2);
        assert!(CubicSpline::natural(&[0.0, 0.0], &[1.0, 2.0]).is_none());
    }

    #[test]
    fn resampling_hits_the_ends_and_drops_close_knots() {
        let nodes = [
            (0.0, Vec2::new(0.0, 0.0)),
            (1.0, Vec2::new(5.0, 1.0)),
            (1.05, Vec2::new(5.3, 1.0)),
            (4.0, Vec2::new(20.0, 0.0)),
        ];
        let times: Vec<f64> = (0..=20).map(|k| k as f64 * 0.2).collect();
        let lin = linear_resample(&nodes, &times);
        assert_eq!(lin[0], nodes[0].1);
        assert_eq!(lin[20], nodes[3].1);
        assert!(lin[5].dist(Vec2::new(5.0, 1.0)) < 1e-12);
        let sp = spline_resample(&nodes, &times, 0.3);
        assert_eq!(sp[0], nodes[0].1);
        assert!(sp[20].dist(nodes[3].1) < 1e-9);
        assert!(sp[5].dist(Vec2::new(5.0, 1.0)) < 1e-9);
        // Uniform knots: closer knots stay closer to the linear path.
        let dev = |spacing: f64| {
            let u = spline_resample_uniform(&nodes, &times, spacing);
            assert_eq!(u[0], nodes[0].1);
            assert!(u[20].dist(nodes[3].1) < 1e-9);
            u.iter().zip(&lin).map(|(a, b)| a.dist(*b)).fold(0.0, f64::max)
        };
        assert!(dev(0.5) < dev(2.0), "{} {}", dev(0.5), dev(2.0));
        assert!(dev(0.2) < 1e-9, "knots at every sample reproduce the linear path");
    }
}
