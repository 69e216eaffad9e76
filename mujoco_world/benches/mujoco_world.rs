//! The MuJoCo world's costs beside osil-sim's: one control cycle's physics step (the arm
//! holding, and tracking a motion with a block in the hand), and one wrist-camera frame —
//! MuJoCo's renderer drawing colour, depth, and both, and osil-sim's ray caster drawing
//! colour, depth and labels — of the same stack_blocks scene from the same pose.
//! `bash scripts/with_mujoco.sh cargo bench -p osil-mujoco --bench mujoco_world [-- --frames N --steps N]`

use std::time::Instant;

use mujoco_rs::renderer::MjRenderer;
use nalgebra::Isometry3;
use osil_fake_robot::plant::{FingerDrive, JointTarget, Plant};
use osil_mujoco::library::panda_dir;
use osil_mujoco::model::{tcp_pose, SceneModel};
use osil_mujoco::render::WristRenderer;
use osil_mujoco::{scene, MujocoPlant, PhysicalParams};
use osil_shared::camera::CameraIntrinsics;
use osil_shared::cli::number_arg;
use osil_shared::config::MujocoConfig;
use osil_shared::kinematics;
use osil_sim::camera::{robot_base, wrist_camera};
use osil_sim::script::tcp_pose as tip_pose;
use osil_sim::teacher::{OVERVIEW_TIP, OVERVIEW_YAW};
use osil_sim::{DepthModel, Renderer, Task};

/// Median and 90th percentile of `samples` (ms or µs, as given).
fn percentiles(samples: &mut [f64]) -> (f64, f64) {
    samples.sort_by(f64::total_cmp);
    let at = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

/// The physics step (µs) over `steps` cycles holding still, then tracking a 10 cm line.
fn physics(config: &MujocoConfig, steps: usize) -> (Vec<f64>, Vec<f64>) {
    let start = robot_base().inverse() * tip_pose(&OVERVIEW_TIP, OVERVIEW_YAW);
    let q0 = kinematics::start_joints(&start).expect("the overview pose is reachable");
    let mut plant = MujocoPlant::load(config, None).expect("the scene loads");
    plant.place(&q0, 0.08);
    let flange = kinematics::flange_to_hand_tcp();
    let (mut holding, mut moving) = (Vec::new(), Vec::new());
    let mut q = q0;
    for k in 0..2 * steps {
        let target = if k < steps {
            JointTarget {
                q: q0,
                dq: [0.0; 7],
            }
        } else {
            let s = (k - steps) as f64 / steps as f64;
            let pose = Isometry3::translation(0.1 * s, 0.0, -0.05 * s) * start;
            let next = kinematics::inverse(&pose, q[2], &q, &flange).expect("a reachable line");
            let dq = std::array::from_fn(|i| (next[i] - q[i]) / 1e-3);
            q = next;
            JointTarget { q, dq }
        };
        let t = Instant::now();
        plant.step(&target, FingerDrive::Position(0.08), k as f64 * 1e-3);
        let us = t.elapsed().as_secs_f64() * 1e6;
        if k < steps {
            holding.push(us);
        } else {
            moving.push(us);
        }
    }
    (holding, moving)
}

/// MuJoCo's frame (ms) with colour and depth, colour only and depth only, over `frames`.
fn mujoco_frames(config: &MujocoConfig, frames: usize, camera: &CameraIntrinsics) -> [Vec<f64>; 3] {
    let mut scene = SceneModel::load(&config.scene).expect("the scene loads");
    let t_o_cam = tcp_pose(&scene.data, &scene.index) * wrist_camera();
    let mut both = WristRenderer::new(&mut scene.data, &scene.index, camera).expect("a renderer");
    let mut times = [Vec::new(), Vec::new(), Vec::new()];
    for _ in 0..frames {
        let t = Instant::now();
        both.render(&mut scene.data, &scene.index, &t_o_cam)
            .expect("a frame");
        times[0].push(t.elapsed().as_secs_f64() * 1e3);
    }
    for (slot, (rgb, depth)) in [(1, (true, false)), (2, (false, true))] {
        let mut one = MjRenderer::builder()
            .width(camera.width)
            .height(camera.height)
            .rgb(rgb)
            .depth(depth)
            .camera(mujoco_rs::prelude::MjvCamera::new_fixed(
                scene.index.camera.1,
            ))
            .build(scene.data.model())
            .expect("a renderer");
        for _ in 0..frames {
            let t = Instant::now();
            one.sync_data(&mut scene.data).expect("synced");
            one.render().expect("a frame");
            times[slot].push(t.elapsed().as_secs_f64() * 1e3);
        }
    }
    times
}

fn main() {
    let (frames, steps) = (number_arg("--frames", 30), number_arg("--steps", 5000));
    let world = Task::StackBlocks.scene();
    let camera = CameraIntrinsics::d435_640x480();
    let path = std::env::temp_dir().join(format!("osil-bench-scene-{}.xml", std::process::id()));
    let xml = scene::mjcf(
        &world,
        &PhysicalParams::nominal(&world),
        &panda_dir().expect("the Panda"),
        &camera,
    );
    scene::write(&path, &xml).expect("the scene is written");
    let config = MujocoConfig {
        scene: path.clone(),
        collision_force_n: 20.0,
        collision_torque_nm: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0],
    };
    let (mut holding, mut moving) = physics(&config, steps);
    let (h50, h90) = percentiles(&mut holding);
    let (m50, m90) = percentiles(&mut moving);
    println!(
        "physics step (1 ms of the Panda and {} bodies), {steps} cycles each:",
        world.bodies.len()
    );
    println!("  holding   p50 {h50:7.1} µs  p90 {h90:7.1} µs");
    println!(
        "  moving    p50 {m50:7.1} µs  p90 {m90:7.1} µs  ({:.1} % of the 1 ms cycle)",
        m50 / 10.0
    );
    let [mut both, mut rgb, mut depth] = mujoco_frames(&config, frames, &camera);
    let t_world_cam = robot_base() * {
        let scene = SceneModel::load(&config.scene).expect("the scene loads");
        tcp_pose(&scene.data, &scene.index) * wrist_camera()
    };
    let osil = Renderer::new(&camera);
    let mut sim = Vec::new();
    for k in 0..frames {
        let t = Instant::now();
        let pose = t_world_cam * Isometry3::translation(0.0, 0.0, 1e-4 * k as f64);
        osil.render(&world, &pose, &DepthModel::default(), k as u64);
        sim.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let (b50, b90) = percentiles(&mut both);
    let (r50, r90) = percentiles(&mut rgb);
    let (d50, d90) = percentiles(&mut depth);
    let (s50, s90) = percentiles(&mut sim);
    println!("wrist camera frame, 640×480, {frames} frames each:");
    println!("  MuJoCo colour + depth  p50 {b50:7.1} ms  p90 {b90:7.1} ms");
    println!("  MuJoCo colour          p50 {r50:7.1} ms  p90 {r90:7.1} ms");
    println!("  MuJoCo depth           p50 {d50:7.1} ms  p90 {d90:7.1} ms");
    println!("  osil-sim colour + depth + labels  p50 {s50:7.1} ms  p90 {s90:7.1} ms");
    println!("  MuJoCo / osil-sim (colour + depth): {:.2}×", b50 / s50);
    let _ = std::fs::remove_file(&path);
}
