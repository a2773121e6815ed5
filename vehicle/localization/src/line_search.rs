//! The More–Thuente line search (Moré & Thuente, "Line search algorithms
//! with guaranteed sufficient decrease", ACM TOMS 1994), as NDT uses it:
//! find a step `a` in `[a_min, a_max]` along a descent direction with
//! sufficient decrease, `φ(a) ≤ φ(0) + μ a φ'(0)`, and curvature,
//! `|φ'(a)| ≤ η |φ'(0)|`, using safeguarded cubic and quadratic
//! interpolation.
//!
//! Until a point with `ψ(a) ≤ 0` and `φ'(a) ≥ 0` is seen, the search works on
//! the auxiliary `ψ(a) = φ(a) − φ(0) − μ a φ'(0)` (the paper's first stage),
//! then on `φ` itself.

/// The constants of the search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSearch {
    /// Sufficient decrease constant μ (1e-4).
    pub mu: f64,
    /// Curvature constant η (0.9).
    pub eta: f64,
    /// Function evaluations at most (10).
    pub max_evaluations: usize,
}

impl Default for LineSearch {
    /// The constants NDT implementations use (PCL, Autoware's `ndt_omp`).
    fn default() -> Self {
        Self {
            mu: 1e-4,
            eta: 0.9,
            max_evaluations: 10,
        }
    }
}

/// The chosen step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Step length.
    pub a: f64,
    /// How many times φ was evaluated.
    pub evaluations: usize,
}

/// An end of the interval of uncertainty: step, function value, slope.
#[derive(Debug, Clone, Copy)]
struct End {
    a: f64,
    f: f64,
    g: f64,
}

impl LineSearch {
    /// Searches `φ` (returning value and slope at a step) from `a_init`,
    /// given `φ(0) = phi0` and `φ'(0) = dphi0 < 0`. The last evaluation is
    /// at the returned step.
    pub fn search(
        &self,
        phi0: f64,
        dphi0: f64,
        a_init: f64,
        a_min: f64,
        a_max: f64,
        mut phi: impl FnMut(f64) -> (f64, f64),
    ) -> Step {
        let psi = |a: f64, f: f64| f - phi0 - self.mu * a * dphi0;
        let dpsi = |g: f64| g - self.mu * dphi0;
        // The interval starts as the point 0, in ψ terms.
        let mut lo = End {
            a: 0.0,
            f: 0.0,
            g: dpsi(dphi0),
        };
        let mut hi = lo;
        let mut bracketed = false;
        let mut first_stage = true;
        let mut a = a_init.clamp(a_min, a_max);
        let mut evaluations = 0;
        loop {
            let (f, g) = phi(a);
            evaluations += 1;
            let sufficient = psi(a, f) <= 0.0;
            if sufficient && g.abs() <= self.eta * dphi0.abs() {
                break;
            }
            // At a bound and the function asks to go past it: stop there.
            if (a >= a_max && sufficient && g < 0.0) || (a <= a_min && (!sufficient || g >= 0.0)) {
                break;
            }
            if evaluations >= self.max_evaluations {
                break;
            }
            if first_stage && sufficient && g >= 0.0 {
                first_stage = false;
                // The stored ends move from ψ to φ.
                for e in [&mut lo, &mut hi] {
                    e.f += phi0 + self.mu * e.a * dphi0;
                    e.g += self.mu * dphi0;
                }
            }
            let t = if first_stage {
                End {
                    a,
                    f: psi(a, f),
                    g: dpsi(g),
                }
            } else {
                End { a, f, g }
            };
            let next = trial(lo, hi, t, bracketed, a_min, a_max);
            // The updating rules of the interval (U1–U3).
            if t.f > lo.f {
                hi = t;
                bracketed = true;
            } else if t.g * (lo.a - t.a) < 0.0 {
                hi = lo;
                lo = t;
                bracketed = true;
            } else {
                lo = t;
            }
            if bracketed && (hi.a - lo.a).abs() <= 1e-12 * hi.a.abs().max(1.0) {
                break;
            }
            a = next.clamp(a_min, a_max);
            if a == t.a {
                break;
            }
        }
        Step { a, evaluations }
    }
}

/// The minimiser of the cubic through (a, fa, ga) and (b, fb, gb).
fn cubic_minimiser(a: f64, fa: f64, ga: f64, b: f64, fb: f64, gb: f64) -> f64 {
    let theta = 3.0 * (fa - fb) / (b - a) + ga + gb;
    let s = theta.abs().max(ga.abs()).max(gb.abs());
    let d = (theta / s).powi(2) - (ga / s) * (gb / s);
    let mut gamma = s * d.max(0.0).sqrt();
    if b < a {
        gamma = -gamma;
    }
    let p = gamma - ga + theta;
    let q = gamma - ga + gamma + gb;
    if q == 0.0 {
        return 0.5 * (a + b);
    }
    a + p / q * (b - a)
}

/// The minimiser of the quadratic through (a, fa, ga) and (b, fb).
fn quadratic_minimiser(a: f64, fa: f64, ga: f64, b: f64, fb: f64) -> f64 {
    let denom = (fb - fa) / (b - a) - ga;
    if denom == 0.0 {
        return b;
    }
    a - 0.5 * ga * (b - a) / denom
}

/// The minimiser of the quadratic with slopes ga at a and gb at b (secant).
fn secant(a: f64, ga: f64, b: f64, gb: f64) -> f64 {
    if ga == gb {
        return b;
    }
    a + ga / (ga - gb) * (b - a)
}

/// The next trial step (the paper's four cases).
fn trial(lo: End, hi: End, t: End, bracketed: bool, a_min: f64, a_max: f64) -> f64 {
    if t.f > lo.f {
        // Case 1: a higher value; the minimiser is between lo and t.
        let c = cubic_minimiser(lo.a, lo.f, lo.g, t.a, t.f, t.g);
        let q = quadratic_minimiser(lo.a, lo.f, lo.g, t.a, t.f);
        return if (c - lo.a).abs() < (q - lo.a).abs() {
            c
        } else {
            0.5 * (c + q)
        };
    }
    if t.g * lo.g < 0.0 {
        // Case 2: the slopes change sign.
        let c = cubic_minimiser(lo.a, lo.f, lo.g, t.a, t.f, t.g);
        let s = secant(lo.a, lo.g, t.a, t.g);
        return if (c - t.a).abs() >= (s - t.a).abs() { c } else { s };
    }
    if t.g.abs() <= lo.g.abs() {
        // Case 3: the slope shrinks in magnitude without changing sign.
        let c = cubic_minimiser(lo.a, lo.f, lo.g, t.a, t.f, t.g);
        let s = secant(lo.a, lo.g, t.a, t.g);
        let towards = if bracketed {
            hi.a
        } else if t.a > lo.a {
            a_max
        } else {
            a_min
        };
        let pick = if (c - t.a).abs() < (s - t.a).abs() { c } else { s };
        let limit = t.a + 0.66 * (towards - t.a);
        return if t.a > lo.a { pick.min(limit) } else { pick.max(limit) };
    }
    // Case 4: the slope does not shrink: step to the far end.
    if bracketed {
        cubic_minimiser(hi.a, hi.f, hi.g, t.a, t.f, t.g)
    } else if t.a > lo.a {
        a_max
    } else {
        a_min
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// φ(a) = (a − 0.3)², searched from a = 1 on [0.001, 2]: a step with
    /// sufficient decrease and curvature, found in few evaluations.
    #[test]
    fn finds_a_wolfe_step_on_a_quadratic() {
        let ls = LineSearch::default();
        let f = |a: f64| ((a - 0.3).powi(2), 2.0 * (a - 0.3));
        let (f0, g0) = f(0.0);
        let step = ls.search(f0, g0, 1.0, 0.001, 2.0, f);
        let (fa, ga) = f(step.a);
        assert!(fa <= f0 + ls.mu * step.a * g0);
        assert!(ga.abs() <= ls.eta * g0.abs());
        assert!(step.evaluations <= 3, "{step:?}");
    }

    /// A step too long for a narrow valley is shortened; a step capped by
    /// `a_max` while the function still falls stops at the cap.
    #[test]
    fn shortens_and_respects_the_cap() {
        let ls = LineSearch::default();
        let f = |a: f64| {
            (
                (a - 0.05).powi(2) - (a * 40.0).cos() * 1e-4,
                2.0 * (a - 0.05) + 40.0 * (a * 40.0).sin() * 1e-4,
            )
        };
        let (f0, g0) = f(0.0);
        let step = ls.search(f0, g0, 1.0, 1e-4, 1.0, f);
        assert!(f(step.a).0 < f0);
        assert!((step.a - 0.05).abs() < 0.03, "{step:?}");
        let g = |a: f64| (-a, -1.0);
        let capped = ls.search(0.0, -1.0, 0.5, 1e-4, 0.1, g);
        assert_eq!(capped.a, 0.1);
        assert_eq!(capped.evaluations, 1);
    }
}
