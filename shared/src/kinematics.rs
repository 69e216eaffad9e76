//! The Panda's kinematics: forward kinematics from Franka's published Denavit–Hartenberg
//! parameters (Craig's convention) with the Franka Hand's flange-to-TCP transform, the
//! geometric Jacobian, and inverse kinematics the way the robot's Cartesian motion generator
//! resolves the redundancy: the elbow — the third joint's angle — is held, and the other six
//! joints are solved by damped Newton steps from the previous configuration (bounded
//! iterations, no allocation: it runs in the 1 kHz beat).

use nalgebra::{Isometry3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};

/// Joint values of the seven joints (rad).
pub type Joints = [f64; 7];

/// The Panda's ready pose (libfranka's examples' `q_goal`), where `O_T_EE` is the default start
/// pose (0.307, 0, 0.487) pointing down.
pub const READY: Joints = [
    0.0,
    -std::f64::consts::FRAC_PI_4,
    0.0,
    -3.0 * std::f64::consts::FRAC_PI_4,
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::FRAC_PI_4,
];

/// Lower joint limits (rad), Franka's datasheet for the Panda.
pub const Q_MIN: Joints = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper joint limits (rad).
pub const Q_MAX: Joints = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits (rad/s).
pub const DQ_MAX: Joints = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
/// Joint acceleration limits (rad/s²).
pub const DDQ_MAX: Joints = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Joint jerk limits (rad/s³).
pub const DDDQ_MAX: Joints = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];

/// (a, d, α) of joints 1–7 and the flange (Craig's modified DH; θ is the joint angle).
const DH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.316, std::f64::consts::FRAC_PI_2),
    (0.0825, 0.0, std::f64::consts::FRAC_PI_2),
    (-0.0825, 0.384, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.0, std::f64::consts::FRAC_PI_2),
    (0.088, 0.0, std::f64::consts::FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

/// The Franka Hand's default flange-to-TCP transform `F_T_EE`: 0.1034 m along the flange's z,
/// turned −45° about it.
pub fn flange_to_hand_tcp() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.1034),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -std::f64::consts::FRAC_PI_4),
    )
}

fn link(a: f64, d: f64, alpha: f64, theta: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(a, 0.0, 0.0),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    ) * Isometry3::from_parts(
        Translation3::new(0.0, 0.0, d),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    )
}

/// The frames of joints 1–7 in the base frame (each one's z is its axis) and the TCP pose.
fn frames(q: &Joints, flange_to_tcp: &Isometry3<f64>) -> ([Isometry3<f64>; 7], Isometry3<f64>) {
    let mut joint_frames = [Isometry3::identity(); 7];
    let mut t = Isometry3::identity();
    for (i, frame) in joint_frames.iter_mut().enumerate() {
        let (a, d, alpha) = DH[i];
        t *= link(a, d, alpha, q[i]);
        *frame = t;
    }
    let (a, d, alpha) = DH[7];
    let flange = t * link(a, d, alpha, 0.0);
    (joint_frames, flange * flange_to_tcp)
}

/// `O_T_EE` at `q` for a TCP `flange_to_tcp` from the flange (`F_T_EE`).
pub fn forward(q: &Joints, flange_to_tcp: &Isometry3<f64>) -> Isometry3<f64> {
    frames(q, flange_to_tcp).1
}

/// The geometric Jacobian at `q` (rows: linear then angular velocity of the TCP in the base
/// frame; columns: joints).
pub fn jacobian(q: &Joints, flange_to_tcp: &Isometry3<f64>) -> SMatrix<f64, 6, 7> {
    let (joint_frames, tcp) = frames(q, flange_to_tcp);
    let p = tcp.translation.vector;
    let mut j = SMatrix::<f64, 6, 7>::zeros();
    for (i, f) in joint_frames.iter().enumerate() {
        let z = f.rotation * Vector3::z();
        let linear = z.cross(&(p - f.translation.vector));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

/// The geometric Jacobian's six columns other than the elbow's (joint 3): the TCP's twist per
/// rate of the joints that the Cartesian inverse kinematics moves (in joint order, joint 3
/// left out).
pub fn elbow_held_jacobian(q: &Joints, flange_to_tcp: &Isometry3<f64>) -> Matrix6<f64> {
    let full = jacobian(q, flange_to_tcp);
    let mut j = Matrix6::zeros();
    for (col, joint) in (0..7).filter(|&k| k != ELBOW).enumerate() {
        j.set_column(col, &full.column(joint));
    }
    j
}

/// Why a pose has no joint solution.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The pose is out of reach with this elbow (Newton did not converge).
    #[error("out of reach with this elbow ({:.1} mm short)", residual_m * 1e3)]
    Unreachable {
        /// Position error left (m).
        residual_m: f64,
    },
    /// The solution leaves the joint limits.
    #[error("joint {} would pass its limit", joint + 1)]
    JointLimits {
        /// The first joint past its limit (0-based).
        joint: usize,
    },
}

/// The joints of a Panda with the Franka Hand at rest at `O_T_EE = start`, solved from the
/// ready pose with its elbow (how the simulated arm starts).
pub fn start_joints(start: &Isometry3<f64>) -> Result<Joints, IkError> {
    inverse(start, READY[ELBOW], &READY, &flange_to_hand_tcp())
}

/// Newton iterations per solve; consecutive commands 1 ms apart converge in one or two.
const MAX_ITERATIONS: usize = 50;
/// Converged when the TCP is this close (m, and rad for the orientation).
const TOLERANCE: f64 = 1e-11;
/// Damping of the least-squares step near singularities.
const DAMPING: f64 = 1e-6;
/// The elbow joint, held by the solver.
pub const ELBOW: usize = 2;

/// The joints putting the TCP at `target` with the elbow (joint 3) at `elbow_rad`, solved
/// from `seed` (the previous configuration, so the solution is the nearby one).
pub fn inverse(
    target: &Isometry3<f64>,
    elbow_rad: f64,
    seed: &Joints,
    flange_to_tcp: &Isometry3<f64>,
) -> Result<Joints, IkError> {
    let mut q = *seed;
    q[ELBOW] = elbow_rad;
    let mut residual = f64::INFINITY;
    for _ in 0..MAX_ITERATIONS {
        let (error, size) = pose_error(target, &forward(&q, flange_to_tcp));
        residual = error.fixed_rows::<3>(0).norm();
        if size < TOLERANCE {
            return within_limits(q);
        }
        let j = elbow_held_jacobian(&q, flange_to_tcp);
        let jjt = j * j.transpose() + Matrix6::identity() * DAMPING;
        let Some(step) = jjt.lu().solve(&error).map(|y| j.transpose() * y) else {
            break;
        };
        for (col, joint) in (0..7).filter(|&k| k != ELBOW).enumerate() {
            q[joint] += step[col];
        }
    }
    Err(IkError::Unreachable {
        residual_m: residual,
    })
}

/// The twist `[Δp; Δθ]` from `current` to `target` in the base frame, and its size.
fn pose_error(target: &Isometry3<f64>, current: &Isometry3<f64>) -> (Vector6<f64>, f64) {
    let dp = target.translation.vector - current.translation.vector;
    let dr = (target.rotation * current.rotation.inverse()).scaled_axis();
    let e = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
    (e, dp.norm().max(dr.norm()))
}

fn within_limits(q: Joints) -> Result<Joints, IkError> {
    match (0..7).find(|&i| q[i] < Q_MIN[i] || q[i] > Q_MAX[i]) {
        Some(joint) => Err(IkError::JointLimits { joint }),
        None => Ok(q),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Matrix3;

    #[test]
    fn the_ready_pose_is_the_one_franka_documents() {
        let tcp = forward(&READY, &flange_to_hand_tcp());
        let p = tcp.translation.vector;
        assert!((p - Vector3::new(0.3069, 0.0, 0.4869)).norm() < 1e-4, "{p}");
        let r = tcp.rotation.to_rotation_matrix().into_inner();
        let down = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((r - down).norm() < 1e-6, "{r}");
    }

    #[test]
    fn the_jacobian_is_the_derivative_of_forward_kinematics() {
        let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.9, 0.6];
        let f = flange_to_hand_tcp();
        let j = jacobian(&q, &f);
        let h = 1e-7;
        for i in 0..7 {
            let mut qh = q;
            qh[i] += h;
            let (d, _) = pose_error(&forward(&qh, &f), &forward(&q, &f));
            assert!((d / h - j.column(i)).norm() < 1e-5, "joint {i}");
        }
    }

    #[test]
    fn inverse_kinematics_holds_the_elbow_and_lands_on_the_pose() {
        let f = flange_to_hand_tcp();
        let start = forward(&READY, &f);
        let target = Isometry3::from_parts(
            Translation3::new(0.55, -0.2, 0.1),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7) * start.rotation,
        );
        let q = inverse(&target, 0.0, &READY, &f).unwrap();
        assert_eq!(q[2], 0.0);
        let reached = forward(&q, &f);
        assert!((reached.translation.vector - target.translation.vector).norm() < 1e-10);
        assert!(reached.rotation.angle_to(&target.rotation) < 1e-10);
        let far = Isometry3::from_parts(Translation3::new(1.5, 0.0, 0.3), start.rotation);
        assert!(matches!(
            inverse(&far, 0.0, &READY, &f),
            Err(IkError::Unreachable { .. })
        ));
    }
}
