//! One control cycle's compute time, per workload, as a distribution (p50 … p99.9, max) over
//! many cycles and several runs, beside the bare rsruckig tracker step measured in the same
//! run as the peer (our cycle / Ruckig alone).
//!
//! Every workload is deterministic, so each run repeats the same cycles. Two views:
//! "raw" is what the clock saw (this machine's preemptions included; median of each
//! percentile over the runs, max of the worst run); "intrinsic" takes each cycle's fastest
//! time over the runs, which removes preemptions (random) and keeps the computation (fixed).
//!
//! `cargo bench -p rt_controller --bench cycle [-- --cycles N --runs R]`

use std::hint::black_box;

use hdrhistogram::Histogram;
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use osil_fake_robot::panda::SimPanda;
use osil_shared::cli::number_arg;
use osil_shared::config::{load_toml, ControllerConfig};
use osil_shared::se3::isometry_from_rows;
use rsruckig::prelude::*;
use rt_controller::arm::gripper::GripperLink;
use rt_controller::arm::{ArmState, CycleHandler, CycleOutput};
use rt_controller::control::{Controller, Job};
use rt_controller::motion::replay::ReplayPlan;
use rt_controller::rt::now_ns;

/// What the controller reads of the simulated Panda.
fn arm_state(sim: &SimPanda) -> ArmState {
    ArmState {
        pose: sim.measured(),
        commanded: sim.commanded(),
        gripper_width_m: sim.hand().width_m(),
        time_s: sim.time_s(),
        joints: sim.reports_joints().then(|| sim.joints().q_d),
    }
}

fn config() -> ControllerConfig {
    load_toml(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml"))
        .unwrap()
}

/// Times `cycles` calls of the controller's `on_cycle` on `sim` (the simulated arm ticks
/// outside the timed region), optionally retargeting every 200 cycles.
fn time_controller(
    config: &ControllerConfig,
    mut sim: SimPanda,
    job: Job,
    cycles: usize,
    retarget: bool,
    times: &mut Vec<u64>,
) {
    let start = isometry_from_rows(&config.arm.sim.initial_pose).unwrap();
    let mut controller = Controller::new(
        job,
        &config.limits,
        &config.workspace,
        GripperLink::new(0.08),
        Default::default(),
    );
    sim.begin_motion().unwrap();
    controller.on_start(&arm_state(&sim));
    let inbox = controller.handles().targets;
    for k in 0..cycles {
        if retarget && k % 200 == 0 {
            let a = k as f64 / 200.0;
            let offset = Vector3::new(
                0.04 * (a * 0.7).sin(),
                0.04 * (a * 1.3).cos(),
                0.02 * a.sin(),
            );
            let rotation =
                UnitQuaternion::from_scaled_axis(Vector3::z() * 0.2 * a.cos()) * start.rotation;
            let _ = inbox.push(Isometry3::from_parts(
                (start.translation.vector + offset).into(),
                rotation,
            ));
        }
        let state = arm_state(&sim);
        let t0 = now_ns();
        let out = black_box(controller.on_cycle(&state, 1));
        times.push((now_ns() - t0).max(1));
        let (CycleOutput::Continue(pose) | CycleOutput::Finish(pose)) = out;
        sim.tick(Some(&pose))
            .expect("the controller stays within the Panda's limits");
    }
}

/// The peer: rsruckig's 6-DoF tracker alone, following a moving sine target.
fn time_bare_trackig(cycles: usize, times: &mut Vec<u64>) {
    let mut otg = Trackig::<6, IgnoreErrorHandler>::new(None, 0.001);
    let mut input = InputParameter::<6>::new(None);
    let mut output = OutputParameter::<6>::new(None);
    let mut target = TargetState::<6>::new(None);
    input.synchronization = Synchronization::None;
    for i in 0..6 {
        input.max_velocity[i] = 0.14;
        input.max_acceleration[i] = 1.4;
        input.max_jerk[i] = 140.0;
    }
    for k in 0..cycles {
        let t = k as f64 * 0.001;
        for i in 0..6 {
            target.position[i] = 0.02 * (t * (1.0 + i as f64 * 0.1)).sin();
            target.velocity[i] = 0.02 * (1.0 + i as f64 * 0.1) * (t * (1.0 + i as f64 * 0.1)).cos();
        }
        let t0 = now_ns();
        let _ = black_box(otg.update(&target, &input, &mut output));
        times.push((now_ns() - t0).max(1));
        output.pass_to_input(&mut input);
    }
}

fn percentiles(times: &[u64]) -> [f64; 4] {
    let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3).unwrap();
    for &t in times {
        h.record(t).unwrap();
    }
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
    [us(0.5), us(0.99), us(0.999), h.max() as f64 / 1000.0]
}

fn main() {
    let cycles = number_arg("--cycles", 100_000);
    let runs = number_arg("--runs", 5);
    let config = config();
    let start = isometry_from_rows(&config.arm.sim.initial_pose).unwrap();
    let replay = || Job::Replay {
        plan: ReplayPlan::circle(0.02, 2.0, cycles as f64 / 1000.0 + 1.0, &config.limits).unwrap(),
    };
    let cartesian = || SimPanda::new(&config.arm.sim);
    type Work<'a> = Box<dyn Fn(&mut Vec<u64>) + 'a>;
    let workloads: [(&str, Work); 5] = [
        (
            "hold (settled)",
            Box::new(|t| {
                time_controller(
                    &config,
                    cartesian(),
                    Job::Hold {
                        seconds: f64::INFINITY,
                    },
                    cycles,
                    false,
                    t,
                )
            }),
        ),
        (
            "go-to, new target every 200 cycles",
            Box::new(|t| {
                let go_to = Job::GoTo { pose: start };
                time_controller(&config, cartesian(), go_to, cycles, true, t)
            }),
        ),
        (
            "go-to, joints seen (joint-rate governor)",
            Box::new(|t| {
                let joints = SimPanda::with_joints(&config.arm.sim);
                let go_to = Job::GoTo { pose: start };
                time_controller(&config, joints, go_to, cycles, true, t)
            }),
        ),
        (
            "replay (tracker every cycle)",
            Box::new(|t| time_controller(&config, cartesian(), replay(), cycles, false, t)),
        ),
        (
            "peer: bare rsruckig Trackig<6>",
            Box::new(|t| time_bare_trackig(cycles, t)),
        ),
    ];
    println!("one control cycle's compute, {runs} runs × {cycles} cycles, µs");
    println!(
        "{:<38} | {:>7} {:>7} {:>7} {:>8} | {:>7} {:>7} {:>7} {:>8}",
        "", "raw p50", "p99", "p99.9", "max", "intr p50", "p99", "p99.9", "max"
    );
    let mut p50s = Vec::new();
    for (name, work) in &workloads {
        let all: Vec<Vec<u64>> = (0..runs)
            .map(|_| {
                let mut t = Vec::with_capacity(cycles);
                work(&mut t);
                t
            })
            .collect();
        let mut raw: Vec<[f64; 4]> = all.iter().map(|t| percentiles(t)).collect();
        let mut median = |i: usize| {
            raw.sort_by(|a, b| a[i].total_cmp(&b[i]));
            raw[raw.len() / 2][i]
        };
        let (p50, p99, p999) = (median(0), median(1), median(2));
        let max = raw.iter().map(|r| r[3]).fold(0.0, f64::max);
        let fastest: Vec<u64> = (0..cycles)
            .map(|k| all.iter().map(|t| t[k]).min().unwrap())
            .collect();
        let intrinsic = percentiles(&fastest);
        println!(
            "{name:<38} | {p50:>7.2} {p99:>7.2} {p999:>7.2} {max:>8.2} | {:>8.2} {:>7.2} {:>7.2} {:>8.2}",
            intrinsic[0], intrinsic[1], intrinsic[2], intrinsic[3]
        );
        p50s.push(p50);
    }
    println!(
        "ratio replay cycle / bare tracker (raw p50): {:.2}",
        p50s[3] / p50s[4]
    );
    println!(
        "ratio go-to with joints seen / without (raw p50): {:.2}",
        p50s[2] / p50s[1]
    );
}
