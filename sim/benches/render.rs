//! The wrist camera's frame rate, on one thread and on every core: 640×480 colour + depth +
//! labels of a tabletop with five bodies (blocks, a cup, a capsule and a compound two-part
//! object) under a light with shadows, from a wrist-like viewpoint that moves a little every
//! frame.
//! `cargo bench -p osil-sim --bench render [-- --frames N]`

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use osil_shared::camera::CameraIntrinsics;
use osil_sim::synthetic::look_at;
use osil_sim::{Body, BodyKind, DepthModel, Part, Renderer, Shape, Surface, World};

fn scene() -> World {
    let mut world = World::table(Surface::Checker {
        a: [150, 140, 120],
        b: [135, 125, 105],
        size_m: 0.05,
    });
    let at = |x: f64, y: f64, z: f64, yaw: f64| {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
        )
    };
    let block = |name: &str, color, x, y, yaw| {
        Body::single(
            name,
            Shape::Cuboid {
                half: Vector3::repeat(0.025),
            },
            Surface::Solid(color),
            at(x, y, 0.025, yaw),
        )
    };
    world
        .bodies
        .push(block("red", [200, 40, 40], 0.0, 0.0, 0.3));
    world
        .bodies
        .push(block("green", [40, 170, 60], 0.08, 0.05, -0.2));
    world.bodies.push(Body::single(
        "cup",
        Shape::Cylinder {
            radius: 0.04,
            half_height: 0.05,
        },
        Surface::Solid([230, 230, 235]),
        at(-0.09, 0.06, 0.05, 0.0),
    ));
    world.bodies.push(Body::single(
        "marker",
        Shape::Capsule {
            radius: 0.01,
            half_length: 0.05,
        },
        Surface::Solid([40, 40, 200]),
        Isometry3::from_parts(
            Translation3::new(0.05, -0.08, 0.01),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2),
        ),
    ));
    world.bodies.push(Body {
        name: "screwdriver".into(),
        kind: BodyKind::Movable,
        pose: at(-0.06, -0.07, 0.012, 0.6),
        parts: vec![
            Part {
                shape: Shape::Cylinder {
                    radius: 0.012,
                    half_height: 0.04,
                },
                offset: Isometry3::rotation(Vector3::new(0.0, std::f64::consts::FRAC_PI_2, 0.0)),
                surface: Surface::Solid([220, 180, 30]),
            },
            Part {
                shape: Shape::Cylinder {
                    radius: 0.003,
                    half_height: 0.04,
                },
                offset: Isometry3::from_parts(
                    Translation3::new(0.08, 0.0, 0.0),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::y_axis(),
                        std::f64::consts::FRAC_PI_2,
                    ),
                ),
                surface: Surface::Solid([160, 160, 170]),
            },
        ],
    });
    world
}

/// Per-frame times (ms, sorted) of `frames` renders on `threads` threads, and a checksum of
/// the labels (the same on any number of threads).
fn measure(world: &World, frames: usize, threads: usize) -> (Vec<f64>, u64) {
    let camera = CameraIntrinsics::d435_640x480();
    let renderer = Renderer::new(&camera);
    let sensor = DepthModel::default();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    let mut ms = Vec::with_capacity(frames);
    let mut checksum = 0u64;
    for i in 0..frames {
        let a = i as f64 * 0.01;
        let eye = Vector3::new(0.05 * a.sin(), -0.25 + 0.02 * a.cos(), 0.35);
        let pose = look_at(eye, Vector3::new(0.0, 0.0, 0.02));
        let t = Instant::now();
        let view = pool.install(|| renderer.render(world, &pose, &sensor, i as u64));
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        checksum += view.labels.iter().map(|&l| u64::from(l)).sum::<u64>();
    }
    ms.sort_by(f64::total_cmp);
    (ms, checksum)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames: usize = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(300);
    let world = scene();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!("render 640×480 (colour, depth, labels; 5 bodies, shadows), {frames} frames");
    let mut medians = Vec::new();
    for threads in [1, cores] {
        let (ms, checksum) = measure(&world, frames, threads);
        let q = |p: f64| ms[((ms.len() - 1) as f64 * p).round() as usize];
        println!(
            "  {threads} thread(s), per frame ms: p50 {:.2}  p90 {:.2}  p99 {:.2}  max {:.2}   →  {:.0} frames/s at the median (target ≥ 60)  (label checksum {checksum})",
            q(0.5),
            q(0.9),
            q(0.99),
            ms[ms.len() - 1],
            1e3 / q(0.5)
        );
        medians.push(q(0.5));
    }
    println!(
        "  {cores} threads against 1: {:.2}× the frame rate",
        medians[0] / medians[1]
    );
}
