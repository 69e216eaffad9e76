//! The poses a calibration visits: the camera turned about the object it sees (so that the
//! object stays in view), about axes that span all three directions, each turn with a small
//! translation, computed through the nominal hand-eye transform and kept in the workspace.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use osil_shared::config::WorkspaceBox;

/// Turn axes in the first camera's frame (x right, y down, z along the view) and the share of
/// the full turn about each; the signs alternate so that the set is balanced.
const AXES: [([f64; 3], f64); 6] = [
    ([1.0, 0.0, 0.0], 1.0),
    ([0.0, 1.0, 0.0], 1.0),
    ([0.0, 0.0, 1.0], 1.0),
    ([1.0, 1.0, 0.0], 0.8),
    ([1.0, -1.0, 0.5], 0.8),
    ([0.5, 1.0, 1.0], 0.8),
];

/// How the calibration moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisitPlan {
    /// Poses to visit besides the first.
    pub poses: usize,
    /// The full turn (degrees).
    pub rotation_deg: f64,
    /// The translation added to each turn (m).
    pub translation_m: f64,
}

impl Default for VisitPlan {
    fn default() -> Self {
        Self {
            poses: 24,
            rotation_deg: 20.0,
            translation_m: 0.02,
        }
    }
}

/// The `O_T_EE` poses to visit from `t_o_ee0`, the camera turning about `pivot` (the object's
/// centre in the first camera frame) as if mounted at `t_ee_cam` (the nominal calibration);
/// those outside `workspace` are left out. The first 12 turn each way about each axis; the
/// next 12 turn as they do, their shift turned a quarter about the view, so that no pose is
/// visited twice (a smaller turn instead weakens the translation: 71 against 72 of 72 seeded
/// calibrations within 1 mm with 0.7 of the turn).
pub fn visit_poses(
    t_o_ee0: &Isometry3<f64>,
    t_ee_cam: &Isometry3<f64>,
    pivot: &Point3<f64>,
    plan: &VisitPlan,
    workspace: &WorkspaceBox,
) -> Vec<Isometry3<f64>> {
    (0..plan.poses)
        .map(|i| {
            let (axis, share) = AXES[i % AXES.len()];
            let later = (i / (2 * AXES.len())) % 2 == 1;
            let sign = if (i / AXES.len()).is_multiple_of(2) {
                1.0
            } else {
                -1.0
            } * if i.is_multiple_of(2) { 1.0 } else { -1.0 };
            let axis = Vector3::from(axis).normalize();
            let turn = UnitQuaternion::from_scaled_axis(
                axis * (plan.rotation_deg * share * sign).to_radians(),
            );
            let about_pivot =
                Translation3::from(pivot.coords) * turn * Translation3::from(-pivot.coords);
            // A small shift across the view, perpendicular to the turn's axis where it can be.
            let across = axis.cross(&Vector3::z());
            let shift = if across.norm() > 1e-6 {
                across.normalize()
            } else {
                Vector3::x()
            };
            let shift = if later {
                Vector3::z().cross(&shift)
            } else {
                shift
            };
            let motion_cam = Translation3::from(shift * plan.translation_m * sign) * about_pivot;
            t_o_ee0 * t_ee_cam * motion_cam * t_ee_cam.inverse()
        })
        .filter(|pose| {
            let p = pose.translation.vector;
            workspace.contains(&[p.x, p.y, p.z])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_visits_keep_the_object_where_the_camera_looks_and_turn_about_several_axes() {
        let t_ee_cam = Isometry3::new(
            Vector3::new(0.06, 0.0, -0.09),
            Vector3::new(0.0, -0.28, 0.0),
        );
        let t_o_ee0 = Isometry3::new(
            Vector3::new(0.45, 0.0, 0.45),
            Vector3::new(std::f64::consts::PI, 0.0, 0.0),
        );
        let pivot = Point3::new(0.0, 0.0, 0.3);
        let workspace = WorkspaceBox {
            min: [0.2, -0.5, 0.05],
            max: [0.8, 0.5, 0.8],
        };
        let poses = visit_poses(
            &t_o_ee0,
            &t_ee_cam,
            &pivot,
            &VisitPlan::default(),
            &workspace,
        );
        assert_eq!(poses.len(), 24);
        let t_o_cam0 = t_o_ee0 * t_ee_cam;
        let object = t_o_cam0 * pivot;
        let mut axes = Vec::new();
        for pose in &poses {
            let t_o_cam = pose * t_ee_cam;
            // The object stays near the optical axis (within the 2 cm shift and its turn);
            // each turn is 16–20° (the full turn, or 0.8 of it about a diagonal axis).
            let seen = t_o_cam.inverse() * object;
            assert!(seen.x.hypot(seen.y) < 0.03, "{seen}");
            let turn = (t_o_ee0.inverse() * pose).rotation;
            let deg = turn.angle().to_degrees();
            assert!((15.5..=20.5).contains(&deg), "{deg}");
            axes.push(turn.axis().unwrap().into_inner());
        }
        let spread = axes
            .iter()
            .map(|a| a.cross(&axes[0]).norm())
            .fold(0.0, f64::max);
        assert!(spread > 0.9, "the turns share one axis");
        for (i, a) in poses.iter().enumerate() {
            for b in &poses[i + 1..] {
                let apart = a.inverse() * b;
                assert!(
                    apart.translation.vector.norm() > 1e-3 || apart.rotation.angle() > 1e-3,
                    "a pose visited twice"
                );
            }
        }
        let tight = WorkspaceBox {
            min: [0.44, -0.5, 0.05],
            max: [0.8, 0.5, 0.8],
        };
        assert!(visit_poses(&t_o_ee0, &t_ee_cam, &pivot, &VisitPlan::default(), &tight).len() < 24);
    }
}
