//! Cloud pairs for the peer comparison (`bench/compare_gicp.py`), and our timing on them.
//!
//! `cargo bench -p perception_sidecar --bench gicp_pairs -- --write DIR` writes pairs of a
//! 5 cm box and a cup-sized cylinder at 0.4 m, 2000 + 2000 points, 1 mm noise, 10° + 3 cm
//! (`DIR/<k>.keyframe.xyz`, `DIR/<k>.live.xyz`, `DIR/<k>.truth.txt`: the 4×4 ΔT_cam with
//! live = ΔT·keyframe, then the object centre in the keyframe frame).
//! `… -- --pairs DIR [--repeats R]` aligns every pair with the keyframe side prepared once,
//! one thread, and prints JSON: per-frame time (median over repeats) and errors, plain GICP
//! and with RANSAC.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Matrix4, Point3, Translation3, UnitQuaternion, Vector3};
use osil_shared::se3::isometry_from_matrix;
use osil_sim::synthetic::{cup, small_cube, surface_view};
use perception_sidecar::register::gicp::{GicpParams, PreparedCloud};
use perception_sidecar::register::robust::{align_robust, RobustParams};

fn arg(name: &str) -> Option<String> {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .cloned()
}

fn write_xyz(path: &Path, points: &[Point3<f64>]) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    for p in points {
        writeln!(f, "{} {} {}", p.x, p.y, p.z).unwrap();
    }
}

fn read_xyz(path: &Path) -> Vec<Point3<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
            Point3::new(v[0], v[1], v[2])
        })
        .collect()
}

fn write_pairs(dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let objects = [small_cube(), cup()];
    let mut k = 0;
    for (o, object) in objects.iter().enumerate() {
        for i in 0..5 {
            let az = 0.7 * i as f64 + o as f64;
            let eye = Vector3::new(0.25 * az.cos(), 0.25 * az.sin(), 0.31);
            let kf = Isometry3::face_towards(
                &Point3::from(eye),
                &Point3::new(0.0, 0.0, 0.03),
                &-Vector3::z(),
            );
            let axis = Vector3::new(az.sin(), 0.4, az.cos()).normalize();
            let delta = Isometry3::from_parts(
                Translation3::new(0.02 * az.cos(), 0.015, -0.015 * az.sin()),
                UnitQuaternion::from_scaled_axis(axis * 10f64.to_radians()),
            );
            let keyframe = surface_view(object, &kf, 2000, 0.001, 10 + k);
            let live = surface_view(object, &(kf * delta.inverse()), 2000, 0.001, 20 + k);
            write_xyz(&dir.join(format!("{k}.keyframe.xyz")), &keyframe.points);
            write_xyz(&dir.join(format!("{k}.live.xyz")), &live.points);
            let m = delta.to_homogeneous();
            let c = kf.inverse() * Point3::from(object.pose.translation.vector);
            let mut truth = String::new();
            for r in 0..4 {
                truth += &format!("{} {} {} {}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)], m[(r, 3)]);
            }
            truth += &format!("{} {} {}\n", c.x, c.y, c.z);
            std::fs::write(dir.join(format!("{k}.truth.txt")), truth).unwrap();
            k += 1;
        }
    }
    println!("wrote {k} pairs to {}", dir.display());
}

fn read_truth(path: &Path) -> (Isometry3<f64>, Point3<f64>) {
    let v: Vec<f64> = std::fs::read_to_string(path)
        .unwrap()
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    (
        isometry_from_matrix(&Matrix4::from_row_slice(&v[..16])).unwrap(),
        Point3::new(v[16], v[17], v[18]),
    )
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time_pairs(dir: &Path, repeats: usize) {
    let gicp = GicpParams::default();
    let mut rows = Vec::new();
    let mut k = 0;
    while dir.join(format!("{k}.truth.txt")).exists() {
        let keyframe = read_xyz(&dir.join(format!("{k}.keyframe.xyz")));
        let live = read_xyz(&dir.join(format!("{k}.live.xyz")));
        let (truth, centre) = read_truth(&dir.join(format!("{k}.truth.txt")));
        let t = Instant::now();
        let prepared_keyframe = PreparedCloud::new(&keyframe, gicp.neighbours);
        let keyframe_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut entry = serde_json::Map::new();
        entry.insert("pair".into(), k.into());
        entry.insert("keyframe_prepare_ms".into(), keyframe_ms.into());
        for (name, ransac) in [
            (
                "gicp",
                RobustParams {
                    enabled: false,
                    ..Default::default()
                },
            ),
            ("gicp_ransac", RobustParams::default()),
        ] {
            let mut times = Vec::with_capacity(repeats);
            let mut estimate = Isometry3::identity();
            for _ in 0..repeats {
                let t = Instant::now();
                let prepared_live = PreparedCloud::new(&live, gicp.neighbours);
                let r = align_robust(
                    &prepared_live,
                    &prepared_keyframe,
                    &gicp,
                    &ransac,
                    &Default::default(),
                );
                times.push(t.elapsed().as_secs_f64() * 1e3);
                estimate = r.live_to_keyframe.inverse();
            }
            let centre_err = (estimate * centre - truth * centre).norm();
            let rot_err = estimate.rotation.angle_to(&truth.rotation).to_degrees();
            entry.insert(name.into(), serde_json::json!({ "per_frame_ms": median(&mut times), "centre_error_mm": centre_err * 1e3, "rotation_error_deg": rot_err }));
        }
        rows.push(serde_json::Value::Object(entry));
        k += 1;
    }
    println!("{}", serde_json::to_string(&rows).unwrap());
}

fn main() {
    if let Some(dir) = arg("--write") {
        write_pairs(&PathBuf::from(dir));
    } else {
        let dir = PathBuf::from(arg("--pairs").unwrap_or_else(|| "target/gicp-pairs".into()));
        if !dir.join("0.truth.txt").exists() {
            write_pairs(&dir);
        }
        time_pairs(
            &dir,
            arg("--repeats").and_then(|r| r.parse().ok()).unwrap_or(15),
        );
    }
}
