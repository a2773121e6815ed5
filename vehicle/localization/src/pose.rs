//! The six pose parameters NDT optimises, and their rotation derivatives.
//!
//! `p = [x, y, z, roll, pitch, yaw]` with the rotation `R = Rx(roll) ·
//! Ry(pitch) · Rz(yaw)` (PCL's and Magnusson's convention, so the results
//! compare with `pcl::NormalDistributionsTransform` parameter by parameter).
//! For a level pose (roll = pitch = 0) `yaw` is the usual heading.
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6};

/// A pose as its six parameters.
pub type PoseParams = Vector6<f64>;

fn rx(a: f64, order: u8) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    match order {
        0 => Matrix3::new(1.0, 0.0, 0.0, 0.0, c, -s, 0.0, s, c),
        1 => Matrix3::new(0.0, 0.0, 0.0, 0.0, -s, -c, 0.0, c, -s),
        _ => Matrix3::new(0.0, 0.0, 0.0, 0.0, -c, s, 0.0, -s, -c),
    }
}

fn ry(a: f64, order: u8) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    match order {
        0 => Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        1 => Matrix3::new(-s, 0.0, c, 0.0, 0.0, 0.0, -c, 0.0, -s),
        _ => Matrix3::new(-c, 0.0, -s, 0.0, 0.0, 0.0, s, 0.0, -c),
    }
}

fn rz(a: f64, order: u8) -> Matrix3<f64> {
    let (s, c) = a.sin_cos();
    match order {
        0 => Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0),
        1 => Matrix3::new(-s, -c, 0.0, c, -s, 0.0, 0.0, 0.0, 0.0),
        _ => Matrix3::new(-c, s, 0.0, -s, -c, 0.0, 0.0, 0.0, 0.0),
    }
}

/// `R = Rx(roll) Ry(pitch) Rz(yaw)` differentiated `orders[k]` times in
/// angle `k` (0, 1 or 2 each).
fn rotation_derivative(p: &PoseParams, orders: [u8; 3]) -> Matrix3<f64> {
    rx(p[3], orders[0]) * ry(p[4], orders[1]) * rz(p[5], orders[2])
}

/// The rotation of `p`.
pub fn rotation(p: &PoseParams) -> Matrix3<f64> {
    rotation_derivative(p, [0, 0, 0])
}

/// The isometry of `p`.
pub fn isometry(p: &PoseParams) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(rotation(p));
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// The parameters of an isometry: the inverse of [`isometry`], with roll
/// and yaw in (-π, π] and pitch in [-π/2, π/2].
pub fn params(pose: &Isometry3<f64>) -> PoseParams {
    let r = pose.rotation.to_rotation_matrix().into_inner();
    // R = Rx Ry Rz: r02 = sin(pitch), r12 = -sin(roll) cos(pitch),
    // r22 = cos(roll) cos(pitch), r01 = -cos(pitch) sin(yaw), r00 = cos(pitch) cos(yaw).
    let pitch = r[(0, 2)].clamp(-1.0, 1.0).asin();
    let (roll, yaw) = if r[(0, 2)].abs() < 1.0 - 1e-12 {
        ((-r[(1, 2)]).atan2(r[(2, 2)]), (-r[(0, 1)]).atan2(r[(0, 0)]))
    } else {
        // Gimbal lock: only roll ± yaw is defined; put it all in yaw.
        (0.0, r[(1, 0)].atan2(r[(1, 1)]))
    };
    let t = pose.translation.vector;
    Vector6::new(t.x, t.y, t.z, roll, pitch, yaw)
}

/// The first and second derivatives of `R(p)` in the three angles, computed
/// once per pose and applied to every point.
#[derive(Debug, Clone)]
pub struct RotationDerivatives {
    /// `R` itself.
    pub r: Matrix3<f64>,
    /// `∂R/∂angle_k`, k = roll, pitch, yaw.
    pub first: [Matrix3<f64>; 3],
    /// `∂²R/∂angle_i∂angle_j`, symmetric, indexed `[i][j]`.
    pub second: [[Matrix3<f64>; 3]; 3],
}

impl RotationDerivatives {
    /// The derivatives at `p`.
    pub fn at(p: &PoseParams) -> Self {
        let unit = |k: usize| {
            let mut o = [0u8; 3];
            o[k] = 1;
            o
        };
        let first = [0, 1, 2].map(|k| rotation_derivative(p, unit(k)));
        let second = [0, 1, 2].map(|i| {
            [0, 1, 2].map(|j| {
                let mut o = unit(i);
                o[j] += 1;
                rotation_derivative(p, o)
            })
        });
        Self {
            r: rotation(p),
            first,
            second,
        }
    }

    /// `∂T(x)/∂p` for `T(x) = R x + t`: a 3×6 Jacobian as six columns.
    pub fn point_jacobian(&self, x: &Vector3<f64>) -> [Vector3<f64>; 6] {
        [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            self.first[0] * x,
            self.first[1] * x,
            self.first[2] * x,
        ]
    }

    /// `∂²T(x)/∂p_i∂p_j` for the angles (3 + i, 3 + j); every other second
    /// derivative of `T` is zero.
    pub fn point_hessian(&self, x: &Vector3<f64>) -> [[Vector3<f64>; 3]; 3] {
        [0, 1, 2].map(|i| [0, 1, 2].map(|j| self.second[i][j] * x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_invert_isometry() {
        let p = Vector6::new(1.0, -2.0, 0.5, 0.1, -0.2, 2.9);
        let q = params(&isometry(&p));
        assert!((p - q).norm() < 1e-12, "{p} vs {q}");
        let r = rotation(&p);
        let expected = Rotation3::from_axis_angle(&Vector3::x_axis(), p[3])
            * Rotation3::from_axis_angle(&Vector3::y_axis(), p[4])
            * Rotation3::from_axis_angle(&Vector3::z_axis(), p[5]);
        assert!((r - expected.into_inner()).norm() < 1e-12);
    }

    #[test]
    fn rotation_derivatives_match_finite_differences() {
        let p = Vector6::new(0.0, 0.0, 0.0, 0.3, -0.4, 1.1);
        let d = RotationDerivatives::at(&p);
        let h = 1e-6;
        for i in 0..3 {
            let mut a = p;
            let mut b = p;
            a[3 + i] += h;
            b[3 + i] -= h;
            let fd = (rotation(&a) - rotation(&b)) / (2.0 * h);
            assert!((fd - d.first[i]).norm() < 1e-8, "first {i}");
            for j in 0..3 {
                let fd2 = (RotationDerivatives::at(&a).first[j] - RotationDerivatives::at(&b).first[j]) / (2.0 * h);
                assert!((fd2 - d.second[i][j]).norm() < 1e-7, "second {i} {j}");
            }
        }
    }
}
