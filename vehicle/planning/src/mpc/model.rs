//! Kinematic bicycle about the rear axle with a path-progress state, its RK4
//! discretisation and the Jacobians the SQP linearises with.
//!
//! State x = [x, y, ψ, v, δ, s]: rear-axle position (m), heading (rad),
//! speed (m/s), road-wheel angle (rad) and arc length along the reference
//! (m, ṡ = v, the LMPCC progress variable). Input u = [a, ω]: acceleration
//! (m/s²) and steering rate (rad/s).

pub use tandem_types::trajectory::{ix, Input, State, NU, NX};

/// The kinematic bicycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bicycle {
    /// Wheelbase, m.
    pub wheelbase_m: f64,
}

impl Bicycle {
    fn deriv(&self, x: &State, u: &Input) -> State {
        let (psi, v, delta) = (x[ix::PSI], x[ix::V], x[ix::DELTA]);
        [
            v * psi.cos(),
            v * psi.sin(),
            v * delta.tan() / self.wheelbase_m,
            u[0],
            u[1],
            v,
        ]
    }

    /// One RK4 step of `dt_s`.
    pub fn step(&self, x: &State, u: &Input, dt_s: f64) -> State {
        let add = |a: &State, k: &State, h: f64| -> State { std::array::from_fn(|i| a[i] + h * k[i]) };
        let k1 = self.deriv(x, u);
        let k2 = self.deriv(&add(x, &k1, 0.5 * dt_s), u);
        let k3 = self.deriv(&add(x, &k2, 0.5 * dt_s), u);
        let k4 = self.deriv(&add(x, &k3, dt_s), u);
        std::array::from_fn(|i| x[i] + dt_s / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]))
    }

    /// Jacobians (A = ∂f/∂x, B = ∂f/∂u) of [`Bicycle::step`] at (x, u), by
    /// central differences: exact enough for the SQP (error ~1e-10) and free
    /// of hand-derived RK4 chain rules.
    pub fn jacobians(&self, x: &State, u: &Input, dt_s: f64) -> ([[f64; NX]; NX], [[f64; NU]; NX]) {
        const H: f64 = 1e-6;
        let mut a = [[0.0; NX]; NX];
        let mut b = [[0.0; NU]; NX];
        for j in 0..NX {
            let (mut xp, mut xm) = (*x, *x);
            xp[j] += H;
            xm[j] -= H;
            let (fp, fm) = (self.step(&xp, u, dt_s), self.step(&xm, u, dt_s));
            for i in 0..NX {
                a[i][j] = (fp[i] - fm[i]) / (2.0 * H);
            }
        }
        for j in 0..NU {
            let (mut up, mut um) = (*u, *u);
            up[j] += H;
            um[j] -= H;
            let (fp, fm) = (self.step(x, &up, dt_s), self.step(x, &um, dt_s));
            for i in 0..NX {
                b[i][j] = (fp[i] - fm[i]) / (2.0 * H);
            }
        }
        (a, b)
    }

    /// Rolls `inputs` out from `x0`: N inputs give N + 1 states.
    pub fn rollout(&self, x0: &State, inputs: &[Input], dt_s: f64) -> Vec<State> {
        let mut xs = Vec::with_capacity(inputs.len() + 1);
        xs.push(*x0);
        for u in inputs {
            let next = self.step(xs.last().expect("non-empty"), u, dt_s);
            xs.push(next);
        }
        xs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_circle() {
        let m = Bicycle { wheelbase_m: 2.7 };
        let x = m.step(&[0.0, 0.0, 0.0, 2.0, 0.0, 0.0], &[0.5, 0.0], 0.2);
        assert!((x[ix::X] - (0.4 + 0.5 * 0.5 * 0.04)).abs() < 1e-12 && x[ix::Y].abs() < 1e-12);
        assert!((x[ix::S] - x[ix::X]).abs() < 1e-12);
        // Constant steering: yaw rate v tanδ / L.
        let d: f64 = 0.2;
        let xs = m.rollout(&[0.0, 0.0, 0.0, 3.0, d, 0.0], &[[0.0, 0.0]; 10], 0.1);
        let want = 3.0 * d.tan() / 2.7 * 1.0;
        assert!((xs[10][ix::PSI] - want).abs() < 1e-9);
    }

    #[test]
    fn jacobians_match_differences() {
        let m = Bicycle { wheelbase_m: 2.7 };
        let x = [1.0, 2.0, 0.3, 2.5, 0.1, 4.0];
        let u = [0.4, -0.05];
        let (a, b) = m.jacobians(&x, &u, 0.2);
        let mut xp = x;
        xp[ix::PSI] += 1e-4;
        let f0 = m.step(&x, &u, 0.2);
        let f1 = m.step(&xp, &u, 0.2);
        for i in 0..NX {
            assert!(((f1[i] - f0[i]) / 1e-4 - a[i][ix::PSI]).abs() < 1e-3);
        }
        assert!((b[ix::V][0] - 0.2).abs() < 1e-8 && (b[ix::DELTA][1] - 0.2).abs() < 1e-8);
    }
}
