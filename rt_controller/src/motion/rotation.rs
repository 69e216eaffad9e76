//! Rotation-vector calculus used by the trajectory generator's parametrisation
//! `R = R_ref · exp(r)`.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use osil_shared::se3::skew;

/// The right Jacobian of SO(3): body angular velocity `ω = J_r(r)·ṙ` for `R = R_ref·exp(r)`.
pub fn right_jacobian(r: &Vector3<f64>) -> Matrix3<f64> {
    let theta2 = r.norm_squared();
    let k = skew(r);
    if theta2 < 1e-12 {
        return Matrix3::identity() - 0.5 * k + k * k / 6.0;
    }
    let theta = theta2.sqrt();
    Matrix3::identity() - (1.0 - theta.cos()) / theta2 * k
        + (theta - theta.sin()) / (theta2 * theta) * k * k
}

/// Body angular velocity and acceleration of `R_ref·exp(r(t))` given `r, ṙ, r̈`.
pub fn body_rates(
    r: &Vector3<f64>,
    r_dot: &Vector3<f64>,
    r_ddot: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    const H: f64 = 1e-5;
    let j = right_jacobian(r);
    let j_dot = (right_jacobian(&(r + r_dot * H)) - right_jacobian(&(r - r_dot * H))) / (2.0 * H);
    (j * r_dot, j * r_ddot + j_dot * r_dot)
}

/// `exp(r)` as a unit quaternion.
pub fn exp(r: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*r)
}

/// `log(q)` as a rotation vector with angle in [0, π].
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn right_jacobian_gives_the_body_angular_velocity() {
        let r = Vector3::new(0.4, -0.7, 1.1);
        let r_dot = Vector3::new(0.3, 0.2, -0.5);
        let h = 1e-6;
        let q0 = exp(&r);
        let q1 = exp(&(r + r_dot * h));
        let numeric = log(&(q0.inverse() * q1)) / h;
        assert!((right_jacobian(&r) * r_dot - numeric).norm() < 1e-5);
        assert!((right_jacobian(&Vector3::zeros()) - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn body_acceleration_matches_finite_differences() {
        let r = Vector3::new(0.4, -0.7, 1.1);
        let r_dot = Vector3::new(0.3, 0.2, -0.5);
        let r_ddot = Vector3::new(-1.0, 0.5, 0.2);
        let h = 1e-4;
        let at = |t: f64| {
            body_rates(
                &(r + r_dot * t + r_ddot * t * t / 2.0),
                &(r_dot + r_ddot * t),
                &r_ddot,
            )
            .0
        };
        let numeric = (at(h) - at(-h)) / (2.0 * h);
        assert!((body_rates(&r, &r_dot, &r_ddot).1 - numeric).norm() < 1e-5);
    }
}
