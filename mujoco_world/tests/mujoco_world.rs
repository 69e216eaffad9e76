//! The MuJoCo world pushes back: the Panda holds and tracks through its joint controller, a
//! grasp is finger contact and friction only, the wrist camera draws what the pinhole model
//! predicts.

use std::path::PathBuf;

use nalgebra::{Isometry3, Vector3};
use osil_fake_robot::plant::{FingerDrive, JointTarget, Plant};
use osil_mujoco::facts::{Event, WorldFacts};
use osil_mujoco::library::panda_dir;
use osil_mujoco::model::{body_pose, tcp_pose};
use osil_mujoco::{scene, MujocoPlant, PhysicalParams};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::config::MujocoConfig;
use osil_shared::kinematics::{self, Joints};
use osil_sim::camera::robot_base;
use osil_sim::script::tcp_pose as tip_pose;
use osil_sim::teacher::{OVERVIEW_TIP, OVERVIEW_YAW};
use osil_sim::Facts;
use osil_sim::{Task, World};

/// A scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("osil-mujoco-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `world`'s scene written into a scratch directory, and its plant's config.
fn scene_of(name: &str, world: &World, params: &PhysicalParams) -> MujocoConfig {
    let path = scratch(name).join("scene.xml");
    let xml = scene::mjcf(
        world,
        params,
        &panda_dir().unwrap(),
        &CameraIntrinsics::d435_640x480(),
    );
    scene::write(&path, &xml).unwrap();
    MujocoConfig {
        scene: path,
        collision_force_n: 20.0,
        collision_torque_nm: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0],
    }
}

/// The TCP pose pointing down at `tip` (world), turned `yaw`, in the base frame.
fn base_pose(tip: &Vector3<f64>, yaw: f64) -> Isometry3<f64> {
    robot_base().inverse() * tip_pose(tip, yaw)
}

/// The plant driven as the robot's Cartesian generator drives it: poses to joints by inverse
/// kinematics with the elbow held.
struct Arm {
    plant: MujocoPlant,
    q: Joints,
    pose: Isometry3<f64>,
    fingers: FingerDrive,
    time_s: f64,
    collisions: usize,
    /// The world and its facts, followed every cycle as the sidecar's camera follows them.
    facts: Option<(World, WorldFacts)>,
}

impl Arm {
    fn at_overview(config: &MujocoConfig) -> Self {
        let pose = base_pose(&OVERVIEW_TIP, OVERVIEW_YAW);
        let q = kinematics::start_joints(&pose).unwrap();
        let mut plant = MujocoPlant::load(config, None).unwrap();
        plant.place(&q, 0.08);
        Self {
            plant,
            q,
            pose,
            fingers: FingerDrive::Position(0.08),
            time_s: 0.0,
            collisions: 0,
            facts: None,
        }
    }

    /// Follows `world`'s facts from now on.
    fn follow(&mut self, world: &World) {
        let facts = WorldFacts::new(world, &self.plant.scene().index);
        self.facts = Some((world.clone(), facts));
    }

    fn cycle(&mut self, q: Joints) {
        let dq = std::array::from_fn(|i| (q[i] - self.q[i]) / 1e-3);
        self.q = q;
        self.time_s += 1e-3;
        let reading = self
            .plant
            .step(&JointTarget { q, dq }, self.fingers, self.time_s);
        self.collisions += usize::from(reading.collision);
        if let Some((world, facts)) = &mut self.facts {
            let scene = self.plant.scene();
            for object in &scene.index.objects {
                let k = world.body_index(&object.name).unwrap();
                world.bodies[k].pose = robot_base() * body_pose(&scene.data, object.body);
            }
            let hand = robot_base() * tcp_pose(&scene.data, &scene.index);
            facts.observe(&scene.data, &scene.index, world, &hand, self.plant.erased());
        }
    }

    /// A straight line to `to` (base frame) over `seconds`, rest to rest, then 0.2 s still.
    fn move_to(&mut self, to: &Isometry3<f64>, seconds: f64) {
        let (from, n) = (self.pose, (seconds * 1000.0) as u64);
        let f = kinematics::flange_to_hand_tcp();
        for k in 1..=n + 200 {
            let s = 0.5 - 0.5 * (std::f64::consts::PI * (k.min(n) as f64) / n as f64).cos();
            let pose = Isometry3::from_parts(
                from.translation
                    .vector
                    .lerp(&to.translation.vector, s)
                    .into(),
                from.rotation.slerp(&to.rotation, s),
            );
            let q = kinematics::inverse(&pose, self.q[2], &self.q, &f).unwrap();
            self.cycle(q);
        }
        self.pose = *to;
    }

    fn wait(&mut self, seconds: f64) {
        for _ in 0..(seconds * 1000.0) as u64 {
            self.cycle(self.q);
        }
    }

    fn tcp(&self) -> Isometry3<f64> {
        tcp_pose(&self.plant.scene().data, &self.plant.scene().index)
    }

    fn opening(&self) -> f64 {
        let scene = self.plant.scene();
        scene
            .index
            .finger_qpos
            .iter()
            .map(|&a| scene.data.qpos()[a])
            .sum()
    }

    /// Body `name`'s centre in the world.
    fn body(&self, name: &str) -> Vector3<f64> {
        let scene = self.plant.scene();
        let object = scene.index.object_named(name).unwrap();
        (robot_base() * body_pose(&scene.data, object.body))
            .translation
            .vector
    }
}

#[test]
fn the_arm_holds_still_tracks_a_motion_and_our_kinematics_agree_with_the_menageries() {
    let world = Task::StackBlocks.scene();
    let config = scene_of("hold", &world, &PhysicalParams::nominal(&world));
    let mut arm = Arm::at_overview(&config);
    // MuJoCo's TCP where our forward kinematics of its joints puts it.
    let fk = kinematics::forward(&arm.q, &kinematics::flange_to_hand_tcp());
    let mujoco = arm.tcp();
    let d = (mujoco.translation.vector - fk.translation.vector).norm();
    let angle = mujoco.rotation.angle_to(&fk.rotation);
    assert!(
        d < 1e-6 && angle < 1e-6,
        "FK {fk} vs MuJoCo {mujoco}: {d} m, {angle} rad"
    );
    let start = arm.tcp();
    arm.wait(1.0);
    let drift = (arm.tcp().translation.vector - start.translation.vector).norm();
    assert!(
        drift < 1e-4,
        "the arm drifted {:.3} mm holding still",
        drift * 1e3
    );
    let goal = base_pose(&Vector3::new(0.05, -0.1, 0.2), 1.2);
    arm.move_to(&goal, 2.0);
    let miss = (arm.tcp().translation.vector - goal.translation.vector).norm();
    assert!(
        miss < 5e-4,
        "the TCP ended {:.3} mm from its goal",
        miss * 1e3
    );
    assert_eq!(arm.collisions, 0);
}

/// Takes `block` from above with the fingers across its x axis, squeezing with `force_n`, and
/// lifts the hand 15 cm; returns the arm and where the block was.
fn grasp_and_lift(
    name: &str,
    block: &str,
    offset: Vector3<f64>,
    force_n: f64,
) -> (Arm, Vector3<f64>) {
    let world = Task::StackBlocks.scene();
    let config = scene_of(name, &world, &PhysicalParams::nominal(&world));
    let mut arm = Arm::at_overview(&config);
    arm.follow(&world);
    let body = &world.bodies[world.body_index(block).unwrap()];
    let centre = body.pose.translation.vector;
    let yaw = body.pose.rotation.euler_angles().2 + std::f64::consts::FRAC_PI_2;
    let at = |dz: f64| base_pose(&(centre + offset + Vector3::new(0.0, 0.0, dz)), yaw);
    arm.move_to(&at(0.1), 2.0);
    arm.move_to(&at(0.0), 1.5);
    arm.fingers = FingerDrive::Force {
        force_n,
        width_m: 0.046,
    };
    arm.wait(1.0);
    arm.move_to(&at(0.15), 1.0);
    (arm, centre)
}

#[test]
fn a_grasped_block_is_lifted_by_finger_contact_alone() {
    let (arm, centre) = grasp_and_lift("grasp", "green_block", Vector3::zeros(), 20.0);
    assert!(
        (arm.opening() - 0.05).abs() < 0.002,
        "the fingers stop on the 5 cm block: {:.4} m",
        arm.opening()
    );
    let lifted = arm.body("green_block");
    assert!(
        (lifted.z - (centre.z + 0.15)).abs() < 0.005,
        "the block rose with the hand: {:.3} m",
        lifted.z
    );
    assert_eq!(arm.collisions, 0, "holding a block is no collision");
    let (world, facts) = arm.facts.as_ref().unwrap();
    assert_eq!(
        facts.held(),
        world.body_index("green_block"),
        "both fingers touch it"
    );
    assert_eq!(
        facts.events(),
        [Event::Grasped {
            body: "green_block".into()
        }]
    );
    assert!(facts.first_failure().is_none());
}

#[test]
fn a_block_beside_the_closing_fingers_is_not_carried() {
    let (arm, centre) =
        grasp_and_lift("beside", "green_block", Vector3::new(0.06, 0.06, 0.0), 20.0);
    let after = arm.body("green_block");
    assert!(
        (after - centre).norm() < 0.005,
        "the block stays on the table: moved {:?}",
        after - centre
    );
    assert!(
        arm.opening() < 0.04,
        "nothing stopped the fingers at the block's 5 cm: {:.4} m",
        arm.opening()
    );
}

#[test]
fn a_block_held_too_loosely_slips_out() {
    let (arm, centre) = grasp_and_lift("loose", "green_block", Vector3::zeros(), 0.2);
    let after = arm.body("green_block");
    assert!(
        after.z < centre.z + 0.01,
        "a 75 g block squeezed with 0.2 N falls back: {:.3} m",
        after.z
    );
    // The fingers closed on it, then lost it without opening: a dropped object, by name.
    let (_, facts) = arm.facts.as_ref().unwrap();
    assert!(facts.held().is_none());
    let failure = facts.first_failure().expect("a failure named");
    assert!(
        failure == "object-dropped: green_block" || failure == "grasp-slipped: green_block",
        "{failure}"
    );
}

#[test]
fn the_wrist_camera_draws_what_the_pinhole_model_predicts() {
    use osil_mujoco::model::SceneModel;
    use osil_mujoco::render::{labels, WristRenderer};
    use osil_sim::camera::{looking_at, wrist_camera};
    let world = Task::StackBlocks.scene();
    let config = scene_of("camera", &world, &PhysicalParams::nominal(&world));
    let mut scene = SceneModel::load(&config.scene).unwrap();
    let camera = CameraIntrinsics::d435_640x480();
    let mut renderer = WristRenderer::new(&mut scene.data, &scene.index, &camera).unwrap();
    let red = world.bodies[world.body_index("red_block").unwrap()]
        .pose
        .translation
        .vector;
    let top = nalgebra::Point3::from(red + Vector3::new(0.0, 0.0, 0.025));
    // The camera where an operator holds it to look at the red block, 30 cm away.
    let t_o_cam = looking_at(&top, 0.3, &wrist_camera()) * wrist_camera();
    let exposure = renderer
        .render(&mut scene.data, &scene.index, &t_o_cam)
        .unwrap();
    let p = (robot_base() * t_o_cam).inverse() * top;
    let (u, v) = (
        camera.fx * p.x / p.z + camera.cx,
        camera.fy * p.y / p.z + camera.cy,
    );
    let (ui, vi) = (u.round() as u32, v.round() as u32);
    let z = exposure.z[(vi * camera.width + ui) as usize];
    assert!(
        (z - p.z).abs() < 0.002,
        "depth at the block's top centre {z:.4} m, the point is {:.4} m away",
        p.z
    );
    let [r, g, b] = exposure.color.get_pixel(ui, vi).0;
    assert!(
        r > 2 * g.max(b),
        "the block's top is red there: {:?}",
        [r, g, b]
    );
    let labels = labels(&world, &(robot_base() * t_o_cam), &camera, &exposure.z);
    let red_label = world.body_index("red_block").unwrap() as u16 + 1;
    assert_eq!(labels[(vi * camera.width + ui) as usize], red_label);
    let shown = labels.iter().filter(|&&l| l == red_label).count();
    assert!(shown > 2000, "the red block covers {shown} pixels");
}

#[test]
fn the_button_is_a_sprung_cap_that_the_fingertips_push_past_its_travel() {
    use osil_mujoco::model::FINGERTIPS_BELOW_TCP_M;
    let world = Task::PressButton.scene();
    let config = scene_of("button", &world, &PhysicalParams::nominal(&world));
    let mut arm = Arm::at_overview(&config);
    arm.fingers = FingerDrive::Position(0.0);
    let centre = world.bodies[0].pose.translation.vector;
    let top = 0.042;
    let at = |z: f64| {
        base_pose(
            &Vector3::new(centre.x, centre.y, z),
            std::f64::consts::FRAC_PI_2,
        )
    };
    arm.move_to(&at(top + 0.05), 2.0);
    let press = arm.plant.scene().index.button.unwrap();
    let cap = |arm: &Arm| -arm.plant.scene().data.qpos()[press];
    assert!(
        cap(&arm) < 1e-3,
        "the cap rests up: {:.4} m down",
        cap(&arm)
    );
    // The fingertips 9 mm past the cap's top, as the teacher presses.
    arm.move_to(&at(top - 0.009 + FINGERTIPS_BELOW_TCP_M), 2.0);
    let down = cap(&arm);
    assert!(
        down > 0.006,
        "the cap is pushed past its 6 mm travel: {:.4} m",
        down
    );
    assert_eq!(arm.collisions, 0, "pressing a button is no collision");
    arm.move_to(&at(top + 0.05), 1.0);
    assert!(
        cap(&arm) < 1e-3,
        "the spring brings the cap back: {:.4} m down",
        cap(&arm)
    );
}

#[test]
fn a_broken_scene_file_is_refused_naming_the_file_and_mujocos_reason() {
    use osil_mujoco::model::SceneModel;
    let dir = scratch("broken");
    let path = dir.join("scene.xml");
    std::fs::write(
        &path,
        "<mujoco><worldbody><geom type=\"box\" size=\"0.1\"/></worldbody>",
    )
    .unwrap();
    let e = SceneModel::load(&path).err().expect("refused").to_string();
    assert!(
        e.contains(path.to_str().unwrap()) && e.contains("cannot load"),
        "{e}"
    );
    // A scene MuJoCo loads but that is no tabletop of ours: what it lacks is named.
    std::fs::write(
        &path,
        "<mujoco><worldbody><geom type=\"box\" size=\"0.1 0.1 0.1\"/></worldbody></mujoco>",
    )
    .unwrap();
    let e = SceneModel::load(&path).err().expect("refused").to_string();
    assert!(e.contains("has no") && e.contains("joint1"), "{e}");
}
