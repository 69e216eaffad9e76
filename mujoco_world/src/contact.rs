//! What the scene's contacts say: the wrench the world exerts on the robot (for the collision
//! reflexes, as the Franka estimates it), and which objects each finger touches (a grasp is
//! finger contact and friction, nothing else).

use nalgebra::{Matrix3, Point3, Vector3};

use crate::model::{SceneData, SceneIndex};

/// One contact's force on each of its two geoms' bodies, in the scene frame: (body of geom 1,
/// body of geom 2, the force on body 2, the contact point). MuJoCo's contact force acts on
/// geom 2 along the normal from geom 1; body 1 feels its opposite.
fn contact_forces(
    data: &SceneData,
) -> impl Iterator<Item = (usize, usize, Vector3<f64>, Point3<f64>)> + '_ {
    let model = data.model();
    data.contact().iter().enumerate().map(move |(i, c)| {
        let f = data.contact_force(i);
        // The frame's rows are the normal and the two tangents.
        let frame = Matrix3::from_row_slice(&c.frame);
        let on_2 = frame.transpose() * Vector3::new(f[0], f[1], f[2]);
        let b1 = model.geom_bodyid()[c.geom1 as usize] as usize;
        let b2 = model.geom_bodyid()[c.geom2 as usize] as usize;
        (b1, b2, on_2, Point3::new(c.pos[0], c.pos[1], c.pos[2]))
    })
}

/// The wrench the world's contacts exert on the robot, about the point `tcp` (scene frame):
/// `[F; τ]` (N, N·m). Contacts within the robot (finger on finger) cancel out and are left
/// out.
pub fn robot_wrench(data: &SceneData, index: &SceneIndex, tcp: &Point3<f64>) -> [f64; 6] {
    let model = data.model();
    let (mut force, mut torque) = (Vector3::zeros(), Vector3::zeros());
    for (b1, b2, on_2, at) in contact_forces(data) {
        let (r1, r2) = (index.is_robot(model, b1), index.is_robot(model, b2));
        let on_robot = match (r1, r2) {
            (true, false) => -on_2,
            (false, true) => on_2,
            _ => continue,
        };
        force += on_robot;
        torque += (at - tcp).cross(&on_robot);
    }
    [force.x, force.y, force.z, torque.x, torque.y, torque.z]
}

/// The normal force with which each finger presses on each object it touches: per object (in
/// the index's order), the left and the right finger's (N, 0 where it does not touch).
pub fn finger_forces(data: &SceneData, index: &SceneIndex) -> Vec<[f64; 2]> {
    let model = data.model();
    let mut out = vec![[0.0; 2]; index.objects.len()];
    for (b1, b2, on_2, _) in contact_forces(data) {
        for (finger_side, finger) in index.finger_bodies.iter().enumerate() {
            let other = if b1 == *finger {
                b2
            } else if b2 == *finger {
                b1
            } else {
                continue;
            };
            let root = model.body_rootid()[other] as usize;
            if let Some(k) = index.objects.iter().position(|o| o.body == root) {
                out[k][finger_side] += on_2.norm();
            }
        }
    }
    out
}

/// The normal force (N) with which the object of scene body `body` presses on the table.
pub fn table_force(data: &SceneData, index: &SceneIndex, body: usize) -> f64 {
    let model = data.model();
    data.contact()
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            let (g1, g2) = (c.geom1 as usize, c.geom2 as usize);
            let bodies = [
                model.geom_bodyid()[g1] as usize,
                model.geom_bodyid()[g2] as usize,
            ];
            let roots = bodies.map(|b| model.body_rootid()[b] as usize);
            (g1 == index.table || g2 == index.table) && roots.contains(&body)
        })
        .map(|(i, _)| data.contact_force(i)[0].abs())
        .sum()
}

/// The contact pressing hardest on the robot: the two geoms' names and its force (N).
pub fn strongest_on_robot(data: &SceneData, index: &SceneIndex) -> Option<(String, String, f64)> {
    use mujoco_rs::prelude::MjtObjBase;
    let model = data.model();
    let name = |g: i32| {
        model
            .id_to_name(MjtObjBase::mjOBJ_GEOM, g as usize)
            .map_or_else(|| format!("geom {g}"), str::to_string)
    };
    data.contact()
        .iter()
        .zip(contact_forces(data))
        .filter(|(_, (b1, b2, _, _))| index.is_robot(model, *b1) != index.is_robot(model, *b2))
        .max_by(|(_, a), (_, b)| a.2.norm().total_cmp(&b.2.norm()))
        .map(|(c, (_, _, f, _))| (name(c.geom1), name(c.geom2), f.norm()))
}
