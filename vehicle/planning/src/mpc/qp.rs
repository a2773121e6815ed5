//! Sparse QP assembly for clarabel: triplets summed into compressed columns,
//! equality rows then inequality rows (A x + s = b, s in {0} or ≥ 0).
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// A QP under construction: minimise ½xᵀPx + qᵀx subject to rows.
#[derive(Debug, Default)]
pub struct QpBuilder {
    n: usize,
    p: Vec<(usize, usize, f64)>,
    q: Vec<f64>,
    eq: Vec<(Vec<(usize, f64)>, f64)>,
    ineq: Vec<(Vec<(usize, f64)>, f64)>,
}

/// Solver outcome.
#[derive(Debug, Clone)]
pub struct QpSolution {
    /// Primal solution.
    pub x: Vec<f64>,
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Clarabel's own solve time, s.
    pub solve_time_s: f64,
}

impl QpSolution {
    /// Solved to full or reduced accuracy.
    pub fn ok(&self) -> bool {
        matches!(self.status, SolverStatus::Solved | SolverStatus::AlmostSolved)
    }
}

fn csc(rows: usize, cols: usize, mut t: Vec<(usize, usize, f64)>) -> CscMatrix<f64> {
    t.sort_by_key(|&(r, c, _)| (c, r));
    let mut colptr = vec![0usize; cols + 1];
    let mut rowval = Vec::with_capacity(t.len());
    let mut nzval: Vec<f64> = Vec::with_capacity(t.len());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in t {
        if last == Some((r, c)) {
            *nzval.last_mut().expect("entry") += v;
            continue;
        }
        rowval.push(r);
        nzval.push(v);
        colptr[c + 1] += 1;
        last = Some((r, c));
    }
    for c in 0..cols {
        colptr[c + 1] += colptr[c];
    }
    CscMatrix::new(rows, cols, colptr, rowval, nzval)
}

impl QpBuilder {
    /// An empty QP in `n` variables.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            q: vec![0.0; n],
            ..Default::default()
        }
    }

    /// Adds w·(gᵀx + c)² to the cost.
    pub fn add_square(&mut self, w: f64, g: &[(usize, f64)], c: f64) {
        for &(i, gi) in g {
            for &(j, gj) in g {
                if i <= j {
                    // ½xᵀPx with P = 2w·ggᵀ; clarabel takes the upper triangle.
                    self.p.push((i, j, 2.0 * w * gi * gj));
                }
            }
            self.q[i] += 2.0 * w * c * gi;
        }
    }

    /// Adds w·x_i to the cost.
    pub fn add_linear(&mut self, i: usize, w: f64) {
        self.q[i] += w;
    }

    /// Adds the row gᵀx = b.
    pub fn eq(&mut self, g: Vec<(usize, f64)>, b: f64) {
        self.eq.push((g, b));
    }

    /// Adds the row gᵀx ≤ b.
    pub fn le(&mut self, g: Vec<(usize, f64)>, b: f64) {
        self.ineq.push((g, b));
    }

    /// Number of (equality, inequality) rows.
    pub fn rows(&self) -> (usize, usize) {
        (self.eq.len(), self.ineq.len())
    }

    /// Solves with clarabel (the builder stays, so rows can be added and
    /// the QP solved again).
    pub fn solve(&self, settings: DefaultSettings<f64>) -> QpSolution {
        let (ne, ni) = (self.eq.len(), self.ineq.len());
        let mut a = Vec::new();
        let mut b = Vec::with_capacity(ne + ni);
        for (r, (g, rhs)) in self.eq.iter().chain(self.ineq.iter()).enumerate() {
            for &(c, v) in g {
                a.push((r, c, v));
            }
            b.push(*rhs);
        }
        let p = csc(self.n, self.n, self.p.clone());
        let a = csc(ne + ni, self.n, a);
        let cones = [SupportedConeT::ZeroConeT(ne), SupportedConeT::NonnegativeConeT(ni)];
        match DefaultSolver::new(&p, &self.q, &a, &b, &cones, settings) {
            Ok(mut s) => {
                s.solve();
                QpSolution {
                    x: s.solution.x.clone(),
                    status: s.solution.status,
                    iterations: s.solution.iterations,
                    solve_time_s: s.solution.solve_time,
                }
            }
            Err(_) => QpSolution {
                x: vec![0.0; self.n],
                status: SolverStatus::NumericalError,
                iterations: 0,
                solve_time_s: 0.0,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_qp() {
        // min (x0 − 1)² + (x1 − 2)² s.t. x0 + x1 = 2, x1 ≤ 0.8 → x = (1.2, 0.8).
        let mut qp = QpBuilder::new(2);
        qp.add_square(1.0, &[(0, 1.0)], -1.0);
        qp.add_square(1.0, &[(1, 1.0)], -2.0);
        qp.eq(vec![(0, 1.0), (1, 1.0)], 2.0);
        qp.le(vec![(1, 1.0)], 0.8);
        let s = qp.solve(DefaultSettings {
            verbose: false,
            ..Default::default()
        });
        assert!(s.ok());
        assert!((s.x[0] - 1.2).abs() < 1e-6 && (s.x[1] - 0.8).abs() < 1e-6, "{:?}", s.x);
    }

    #[test]
    fn cross_terms() {
        // min (x0 + x1 − 3)² + 0.01(x0² + x1²): symmetric optimum x0 = x1 ≈ 1.5.
        let mut qp = QpBuilder::new(2);
        qp.add_square(1.0, &[(0, 1.0), (1, 1.0)], -3.0);
        qp.add_square(0.01, &[(0, 1.0)], 0.0);
        qp.add_square(0.01, &[(1, 1.0)], 0.0);
        let s = qp.solve(DefaultSettings {
            verbose: false,
            ..Default::default()
        });
        assert!(
            (s.x[0] - s.x[1]).abs() < 1e-6 && (s.x[0] - 1.4925).abs() < 1e-3,
            "{:?}",
            s.x
        );
    }
}
