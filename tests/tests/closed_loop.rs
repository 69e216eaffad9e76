//! The whole method in closed loop: `perception_sidecar trials` teaches a task, plans it from
//! the teacher's ground truth, starts `rt_controller serve` and runs randomised trials with
//! the simulated wrist camera; `perception_sidecar run` runs a plan against a controller
//! this test serves. Both processes are the real binaries.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use osil_shared::demo::{write_json, HandEyeFile};
use osil_sim::camera::wrist_camera;
use osil_tests::binary;
use osil_tests::cli::{serial, sidecar, sidecar_in, text};
use osil_tests::controller::{mock_config, set, start_controller};
use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scratch(name: &str) -> PathBuf {
    osil_tests::cli::scratch("closed-loop", name)
}

/// Runs `trials` from the repository's root, as a user does (a relative path in `extra` is
/// the repository's), and returns its report.
fn trials(task: &str, n: &str, seed: &str, out: &Path, extra: &[&str]) -> Value {
    let config = repo().join("config/mock.toml");
    let mut args = vec![
        "trials",
        "--task",
        task,
        "--trials",
        n,
        "--seed",
        seed,
        "--out",
        out.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let run = sidecar_in(&repo(), &args);
    assert!(run.status.success(), "{}", text(&run));
    serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap()
}

/// The report's contract, and the acceptance figures on every subtask of every trial.
fn assert_successful(report: &Value, task: &str, trials: usize) {
    assert_eq!(report["task"], task);
    assert_eq!(report["success_rate"].as_f64(), Some(1.0), "{report:#}");
    assert!(
        report["mean_iterations"].as_f64().unwrap() <= 6.0,
        "{report:#}"
    );
    let runs = report["trials"].as_array().unwrap();
    assert_eq!(runs.len(), trials);
    for t in runs {
        assert_eq!(t["success"], true);
        for s in t["subtasks"].as_array().unwrap() {
            assert_eq!(s["converged"], true, "{s:#}");
            assert!(s["iterations"].as_u64().unwrap() >= 1);
            assert!(s["final_error_m"].as_f64().unwrap() <= 0.005, "{s:#}");
            // 1.5°: over 20 trials a subtask's rotation error reaches 1.28–1.33° (docs/closed_loop.md's
            // tables). Stack seed 1's last place ends 0.98° and 1.27° off in these two trials
            // since the base frame stands 12 cm lower (0.73° at most before): the same world
            // in other coordinates, so presumably a grid aligned with them moved.
            assert!(s["final_error_deg"].as_f64().unwrap() <= 1.5, "{s:#}");
        }
    }
}

#[test]
fn stack_blocks_succeeds_end_to_end_with_figures_and_a_latency_profile() {
    let _one = serial();
    let out = scratch("stack");
    let report = trials("stack_blocks", "2", "1", &out, &[]);
    assert_successful(&report, "stack_blocks", 2);
    for t in report["trials"].as_array().unwrap() {
        assert_eq!(t["subtasks"].as_array().unwrap().len(), 4);
    }
    for png in ["success.png", "iterations.png", "trajectory.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap();
        assert!(bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"), "{png}");
    }
    let latency = &report["latency"];
    assert_eq!(latency["clock"], "virtual");
    assert!(latency["stages_ms"]["register"]["count"].as_u64().unwrap() >= 8);
    // On the virtual clock photon → motion is the modelled latency plus at most a cycle.
    let modelled = latency["modelled"]["camera_ms"].as_f64().unwrap()
        + latency["modelled"]["perception_ms"].as_f64().unwrap();
    let p50 = latency["photon_to_motion_ms"]["p50"].as_f64().unwrap();
    assert!(
        (modelled..=modelled + 1.5).contains(&p50),
        "{p50} vs {modelled}"
    );
}

/// `config/align_neural.toml` with its models replaced by the committed stand-ins
/// (`perception_sidecar/tests/fixtures`, the real exports' I/O), written to `dir`.
fn neural_config_on_stand_ins(dir: &Path) -> PathBuf {
    let fixtures = repo().join("perception_sidecar/tests/fixtures");
    let stand_in = |name: &str| fixtures.join(name).display().to_string();
    let shipped = std::fs::read_to_string(repo().join("config/align_neural.toml")).unwrap();
    let config = shipped
        .replace(
            "models/dinov2_vitl14_reg.onnx",
            &stand_in("tiny_encoder.onnx"),
        )
        .replace(
            "models/sam2.1_hiera_large.encoder.onnx",
            &stand_in("tiny_sam2_encoder.onnx"),
        )
        .replace(
            "models/sam2.1_hiera_large.decoder.onnx",
            &stand_in("tiny_sam2_decoder.onnx"),
        )
        .replace("skip_tokens = 5", "skip_tokens = 1")
        .replace("threads = 4", "threads = 1")
        .replace("[\"cuda\", \"cpu\"]", "[\"cpu\"]");
    assert_ne!(
        config, shipped,
        "the shipped config names the models it did"
    );
    std::fs::create_dir_all(dir).unwrap();
    let path = dir.join("align_neural.toml");
    std::fs::write(&path, config).unwrap();
    path
}

#[test]
fn stack_blocks_succeeds_with_the_neural_localiser_selected_in_config() {
    assert!(
        std::env::var_os("ORT_DYLIB_PATH").is_some(),
        "run through scripts/with_onnxruntime.sh (it sets ORT_DYLIB_PATH)"
    );
    let _one = serial();
    let out = scratch("neural");
    let config = neural_config_on_stand_ins(&out.join("config"));
    let report = trials(
        "stack_blocks",
        "2",
        "1",
        &out.join("trials"),
        &["--align-config", config.to_str().unwrap()],
    );
    assert_successful(&report, "stack_blocks", 2);
    assert_eq!(
        report["localizer"], "neural",
        "the report names the localiser"
    );
}

/// The neural localiser on the real weights the CPU runs (DINOv2-S features, MobileSAM;
/// `scripts/install_real_models.sh` puts them where the shipped config names them, from the
/// repository's root): the shipped config as a user runs it, in closed loop.
#[test]
fn press_button_succeeds_on_the_real_weights_on_the_cpu() {
    assert!(
        std::env::var_os("OSIL_REAL_MODELS").is_some(),
        "run through scripts/with_onnxruntime.sh (it installs the real weights)"
    );
    let _one = serial();
    let out = scratch("real-weights");
    let shipped = ["--align-config", "config/align_mobilesam_dinov2s.toml"];
    let report = trials("press_button", "2", "1", &out, &shipped);
    assert_eq!(report["localizer"], "neural");
    assert_eq!(report["success_rate"].as_f64(), Some(1.0), "{report:#}");
    for t in report["trials"].as_array().unwrap() {
        for s in t["subtasks"].as_array().unwrap() {
            assert_eq!(s["converged"], true, "{s:#}");
            // The button's pose from real masks: within 5 mm and 3° (the weight-free
            // localiser's bounds are 5 mm and 1.5°; MobileSAM's outline of the box is
            // coarser than the renderer's).
            assert!(s["final_error_m"].as_f64().unwrap() <= 0.005, "{s:#}");
            assert!(s["final_error_deg"].as_f64().unwrap() <= 3.0, "{s:#}");
        }
    }
}

#[test]
fn press_button_succeeds_and_the_virtual_clock_makes_it_repeatable() {
    let _one = serial();
    let a = trials("press_button", "2", "5", &scratch("button-a"), &[]);
    assert_successful(&a, "press_button", 2);
    let b = trials("press_button", "2", "5", &scratch("button-b"), &[]);
    let path = |r: &Value| -> Vec<(Value, Value)> {
        r["trials"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|t| t["subtasks"].as_array().unwrap().clone())
            .map(|s| (s["frobenius"].clone(), s["final_error_m"].clone()))
            .collect()
    };
    assert_eq!(path(&a), path(&b), "the same seed must give the same run");
}

#[test]
fn trials_over_several_demonstrations_report_each_one_and_their_spread() {
    let _one = serial();
    let out = scratch("demos");
    let report = trials("press_button", "1", "3", &out, &["--demos", "2"]);
    let demos = report["demos"].as_array().unwrap();
    let seeds: Vec<u64> = demos.iter().map(|d| d["seed"].as_u64().unwrap()).collect();
    assert_eq!(seeds, [3, 4], "{report}");
    for d in demos {
        assert_eq!(d["trials"], 1, "{d}");
        assert!(d["refused"].is_null(), "{d}");
        let seed = d["seed"].as_u64().unwrap();
        assert!(out.join(format!("demos/{seed}/plan/plan.json")).is_file());
    }
    let trial_seeds: Vec<u64> = report["trials"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["demo_seed"].as_u64().unwrap())
        .collect();
    assert_eq!(trial_seeds, [3, 4]);
    let spread = &report["demo_spread"];
    let rates: Vec<f64> = demos
        .iter()
        .map(|d| d["success_rate"].as_f64().unwrap())
        .collect();
    assert_eq!(
        spread["min_success_rate"].as_f64().unwrap(),
        rates.iter().copied().fold(1.0, f64::min)
    );
    assert_eq!(
        spread["max_success_rate"].as_f64().unwrap(),
        rates.iter().copied().fold(0.0, f64::max)
    );
}

#[test]
fn a_demonstration_the_workspace_rules_out_is_refused_at_planning_and_counted_failed() {
    let _one = serial();
    let out = scratch("refused-demos");
    std::fs::create_dir_all(&out).unwrap();
    // A floor 10 mm above the table (0.13 m in the base frame, the table top 0.12 m up it),
    // above the teacher's lowest fingertip (8 mm): tea's bag grasp lies below it.
    let mock = std::fs::read_to_string(repo().join("config/mock.toml")).unwrap();
    let config = out.join("high_floor.toml");
    let raised = mock.replace("min = [0.15, -0.6, 0.005]", "min = [0.15, -0.6, 0.130]");
    std::fs::write(&config, raised).unwrap();
    let run = sidecar(&[
        "trials",
        "--task",
        "tea",
        "--demos",
        "2",
        "--trials",
        "1",
        "--planner",
        "ground-truth",
        "--out",
        out.join("run").to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run/report.json")).unwrap())
            .unwrap();
    assert_eq!(report["success_rate"].as_f64(), Some(0.0), "{report}");
    assert!(report["trials"].as_array().unwrap().is_empty());
    for d in report["demos"].as_array().unwrap() {
        let why = d["refused"].as_str().unwrap_or_default();
        assert!(
            why.contains("pick tea_bag") && why.contains("below [workspace] min[2] = 0.13 m"),
            "{d}"
        );
    }
    assert!(text(&run).contains("refused at planning"), "{}", text(&run));
    assert!(
        text(&run).contains(
            "0 % success over 2 trials (2 on 2 demonstrations refused at planning, counted failed)"
        ),
        "{}",
        text(&run)
    );
}

#[test]
fn the_incremental_update_also_aligns_and_reports_which_update_ran() {
    let _one = serial();
    let report = trials(
        "press_button",
        "1",
        "2",
        &scratch("incremental"),
        &["--update", "incremental"],
    );
    assert_eq!(report["update"], "incremental");
    assert_eq!(report["gain"].as_f64(), Some(0.5));
    let s = &report["trials"][0]["subtasks"][0];
    assert_eq!(s["converged"], true, "{report:#}");
    assert!(s["final_error_m"].as_f64().unwrap() <= 0.005, "{s:#}");
}

#[test]
fn a_trial_runs_on_the_fake_franka_through_libfranka_on_the_wall_clock() {
    let _one = serial();
    let out = scratch("fake-franka");
    std::fs::create_dir_all(&out).unwrap();
    let mut table = mock_config(|_| {});
    set(
        &mut table,
        &["arm", "fake_franka"],
        "bind",
        "127.0.0.43".into(),
    );
    // The tests share a busy machine: in lock-step a descheduled controller slows the fake
    // robot down instead of losing 20 commands in a row (which the fake still counts).
    set(&mut table, &["arm", "fake_franka"], "lockstep", true.into());
    let config = out.join("fake-franka.toml");
    std::fs::write(&config, toml::to_string(&table).unwrap()).unwrap();
    let run = sidecar(&[
        "trials",
        "--task",
        "press_button",
        "--trials",
        "1",
        "--arm",
        "fake-franka",
        "--out",
        out.to_str().unwrap(),
        "--config",
        config.to_str().unwrap(),
    ]);
    assert!(run.status.success(), "{}", text(&run));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_successful(&report, "press_button", 1);
    assert_eq!(report["arm"], "fake-franka");
    assert_eq!(report["latency"]["clock"], "wall");
    assert!(
        report["latency"]["correction_to_command_us"]["p50"]
            .as_f64()
            .is_some(),
        "the controller's own measurement: {report:#}"
    );
    let log = std::fs::read_to_string(out.join("controller.log")).unwrap();
    assert!(log.contains("fake-franka"), "{log}");
}

#[test]
fn a_trial_runs_through_the_live_rig_on_the_wall_clock_with_frames_paired_at_their_exposure() {
    let _one = serial();
    let out = scratch("live-rig");
    let report = trials("press_button", "1", "1", &out, &["--rig", "live"]);
    assert_successful(&report, "press_button", 1);
    assert_eq!(report["rig"], "live");
    assert_eq!(report["latency"]["clock"], "wall");
    // Photon → motion counts from the exposure, which the simulated camera puts its modelled
    // 33 ms before the frame is handed over: a rig pairing frames with the newest state
    // would count from the hand-over.
    let p50 = report["latency"]["photon_to_motion_ms"]["p50"]
        .as_f64()
        .unwrap();
    let lag = 33.0;
    assert!(
        p50 >= lag,
        "photon → motion p50 {p50} ms < the camera's {lag} ms lag"
    );
    // The camera stamps its frames on the system clock; mapped onto the controller's clock
    // they land at their true exposure, well within a frame period.
    let clock = &report["latency"]["camera_clock_error_us"];
    assert!(clock["count"].as_u64().unwrap() > 0, "{clock}");
    assert!(clock["p99"].as_f64().unwrap() < 1_000.0, "{clock}");
}

#[test]
fn a_trial_with_the_camera_off_its_calibration_still_aligns_and_reports_how_far_off() {
    let _one = serial();
    let out = scratch("mounted");
    std::fs::create_dir_all(&out).unwrap();
    // The camera truly 11 mm / 3° off the nominal mount; the trial maps ΔT_cam through the
    // nominal (the demonstration is taught with the true mount and records the nominal).
    let truth = wrist_camera()
        * Translation3::new(0.010, -0.004, 0.003)
        * UnitQuaternion::from_scaled_axis(
            Vector3::new(1.0, 1.0, 0.0).normalize() * 3f64.to_radians(),
        );
    let (truth_file, nominal_file) = (out.join("truth.json"), out.join("nominal.json"));
    write_json(&truth_file, &HandEyeFile::new(&truth)).unwrap();
    write_json(&nominal_file, &HandEyeFile::new(&wrist_camera())).unwrap();
    let extra = [
        "--sim-hand-eye",
        truth_file.to_str().unwrap(),
        "--hand-eye",
        nominal_file.to_str().unwrap(),
    ];
    let report = trials("press_button", "1", "2", &out, &extra);
    assert_successful(&report, "press_button", 1);
    let off = report["hand_eye"]["calibration_error_mm"].as_f64().unwrap();
    assert!((off - 11.2).abs() < 0.1, "{off} mm");
    let recorded = HandEyeFile::load(&out.join("demo").join("hand_eye.json")).unwrap();
    assert!(
        (recorded.to_homogeneous() - wrist_camera().to_homogeneous())
            .abs()
            .max()
            < 1e-9
    );
}

#[test]
fn run_executes_a_plan_directory_against_a_serving_controller() {
    let _one = serial();
    let dir = scratch("run");
    let (demo, plan, out) = (dir.join("demo"), dir.join("plan"), dir.join("out"));
    for args in [
        vec![
            "teach",
            "--task",
            "press_button",
            "--out",
            demo.to_str().unwrap(),
        ],
        vec![
            "plan",
            demo.to_str().unwrap(),
            "--out",
            plan.to_str().unwrap(),
        ],
    ] {
        let out = sidecar(&args);
        assert!(out.status.success(), "{}", text(&out));
    }
    let controller = start_controller(|t| set(t, &["arm", "sim"], "pacing", "virtual".into()));
    let run = sidecar(&[
        "run",
        plan.to_str().unwrap(),
        "--config",
        controller.config.to_str().unwrap(),
        "--seed",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    let said = text(&run);
    assert!(run.status.success(), "{said}\n{}", controller.log_text());
    assert!(said.contains("press_button: success"), "{said}");
    assert!(said.contains("subtask 0 press "), "{said}");
    assert!(out.join("report.json").is_file(), "{said}");
}

#[test]
fn a_controller_on_the_virtual_clock_waits_for_a_late_sidecar() {
    let _one = serial();
    use std::time::Duration;

    let controller = start_controller(|t| set(t, &["arm", "sim"], "pacing", "virtual".into()));
    // Longer than the wall-clock stall limit, with no grant: the controller must still be
    // there, and a reader that joins now must still get its state.
    std::thread::sleep(Duration::from_secs(3));
    let (mut link, state) = osil_tests::controller::connect(&controller);
    let until = state.time_ns + 20_000_000;
    link.grant(until).unwrap();
    let later = link
        .wait_for_state(Duration::from_secs(5), "the granted cycles", |s| {
            s.time_ns >= until
        })
        .unwrap();
    assert_eq!(later.time_ns, until, "exactly the granted 20 cycles ran");
}

#[test]
fn trials_refuse_what_cannot_run_with_a_clear_message() {
    let _one = serial();
    let out = scratch("refuse");
    let bad_task = sidecar(&["trials", "--task", "juggle", "--out", out.to_str().unwrap()]);
    assert_eq!(bad_task.status.code(), Some(2));
    assert!(
        text(&bad_task).contains("stack_blocks"),
        "{}",
        text(&bad_task)
    );
    let virtual_franka = sidecar(&[
        "trials",
        "--task",
        "press_button",
        "--arm",
        "fake-franka",
        "--clock",
        "virtual",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(virtual_franka.status.code(), Some(2));
    assert!(
        text(&virtual_franka).contains("--clock wall"),
        "{}",
        text(&virtual_franka)
    );
}

/// The pids of `pid`'s children (Linux `/proc`).
fn children(pid: u32) -> Vec<u32> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task"))
        .into_iter()
        .flatten();
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
        .flat_map(|c| {
            c.split_whitespace()
                .filter_map(|p| p.parse().ok())
                .collect::<Vec<u32>>()
        })
        .collect()
}

/// Whether `pid` is gone (or a zombie no one has reaped yet).
fn is_gone(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|stat| {
            let state = stat.rsplit(") ").next().and_then(|s| s.chars().next());
            state == Some('Z')
        })
        .unwrap_or(true)
}

#[test]
fn a_trials_process_killed_outright_leaves_no_controller_serving_behind() {
    use std::time::{Duration, Instant};
    let _one = serial();
    let out = scratch("killed");
    let config = repo().join("config/mock.toml");
    let mut trials = Command::new(binary("perception_sidecar"))
        .args(["trials", "--task", "press_button", "--trials", "20"])
        .args(["--out", out.to_str().unwrap()])
        .args(["--config", config.to_str().unwrap()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    let controller = loop {
        if let Some(&c) = children(trials.id()).first() {
            break c;
        }
        if let Some(status) = trials.try_wait().unwrap() {
            let mut why = String::new();
            std::io::Read::read_to_string(&mut trials.stderr.take().unwrap(), &mut why).unwrap();
            panic!("trials ended ({status}) before it started its controller: {why}");
        }
        assert!(
            Instant::now() < deadline,
            "trials never started its controller"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    trials.kill().unwrap(); // SIGKILL: no handler of ours runs.
    trials.wait().unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while !is_gone(controller) {
        assert!(
            Instant::now() < deadline,
            "controller {controller} still runs 10 s after its trials process was killed"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}
