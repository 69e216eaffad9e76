//! The method closed-loop in MuJoCo's contact physics: `perception_sidecar trials --world
//! mujoco` teaches a task through the controller on the Menagerie Panda, plans it with the
//! offline planner, and runs trials each on a controller of its own whose arm is the
//! scene's Panda — on the mock arm on the virtual clock, and through libfranka-rs on the fake
//! Franka whose robot is the MuJoCo Panda. The world is judged by its own physics.

use std::path::{Path, PathBuf};

use osil_tests::cli::{serial, sidecar_in, text};
use osil_tests::controller::set;
use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> PathBuf {
    osil_tests::cli::scratch("mujoco", name)
}

/// `trials --world mujoco` from the repository's root with `extra`, its report.
fn trials(task: &str, n: &str, out: &Path, extra: &[&str]) -> Value {
    let mut args = vec![
        "trials",
        "--world",
        "mujoco",
        "--task",
        task,
        "--trials",
        n,
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let run = sidecar_in(&repo(), &args);
    assert!(run.status.success(), "{}", text(&run));
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// Every trial of `report` succeeded in the MuJoCo world, each with its physics recorded and
/// its subtasks aligned within 5 mm.
fn assert_all_succeeded(report: &Value, task: &str, n: usize) {
    assert_eq!(report["task"], task);
    assert_eq!(report["world"], "mujoco", "{report:#}");
    let runs = report["trials"].as_array().unwrap();
    assert_eq!(runs.len(), n);
    for t in runs {
        assert_eq!(t["success"], true, "{t:#}");
        assert!(t["failure"].is_null(), "{t:#}");
        assert!(t["physics"]["bodies"].as_array().is_some(), "{t:#}");
        for s in t["subtasks"].as_array().unwrap() {
            assert!(s["final_error_m"].as_f64().unwrap() <= 0.005, "{s:#}");
        }
    }
    assert_eq!(report["success_rate"].as_f64(), Some(1.0));
    assert!(report["failures"].as_object().unwrap().is_empty());
}

#[test]
fn the_button_is_pressed_by_the_fingertips_in_mujoco_on_the_virtual_clock() {
    let _one = serial();
    let out = scratch("press");
    let report = trials("press_button", "2", &out, &[]);
    assert_all_succeeded(&report, "press_button", 2);
    // The demonstration was recorded from the MuJoCo camera through the controller, each
    // trial's world written as a scene of its own.
    let meta = std::fs::read_to_string(out.join("demo/meta.json")).unwrap();
    assert!(meta.contains("sim-panda"), "{meta}");
    assert!(out.join("demo/mujoco/scene.xml").is_file());
    for k in 0..2 {
        let scene = std::fs::read_to_string(out.join(format!("trials/s1_{k}/scene.xml"))).unwrap();
        assert!(
            scene.contains("button/press") && scene.contains("panda.xml"),
            "{scene}"
        );
    }
}

#[test]
fn the_screwdriver_is_picked_by_friction_with_drawn_masses_sizes_and_friction() {
    let _one = serial();
    let out = scratch("screwdriver");
    let report = trials("pick_screwdriver", "2", &out, &["--physics-seed", "7"]);
    assert_all_succeeded(&report, "pick_screwdriver", 2);
    let draws: Vec<&Value> = report["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| &t["physics"])
        .collect();
    for d in &draws {
        assert!(d["seed"].as_u64().is_some(), "{d:#}");
        let body = &d["bodies"][0];
        assert_eq!(body["name"], "screwdriver");
        let friction = body["friction"].as_f64().unwrap();
        assert!((0.5..=1.2).contains(&friction), "{body:#}");
        let size = body["size_factor"].as_f64().unwrap();
        assert!((0.95..=1.05).contains(&size), "{body:#}");
    }
    assert_ne!(draws[0], draws[1], "each trial draws its own physics");
}

#[test]
fn a_trial_runs_on_the_fake_franka_whose_robot_is_the_mujoco_panda() {
    let _one = serial();
    let out = scratch("fake-franka");
    std::fs::create_dir_all(&out).unwrap();
    let shipped = std::fs::read_to_string(repo().join("config/fake-franka.toml")).unwrap();
    let mut table: toml::Table = shipped.parse().unwrap();
    set(
        &mut table,
        &["arm", "fake_franka"],
        "bind",
        "127.0.0.44".into(),
    );
    set(&mut table, &["arm", "fake_franka"], "lockstep", true.into());
    let config = out.join("fake-franka.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let report = trials(
        "press_button",
        "1",
        &out,
        &[
            "--arm",
            "fake-franka",
            "--clock",
            "wall",
            "--config",
            config.to_str().unwrap(),
        ],
    );
    assert_all_succeeded(&report, "press_button", 1);
    assert_eq!(report["arm"], "fake-franka");
    let log = std::fs::read_to_string(out.join("trials/s1_0/controller.log")).unwrap();
    assert!(log.contains("fake-franka"), "{log}");
}

#[test]
fn the_mujoco_world_refuses_what_it_cannot_do_by_name() {
    let out = scratch("refusals");
    let live = sidecar_in(
        &repo(),
        &[
            "trials",
            "--world",
            "mujoco",
            "--task",
            "press_button",
            "--rig",
            "live",
            "--clock",
            "wall",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!live.status.success());
    assert!(
        text(&live).contains("--world mujoco runs on the simulated rig"),
        "{}",
        text(&live)
    );
    let seed = sidecar_in(
        &repo(),
        &[
            "trials",
            "--task",
            "press_button",
            "--physics-seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(!seed.status.success());
    assert!(
        text(&seed).contains("add --world mujoco"),
        "{}",
        text(&seed)
    );
    // A machine without a renderer: MuJoCo's EGL finds no driver.
    let run = std::process::Command::new(osil_tests::binary("perception_sidecar"))
        .current_dir(repo())
        .env("__EGL_VENDOR_LIBRARY_FILENAMES", "/nonexistent.json")
        .env("__EGL_VENDOR_LIBRARY_DIRS", "/nonexistent")
        .args([
            "teach",
            "--world",
            "mujoco",
            "--task",
            "press_button",
            "--out",
        ])
        .arg(out.join("demo"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let said = text(&run);
    assert!(
        said.contains("renderer") && said.contains("libegl-mesa0"),
        "{said}"
    );
}
