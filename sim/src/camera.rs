//! The simulated wrist camera on the arm: the world follows the hand the controller reports
//! (`robot_state`: `O_T_EE` and the gripper width, placed in the world by the robot base), and
//! frames are rendered from `T_world_O · T_O_ee · T_ee_cam` with the D435-like sensor model.
//!
//! The sequencer gets only the rendered frames, through [`FrameSource`] like any camera; the
//! world's poses stay in here, for scoring.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::frame_source::{CaptureError, FrameSource, TimedFrame};
use osil_shared::ipc::RobotState;
use osil_shared::se3::isometry_from_franka;

use crate::physics::{Facts, Hand, Physics};
use crate::render::{DepthModel, Renderer};
use crate::tasks::ROBOT_BASE;
use crate::world::World;

/// The wrist camera's pose in the end-effector (TCP) frame: 9 cm back along the approach
/// axis, 6 cm to the side, tilted 16° toward the fingertips.
pub fn wrist_camera() -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(0.06, 0.0, -0.09),
        UnitQuaternion::from_axis_angle(&Vector3::y_axis(), -16f64.to_radians()),
    )
}

/// The hand pose `O_T_EE` that puts a camera mounted at `t_ee_cam` `distance` from `target`
/// (a world point), looking at it from above and from the robot's side, 40° off the vertical
/// and 45° to the left, so that a box shows three faces (its top and two sides): how an
/// operator brings the camera to an object to calibrate on.
pub fn looking_at(
    target: &Point3<f64>,
    distance: f64,
    t_ee_cam: &Isometry3<f64>,
) -> Isometry3<f64> {
    let (tilt, side) = (40f64.to_radians(), 45f64.to_radians());
    // From the target toward the camera: up, back toward the robot base (−x), to the left.
    let back = Vector3::new(
        -tilt.sin() * side.cos(),
        tilt.sin() * side.sin(),
        tilt.cos(),
    );
    let eye = target + back * distance;
    // The camera looks along its z at the target, its x level.
    let z = -back;
    let x = Vector3::z().cross(&z).normalize();
    let y = z.cross(&x);
    let rotation =
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_basis_unchecked(&[x, y, z]));
    let t_world_cam = Isometry3::from_parts(Translation3::from(eye.coords), rotation);
    robot_base().inverse() * t_world_cam * t_ee_cam.inverse()
}

/// The robot base in the world (`T_world_O`).
pub fn robot_base() -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(ROBOT_BASE), UnitQuaternion::identity())
}

/// A simulated wrist camera and the truth of the world it looks at — osil-sim's own, or a
/// physics engine's — for judging a run (never shown to perception).
pub trait SimulatedCamera: FrameSource {
    /// The world as it stands now.
    fn world(&self) -> &World;
    /// What the world's physics knows beyond the bodies' poses (held, pressed, wiped).
    fn facts(&self) -> &dyn Facts;
    /// The robot base in the world (`T_world_O`).
    fn robot_base(&self) -> Isometry3<f64>;
    /// The first thing that went physically wrong, in the report's words (`object-dropped:
    /// green_block`, …); None when nothing did, or for a world that cannot tell.
    fn physical_failure(&self) -> Option<String> {
        None
    }
    /// How long the world must be left alone after a run before it is judged (s): a physics
    /// engine's released bodies still fall, tip and slide; osil-sim's settle at once.
    fn settle_s(&self) -> f64 {
        0.0
    }
}

/// The world and the camera that looks at it from the arm.
pub struct SimCamera {
    world: World,
    physics: Physics,
    renderer: Renderer,
    camera: CameraIntrinsics,
    sensor: DepthModel,
    t_world_o: Isometry3<f64>,
    t_ee_cam: Isometry3<f64>,
    seed: u64,
    frames: u64,
}

/// The hand a robot state describes, in the world (`None`: a non-rigid pose).
pub fn hand_of(state: &RobotState, t_world_o: &Isometry3<f64>) -> Option<Hand> {
    let t_o_ee = isometry_from_franka(&state.o_t_ee).ok()?;
    Some(Hand {
        tcp: t_world_o * t_o_ee,
        width_m: state.gripper_width_m,
    })
}

impl SimCamera {
    /// A D435 at 640×480 on the teacher's wrist mount, looking at `world` with the arm in
    /// `state`; sensor noise is drawn from `seed`.
    pub fn new(world: World, state: &RobotState, seed: u64) -> Self {
        let camera = CameraIntrinsics::d435_640x480();
        let t_world_o = robot_base();
        let hand = hand_of(state, &t_world_o).unwrap_or(Hand {
            tcp: t_world_o,
            width_m: state.gripper_width_m,
        });
        Self {
            physics: Physics::new(&world, &hand),
            world,
            renderer: Renderer::new(&camera),
            camera,
            sensor: DepthModel::default(),
            t_world_o,
            t_ee_cam: wrist_camera(),
            seed,
            frames: 0,
        }
    }

    /// The camera mounted at `t_ee_cam` on the hand instead of the teacher's wrist mount (a
    /// truth that differs from the nominal calibration, for testing calibration).
    pub fn mounted_at(mut self, t_ee_cam: Isometry3<f64>) -> Self {
        self.t_ee_cam = t_ee_cam;
        self
    }

    /// The camera's intrinsics.
    pub fn camera(&self) -> &CameraIntrinsics {
        &self.camera
    }

    /// The world's dynamic state (for scoring only).
    pub fn physics(&self) -> &Physics {
        &self.physics
    }
}

impl SimulatedCamera for SimCamera {
    fn world(&self) -> &World {
        &self.world
    }

    fn facts(&self) -> &dyn Facts {
        &self.physics
    }

    fn robot_base(&self) -> Isometry3<f64> {
        self.t_world_o
    }
}

impl FrameSource for SimCamera {
    fn describe(&self) -> String {
        "sim-d435".into()
    }

    fn intrinsics(&self) -> CameraIntrinsics {
        self.camera
    }

    fn hand_eye(&self) -> Isometry3<f64> {
        self.t_ee_cam
    }

    /// Moves the world on to the arm's state: grasps, releases, presses, wiping.
    fn follow(&mut self, state: &RobotState) {
        if let Some(hand) = hand_of(state, &self.t_world_o) {
            self.physics.step(&mut self.world, &hand);
        }
    }

    /// Renders the frame the camera takes with the arm in `state`, exposed at its time.
    fn capture(&mut self, state: &RobotState) -> Result<Option<TimedFrame>, CaptureError> {
        let hand = hand_of(state, &self.t_world_o).ok_or(CaptureError::NotRigid)?;
        self.frames += 1;
        let view = self.renderer.render(
            &self.world,
            &(hand.tcp * self.t_ee_cam),
            &self.sensor,
            self.seed.wrapping_mul(1_000_003).wrapping_add(self.frames),
        );
        Ok(Some(TimedFrame {
            frame: view.frame,
            exposure_ns: state.time_ns,
            camera_time: None,
        }))
    }
}
