//! Timed trajectories of the planning model, the contract between the
//! planners that make them and the controllers that track them.
//!
//! State x = [x, y, ψ, v, δ, s]: rear-axle position (m), heading (rad),
//! speed (m/s), road-wheel angle (rad) and arc length along the reference
//! (m, ṡ = v, the LMPCC progress variable). Input u = [a, ω]: acceleration
//! (m/s²) and steering rate (rad/s).
use tandem_common::geometry::Vec2;

/// Number of states.
pub const NX: usize = 6;
/// Number of inputs.
pub const NU: usize = 2;

/// State vector.
pub type State = [f64; NX];
/// Input vector.
pub type Input = [f64; NU];

/// Index of each state.
pub mod ix {
    /// x, m.
    pub const X: usize = 0;
    /// y, m.
    pub const Y: usize = 1;
    /// Heading, rad.
    pub const PSI: usize = 2;
    /// Speed, m/s.
    pub const V: usize = 3;
    /// Road-wheel angle, rad.
    pub const DELTA: usize = 4;
    /// Progress along the reference, m.
    pub const S: usize = 5;
}

/// A timed state trajectory with the inputs between its states.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Time of `states[0]`, s.
    pub t0_s: f64,
    /// Step, s.
    pub dt_s: f64,
    /// States at t0 + k·dt.
    pub states: Vec<State>,
    /// Inputs (acceleration, steering rate) applied over each step.
    pub inputs: Vec<Input>,
}

impl Trajectory {
    /// Linearly interpolated state at time `t_s` (clamped to the ends).
    pub fn state_at(&self, t_s: f64) -> State {
        let n = self.states.len();
        if n == 0 {
            return [0.0; 6];
        }
        let x = ((t_s - self.t0_s) / self.dt_s).clamp(0.0, (n - 1) as f64);
        let i = (x.floor() as usize).min(n.saturating_sub(2));
        if n == 1 {
            return self.states[0];
        }
        let f = x - i as f64;
        std::array::from_fn(|j| self.states[i][j] + f * (self.states[i + 1][j] - self.states[i][j]))
    }

    /// Input applied at time `t_s` (zero outside).
    pub fn input_at(&self, t_s: f64) -> Input {
        let k = ((t_s - self.t0_s) / self.dt_s).floor();
        if k < 0.0 || self.inputs.is_empty() {
            return [0.0, 0.0];
        }
        self.inputs[(k as usize).min(self.inputs.len() - 1)]
    }

    /// Positions of the point `offset_m` ahead of the rear axle.
    pub fn points(&self, offset_m: f64) -> Vec<Vec2> {
        self.states
            .iter()
            .map(|x| Vec2::new(x[0] + offset_m * x[ix::PSI].cos(), x[1] + offset_m * x[ix::PSI].sin()))
            .collect()
    }
}
