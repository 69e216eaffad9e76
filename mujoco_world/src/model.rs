//! A loaded scene and where each thing of the world sits in it: the Panda's joints, actuators
//! and bodies, the fingers, the objects' bodies and free joints, the button's joint, the
//! smudge's cells, the table, the wrist camera.

use std::path::{Path, PathBuf};

use mujoco_rs::prelude::*;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::MujocoError;
use crate::library::check_library;
use crate::scene::{BUTTON_JOINT, CAMERA, CAMERA_BODY, SMUDGE_CELL, TABLE_GEOM};

/// The Panda's seven arm joints in the Menagerie model.
const ARM_JOINTS: [&str; 7] = [
    "joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "joint7",
];
/// The arm's position actuators, joint by joint.
const ARM_ACTUATORS: [&str; 7] = [
    "actuator1",
    "actuator2",
    "actuator3",
    "actuator4",
    "actuator5",
    "actuator6",
    "actuator7",
];
/// The Hand's actuator (on the tendon that splits its force between the fingers).
const HAND_ACTUATOR: &str = "actuator8";
/// The TCP (between the fingertips) in the Menagerie's `hand` body: Franka's `F_T_EE` without
/// its turn, which the hand body already carries (m).
pub const HAND_TO_TCP_M: f64 = 0.1034;

/// How far the Menagerie fingers' pads reach past the TCP, pointing down (m): the pads are
/// 17 mm tall about the TCP's height.
pub const FINGERTIPS_BELOW_TCP_M: f64 = 0.008;

/// Room each open Menagerie finger needs beside an object to come down around it (m): the
/// Hand opens 80 mm between its pads, and an approach lands a few millimetres off.
pub const FINGER_CLEARANCE_M: f64 = 0.006;

/// How far below the table a person drives the eraser's bottom while wiping (m): its felt
/// ([`crate::scene`]'s soft tool contact) gives a few newtons for it.
pub const WIPE_PRESS_M: f64 = 0.003;

/// The Menagerie Hand as the teacher's script uses it: the constants above, strokes half the
/// tool's width apart (a person wipes on until the board is clean), and the wrist kept
/// 0.75 rad inside its travel — a trial turns each object up to 30° and moves it 10 cm (its
/// heading from the base by up to 0.2 rad), and the demonstration keeps that much in hand on
/// joints that are the Panda's (osil-sim's mock arm has none).
pub const MENAGERIE_HAND: osil_sim::script::HandModel = osil_sim::script::HandModel {
    fingertips_below_tcp_m: FINGERTIPS_BELOW_TCP_M,
    finger_clearance_m: FINGER_CLEARANCE_M,
    wipe_press_m: WIPE_PRESS_M,
    stroke_spacing: 1.0,
    wrist_margin_rad: 0.75,
};

/// An object of the scene: a body on a free joint.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectIndex {
    /// Its name (the world's body of that name).
    pub name: String,
    /// The scene's body id.
    pub body: usize,
    /// Its free joint's first position and velocity addresses.
    pub qpos: usize,
    /// See `qpos`.
    pub dof: usize,
}

/// Where the world's things are in a compiled scene.
#[derive(Debug, Clone)]
pub struct SceneIndex {
    /// Arm joints' position addresses, joint 1 to 7.
    pub arm_qpos: [usize; 7],
    /// Arm joints' velocity addresses.
    pub arm_dof: [usize; 7],
    /// The arm's actuators.
    pub arm_actuators: [usize; 7],
    /// The Hand's actuator.
    pub hand_actuator: usize,
    /// The two fingers' position addresses.
    pub finger_qpos: [usize; 2],
    /// The two fingers' velocity addresses.
    pub finger_dof: [usize; 2],
    /// The two finger bodies.
    pub finger_bodies: [usize; 2],
    /// The Panda's root body (`link0`): every body under it is the robot.
    pub robot_root: usize,
    /// The `hand` body.
    pub hand: usize,
    /// The objects, in the scene's order.
    pub objects: Vec<ObjectIndex>,
    /// The button's joint position address, if the scene has a button.
    pub button: Option<usize>,
    /// The smudge's cell geoms in cell order (bit k of the erased mask is cell k), if the
    /// scene has a smudge.
    pub smudge: Option<Vec<usize>>,
    /// The table's geom.
    pub table: usize,
    /// The camera's mocap index and camera id.
    pub camera: (usize, usize),
}

/// A compiled scene's model and its state.
pub type SceneData = MjData<Box<MjModel>>;

/// A compiled scene, its state and its index.
pub struct SceneModel {
    /// The scene file it was loaded from.
    pub path: PathBuf,
    /// The model and its state (at the scene's initial configuration).
    pub data: SceneData,
    /// Where the world's things are in it.
    pub index: SceneIndex,
}

impl SceneModel {
    /// Loads the scene at `path` (written by [`crate::scene::mjcf`]) and finds the world's
    /// things in it.
    pub fn load(path: &Path) -> Result<Self, MujocoError> {
        check_library()?;
        let model = MjModel::from_xml(path).map_err(|e| MujocoError::Scene {
            path: path.to_path_buf(),
            why: e.to_string(),
        })?;
        let index = SceneIndex::find(&model).map_err(|what| MujocoError::Missing {
            path: path.to_path_buf(),
            what,
        })?;
        let mut data = MjData::new(Box::new(model));
        data.forward();
        Ok(Self {
            path: path.to_path_buf(),
            data,
            index,
        })
    }
}

fn id(model: &MjModel, kind: MjtObjBase, name: &str) -> Result<usize, String> {
    model
        .name_to_id(kind, name)
        .ok_or_else(|| format!("{kind:?} {name:?}"))
}

impl SceneIndex {
    /// Finds every name the world's scene must have.
    fn find(model: &MjModel) -> Result<Self, String> {
        let joint = |name: &str| id(model, MjtObjBase::mjOBJ_JOINT, name);
        let body = |name: &str| id(model, MjtObjBase::mjOBJ_BODY, name);
        let actuator = |name: &str| id(model, MjtObjBase::mjOBJ_ACTUATOR, name);
        let qposadr = |j: usize| model.jnt_qposadr()[j] as usize;
        let dofadr = |j: usize| model.jnt_dofadr()[j] as usize;
        let mut arm_qpos = [0; 7];
        let mut arm_dof = [0; 7];
        let mut arm_actuators = [0; 7];
        for i in 0..7 {
            let j = joint(ARM_JOINTS[i])?;
            arm_qpos[i] = qposadr(j);
            arm_dof[i] = dofadr(j);
            arm_actuators[i] = actuator(ARM_ACTUATORS[i])?;
        }
        let fingers = [joint("finger_joint1")?, joint("finger_joint2")?];
        // Every body on a free joint is an object of the world.
        let objects = (0..model.njnt() as usize)
            .filter(|&j| model.jnt_type()[j] == MjtJoint::mjJNT_FREE)
            .map(|j| {
                let b = model.jnt_bodyid()[j] as usize;
                let name = model
                    .id_to_name(MjtObjBase::mjOBJ_BODY, b)
                    .unwrap_or_default();
                ObjectIndex {
                    name: name.to_string(),
                    body: b,
                    qpos: qposadr(j),
                    dof: dofadr(j),
                }
            })
            .collect();
        let button = joint(BUTTON_JOINT).ok().map(qposadr);
        let cells: Vec<usize> = (0..)
            .map_while(|c| model.name_to_id(MjtObjBase::mjOBJ_GEOM, &format!("{SMUDGE_CELL}{c}")))
            .collect();
        let smudge = (!cells.is_empty()).then_some(cells);
        let camera_body = body(CAMERA_BODY)?;
        let mocap = model.body_mocapid()[camera_body];
        if mocap < 0 {
            return Err(format!("mocap body {CAMERA_BODY:?}"));
        }
        Ok(Self {
            arm_qpos,
            arm_dof,
            arm_actuators,
            hand_actuator: actuator(HAND_ACTUATOR)?,
            finger_qpos: [qposadr(fingers[0]), qposadr(fingers[1])],
            finger_dof: [dofadr(fingers[0]), dofadr(fingers[1])],
            finger_bodies: [body("left_finger")?, body("right_finger")?],
            robot_root: body("link0")?,
            hand: body("hand")?,
            objects,
            button,
            smudge,
            table: id(model, MjtObjBase::mjOBJ_GEOM, TABLE_GEOM)?,
            camera: (mocap as usize, id(model, MjtObjBase::mjOBJ_CAMERA, CAMERA)?),
        })
    }

    /// Whether scene body `body` belongs to the robot.
    pub fn is_robot(&self, model: &MjModel, body: usize) -> bool {
        body != 0 && model.body_rootid()[body] as usize == self.robot_root
    }

    /// The object scene body `body` belongs to (itself, or a part of it on a joint of its
    /// own: a soft object's pad).
    pub fn object_of(&self, model: &MjModel, body: usize) -> Option<&ObjectIndex> {
        let root = model.body_rootid()[body] as usize;
        self.objects.iter().find(|o| o.body == root)
    }

    /// The object called `name`.
    pub fn object_named(&self, name: &str) -> Option<&ObjectIndex> {
        self.objects.iter().find(|o| o.name == name)
    }
}

/// A body's pose from `xpos`/`xquat` (scene frame).
pub fn body_pose(data: &SceneData, body: usize) -> Isometry3<f64> {
    let p = data.xpos()[body];
    let q = data.xquat()[body];
    Isometry3::from_parts(
        Translation3::new(p[0], p[1], p[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3])),
    )
}

/// The TCP's pose in the scene (the robot base frame), `O_T_EE`, from the hand body's.
pub fn tcp_pose(data: &SceneData, index: &SceneIndex) -> Isometry3<f64> {
    body_pose(data, index.hand) * Isometry3::translation(0.0, 0.0, HAND_TO_TCP_M)
}

/// The optical camera frame (+z forward, +y down) turned into MuJoCo's camera frame (−z
/// forward, +y up): half a turn about x.
pub fn mujoco_camera_from_optical() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}
