//! Small geometry shared by the discretisation and the multibody code: the point type and the
//! rigid-transform helpers (4x4 homogeneous matrices, the skew matrix and its inverse).
use nalgebra::{Matrix3, Matrix4, Vector3};

/// A 3-D point or vector, metres.
pub type P3 = Vector3<f64>;

/// The 4x4 homogeneous transform of rotation `r` and translation `p`.
pub fn homogeneous(r: &Matrix3<f64>, p: &P3) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(p);
    m
}

/// The inverse of a rigid transform: [R^T, -R^T p].
pub fn rigid_inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r = m.fixed_view::<3, 3>(0, 0).transpose();
    let p = -(r * m.fixed_view::<3, 1>(0, 3));
    homogeneous(&r, &p)
}

/// The skew matrix `[a]x` of a vector: `[a]x b = a x b`.
pub fn skew(a: &P3) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// The vector of the antisymmetric part of a 3x3 matrix (the inverse of [`skew`]): an angular
/// velocity from dR/dt R^T.
pub fn vee(m: &Matrix3<f64>) -> P3 {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn rigid_inverse_inverts_and_vee_inverts_skew() {
        let r = *Rotation3::from_euler_angles(0.3, -0.7, 1.1).matrix();
        let x = homogeneous(&r, &P3::new(0.1, -0.2, 0.3));
        let e = (rigid_inverse(&x) * x - Matrix4::identity()).norm();
        assert!(e < 1e-14, "{e}");
        let a = P3::new(0.4, -1.5, 2.5);
        assert_eq!(vee(&skew(&a)), a);
        assert!(
            (skew(&a) * P3::new(1.0, 2.0, 3.0) - a.cross(&P3::new(1.0, 2.0, 3.0))).norm() < 1e-14
        );
    }
}
