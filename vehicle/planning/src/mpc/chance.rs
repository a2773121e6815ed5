//! The linearised Gaussian chance constraint of an ego disc and an obstacle.
//!
//! For an obstacle position o ~ N(μ, Σ) and a unit normal a pointing from μ
//! towards the ego disc centre p, requiring
//! aᵀ(p − μ) − r ≥ Φ⁻¹(1 − ε)·√(aᵀΣa)
//! makes the probability that the obstacle crosses the half-plane
//! {q : aᵀ(q − μ) ≥ aᵀ(p − μ) − r} exactly ε, which bounds the collision
//! probability P(‖p − o‖ < r) by ε (the disc of radius r around p lies in
//! that half-plane).
use crate::Cov2;
use tandem_common::geometry::Vec2;

/// Φ⁻¹(q), the standard normal quantile, for q in (0, 1).
///
/// Acklam's rational approximation: relative error below 1.2e-9, far
/// below anything the risk level ε is known to.
pub fn probit(q: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let q = q.clamp(1e-300, 1.0 - 1e-16);
    let tail = |r: f64| {
        (((((C[0] * r + C[1]) * r + C[2]) * r + C[3]) * r + C[4]) * r + C[5])
            / ((((D[0] * r + D[1]) * r + D[2]) * r + D[3]) * r + 1.0)
    };
    if q < 0.02425 {
        tail((-2.0 * q.ln()).sqrt())
    } else if q > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - q).ln()).sqrt())
    } else {
        let r = q - 0.5;
        let t = r * r;
        (((((A[0] * t + A[1]) * t + A[2]) * t + A[3]) * t + A[4]) * t + A[5]) * r
            / (((((B[0] * t + B[1]) * t + B[2]) * t + B[3]) * t + B[4]) * t + 1.0)
    }
}

/// The chance constraint's right-hand side margin r + Φ⁻¹(1 − ε)·√(aᵀΣa):
/// the distance along `a` the disc centre must keep from the mean.
pub fn margin(a: Vec2, cov: &Cov2, radius_m: f64, kappa: f64) -> f64 {
    radius_m + kappa * cov.quad(a).max(0.0).sqrt()
}

/// Unit normal from `mean` towards `towards`; `fallback` if they coincide.
pub fn normal(mean: Vec2, towards: Vec2, fallback: Vec2) -> Vec2 {
    let d = towards.minus(mean);
    let n = d.norm();
    if n > 1e-6 {
        d.scale(1.0 / n)
    } else {
        fallback
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn probit_known_values() {
        for (q, x) in [
            (0.5, 0.0),
            (0.95, 1.6448536269514722),
            (0.975, 1.959963984540054),
            (0.001, -3.090232306167813),
        ] {
            assert!((probit(q) - x).abs() < 1e-8, "{q}: {}", probit(q));
        }
    }
}
