//! SE(3) helpers on nalgebra: Franka matrix conversions, rigidity checks, the hand-eye
//! mapping of a camera correction, and the distances the method reports.

use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};

/// The identity pose in Franka's column-major layout.
pub const IDENTITY_FRANKA: [f64; 16] = [
    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
];

/// Largest deviation of `RᵀR` from the identity that still counts as a rotation.
pub const ORTHOGONALITY_TOLERANCE: f64 = 1e-6;

/// Why a 4×4 matrix is not a rigid transform.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RigidityError {
    /// Some entry is NaN or infinite.
    #[error("matrix has a non-finite entry")]
    NonFinite,
    /// The last row is not `[0, 0, 0, 1]`.
    #[error("matrix is not homogeneous (last row is not 0 0 0 1)")]
    NotHomogeneous,
    /// `RᵀR` differs from the identity by more than [`ORTHOGONALITY_TOLERANCE`].
    #[error("rotation block is not orthonormal (max |RᵀR − I| = {0:.3e})")]
    NotOrthonormal(f64),
    /// The rotation block is a reflection.
    #[error("rotation block has determinant {0:.6}, not +1")]
    NotProper(f64),
}

/// Checks that `m` is a finite, homogeneous, proper rigid transform.
pub fn check_rigid(m: &Matrix4<f64>) -> Result<(), RigidityError> {
    if m.iter().any(|x| !x.is_finite()) {
        return Err(RigidityError::NonFinite);
    }
    let last_row_ok = m[(3, 0)].abs() < 1e-9
        && m[(3, 1)].abs() < 1e-9
        && m[(3, 2)].abs() < 1e-9
        && (m[(3, 3)] - 1.0).abs() < 1e-9;
    if !last_row_ok {
        return Err(RigidityError::NotHomogeneous);
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > ORTHOGONALITY_TOLERANCE {
        return Err(RigidityError::NotOrthonormal(err));
    }
    let det = r.determinant();
    if det < 0.0 {
        return Err(RigidityError::NotProper(det));
    }
    Ok(())
}

/// Converts a rigid 4×4 matrix into an isometry, rejecting anything that is not rigid.
pub fn isometry_from_matrix(m: &Matrix4<f64>) -> Result<Isometry3<f64>, RigidityError> {
    check_rigid(m)?;
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
    Ok(Isometry3::from_parts(translation, rotation))
}

/// Converts Franka's column-major `[f64; 16]` (e.g. `O_T_EE`) into an isometry.
pub fn isometry_from_franka(column_major: &[f64; 16]) -> Result<Isometry3<f64>, RigidityError> {
    isometry_from_matrix(&Matrix4::from_column_slice(column_major))
}

/// Converts an isometry into Franka's column-major `[f64; 16]`.
pub fn isometry_to_franka(pose: &Isometry3<f64>) -> [f64; 16] {
    let mut out = [0.0; 16];
    out.copy_from_slice(pose.to_homogeneous().as_slice());
    out
}

/// Converts row-major nested rows (the JSON convention) into an isometry.
pub fn isometry_from_rows(rows: &[[f64; 4]; 4]) -> Result<Isometry3<f64>, RigidityError> {
    isometry_from_matrix(&Matrix4::from_fn(|r, c| rows[r][c]))
}

/// Converts an isometry into row-major nested rows (the JSON convention).
pub fn isometry_to_rows(pose: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = pose.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Maps a camera-frame correction through the hand-eye calibration:
/// `ΔT_ee = T_ee_cam · ΔT_cam · T_ee_cam⁻¹`.
pub fn delta_ee_from_delta_cam(
    t_ee_cam: &Isometry3<f64>,
    delta_cam: &Isometry3<f64>,
) -> Isometry3<f64> {
    t_ee_cam * delta_cam * t_ee_cam.inverse()
}

/// The paper's convergence metric `‖ΔT − I‖_F` on the 4×4 matrix (metres and radians mixed).
pub fn frobenius_from_identity(delta: &Isometry3<f64>) -> f64 {
    (delta.to_homogeneous() - Matrix4::identity()).norm()
}

/// Euclidean distance between the origins of two poses, in metres.
pub fn translation_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    (a.translation.vector - b.translation.vector).norm()
}

/// Angle of the relative rotation between two poses, in radians.
pub fn rotation_distance(a: &Isometry3<f64>, b: &Isometry3<f64>) -> f64 {
    a.rotation.angle_to(&b.rotation)
}

/// The skew-symmetric matrix `[v]×` (so `[v]× w = v × w`).
pub fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn sample_pose() -> Isometry3<f64> {
        Isometry3::new(Vector3::new(0.3, -0.1, 0.5), Vector3::new(0.2, -1.1, 0.4))
    }

    #[test]
    fn franka_column_major_round_trip_and_layout() {
        let pose = sample_pose();
        let m = isometry_to_franka(&pose);
        // Column-major: the translation sits in entries 12..15.
        assert_eq!(&m[12..15], pose.translation.vector.as_slice());
        assert_eq!(m[15], 1.0);
        let back = isometry_from_franka(&m).unwrap();
        assert!(translation_distance(&pose, &back) < 1e-12);
        assert!(rotation_distance(&pose, &back) < 1e-12);
    }

    #[test]
    fn row_major_rows_hold_translation_in_last_column() {
        let pose = sample_pose();
        let rows = isometry_to_rows(&pose);
        assert_eq!(rows[0][3], 0.3);
        assert_eq!(rows[2][3], 0.5);
        assert_eq!(rows[3], [0.0, 0.0, 0.0, 1.0]);
        let back = isometry_from_rows(&rows).unwrap();
        assert!(rotation_distance(&pose, &back) < 1e-12);
    }

    #[test]
    fn non_rigid_matrices_are_rejected() {
        let mut m = sample_pose().to_homogeneous();
        m[(0, 0)] = f64::NAN;
        assert_eq!(check_rigid(&m), Err(RigidityError::NonFinite));
        let scaled = sample_pose().to_homogeneous() * 1.01;
        assert!(check_rigid(&scaled).is_err());
        let mut mirrored = Matrix4::identity();
        mirrored[(2, 2)] = -1.0;
        assert!(matches!(
            check_rigid(&mirrored),
            Err(RigidityError::NotProper(_))
        ));
        let mut projective = Matrix4::identity();
        projective[(3, 0)] = 0.1;
        assert_eq!(check_rigid(&projective), Err(RigidityError::NotHomogeneous));
    }

    #[test]
    fn hand_eye_mapping_matches_the_camera_motion_seen_from_the_flange() {
        // Camera 10 cm ahead of the flange, looking along the flange's x axis.
        let t_ee_cam = Isometry3::new(Vector3::new(0.1, 0.0, 0.0), Vector3::y() * FRAC_PI_2);
        let delta_cam = Isometry3::new(Vector3::new(0.0, 0.0, 0.02), Vector3::zeros());
        let delta_ee = delta_ee_from_delta_cam(&t_ee_cam, &delta_cam);
        // Moving the camera 2 cm along its optical axis moves the flange along the flange's axis
        // that the optical axis points to.
        let expected = t_ee_cam.rotation * Vector3::new(0.0, 0.0, 0.02);
        assert!((delta_ee.translation.vector - expected).norm() < 1e-12);
        // And the identity: T_O_cam' = T_O_ee·ΔT_ee·T_ee_cam = T_O_ee·T_ee_cam·ΔT_cam.
        let t_o_ee = sample_pose();
        let lhs = t_o_ee * delta_ee * t_ee_cam;
        let rhs = t_o_ee * t_ee_cam * delta_cam;
        assert!(translation_distance(&lhs, &rhs) < 1e-12);
        assert!(rotation_distance(&lhs, &rhs) < 1e-12);
    }

    #[test]
    fn frobenius_metric_mixes_metres_and_radians() {
        assert_eq!(frobenius_from_identity(&Isometry3::identity()), 0.0);
        let t = Isometry3::translation(0.03, 0.04, 0.0);
        assert!((frobenius_from_identity(&t) - 0.05).abs() < 1e-12);
        let angle: f64 = 0.1;
        let r = Isometry3::rotation(Vector3::z() * angle);
        let expected = (2.0 * (1.0 - angle.cos()).powi(2) + 2.0 * angle.sin().powi(2)).sqrt();
        assert!((frobenius_from_identity(&r) - expected).abs() < 1e-12);
    }
}
