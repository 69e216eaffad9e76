//! A damaged demonstration gets an error naming the file and the row, never a plan made of
//! garbage (a recording killed mid-write: `tests/tests/record.rs`); a demonstration that
//! cannot work on the rig (a grasp below the workspace floor, a keyframe that does not show the
//! whole target, a grasp wider than the hand) is refused when it is planned or checked, naming
//! the subtask and the rule.

use std::path::{Path, PathBuf};
use std::process::Command;

use osil_shared::plan::Plan;
use osil_sim::teacher::demonstrate;
use osil_sim::Task;

fn sidecar() -> Command {
    Command::new(env!("CARGO_BIN_EXE_perception_sidecar"))
}

/// Runs `command` to its end; returns (exit code, stderr).
fn finish(command: &mut Command) -> (Option<i32>, String) {
    let out = command.output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

/// `plan`'s stderr on `demo` (which must fail with exit code 2).
fn plan_error(demo: &Path) -> String {
    let (code, stderr) = finish(
        sidecar()
            .arg("plan")
            .arg(demo)
            .arg("--out")
            .arg(demo.with_extension("plan")),
    );
    assert_eq!(code, Some(2), "{stderr}");
    stderr
}

/// A copy of the good demo at `root/name`, damaged by `damage`.
fn damaged(good: &Path, root: &Path, name: &str, damage: impl FnOnce(&Path)) -> PathBuf {
    let dir = root.join(name);
    copy_dir(good, &dir);
    damage(&dir);
    dir
}

fn edit_row(dir: &Path, row: usize, edit: impl FnOnce(&str) -> String) {
    let csv = dir.join("trajectory.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    lines[row] = edit(&lines[row]);
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
}

#[test]
fn damaged_demos_are_refused_naming_the_file_and_the_row() {
    let root = std::env::temp_dir().join(format!("osil-bad-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let good = root.join("good");
    demonstrate(Task::PressButton, &Task::PressButton.scene(), &good, 3).unwrap();

    // Line 31 (frame 29) lost half its columns.
    let cut = damaged(&good, &root, "cut_row", |d| {
        edit_row(d, 30, |l| {
            l.split(',').take(9).collect::<Vec<_>>().join(",")
        })
    });
    let e = plan_error(&cut);
    assert!(
        e.contains("trajectory.csv: line 31") && e.contains("expected 19 columns, found 9"),
        "{e}"
    );

    let nan = damaged(&good, &root, "nan_pose", |d| {
        edit_row(d, 12, |l| {
            let mut f: Vec<&str> = l.split(',').collect();
            f[5] = "NaN";
            f.join(",")
        })
    });
    let e = plan_error(&nan);
    assert!(
        e.contains("trajectory.csv: line 13, column `T03`") && e.contains("not finite"),
        "{e}"
    );

    let missing = damaged(&good, &root, "missing_frame", |d| {
        std::fs::remove_file(d.join("frames/40.depth.png")).unwrap()
    });
    let e = plan_error(&missing);
    assert!(
        e.contains("trajectory.csv: line 42 (frame 40)") && e.contains("40.depth.png is missing"),
        "{e}"
    );

    let newer = damaged(&good, &root, "newer_version", |d| {
        let meta = std::fs::read_to_string(d.join("meta.json")).unwrap();
        std::fs::write(
            d.join("meta.json"),
            meta.replace("\"version\": 1", "\"version\": 7"),
        )
        .unwrap();
    });
    let e = plan_error(&newer);
    assert!(
        e.contains("meta.json: unknown version 7; this build reads 1"),
        "{e}"
    );

    // A recording whose last row was cut off mid-write still plans, from the rows before it,
    // and says so in the evidence.
    let crashed = damaged(&good, &root, "crashed", |d| {
        let csv = d.join("trajectory.csv");
        let text = std::fs::read_to_string(&csv).unwrap();
        std::fs::write(&csv, &text[..text.len() - 40]).unwrap();
    });
    let (code, err) = finish(
        sidecar()
            .arg("plan")
            .arg(&crashed)
            .arg("--out")
            .arg(root.join("crashed.plan")),
    );
    assert_eq!(code, Some(0), "{err}");
    let evidence = std::fs::read_to_string(root.join("crashed.plan/evidence.json")).unwrap();
    assert!(evidence.contains("was cut off mid-write"), "{evidence}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_demo_that_grasps_below_the_workspace_floor_is_refused_at_planning() {
    let root = std::env::temp_dir().join(format!("osil-floor-demo-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let demo = root.join("tea");
    demonstrate(Task::Tea, &Task::Tea.scene(), &demo, 1).unwrap();
    // A floor 10 mm above the table (0.13 m in the base frame, the table top 0.12 m up it),
    // above the teacher's lowest fingertip (8 mm): tea's bag grasp lies below it.
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mock = std::fs::read_to_string(repo.join("config/mock.toml")).unwrap();
    let config = root.join("high_floor.toml");
    std::fs::write(
        &config,
        mock.replace("min = [0.15, -0.6, 0.005]", "min = [0.15, -0.6, 0.130]"),
    )
    .unwrap();
    let (code, err) = finish(
        sidecar()
            .args(["plan", "--planner", "ground-truth", "--config"])
            .arg(&config)
            .arg(&demo)
            .arg("--out")
            .arg(root.join("plan")),
    );
    assert_eq!(code, Some(2), "{err}");
    for expected in [
        "plan refused",
        "subtasks[2].replay[",
        "pick tea_bag",
        "below [workspace] min[2] = 0.13 m",
    ] {
        assert!(err.contains(expected), "`{expected}` in: {err}");
    }
    assert!(
        !root.join("plan").join("plan.json").exists(),
        "a refused plan is not written"
    );
    // With the rig's own floor (5 mm) the same demo plans, and `plan --check` agrees.
    let (code, err) = finish(
        sidecar()
            .args(["plan", "--planner", "ground-truth", "--config"])
            .arg(repo.join("config/mock.toml"))
            .arg(&demo)
            .arg("--out")
            .arg(root.join("plan")),
    );
    assert_eq!(code, Some(0), "{err}");
    let (code, err) = finish(
        sidecar()
            .args(["plan", "--config"])
            .arg(&config)
            .arg("--check")
            .arg(root.join("plan")),
    );
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("below [workspace] min[2]"), "{err}");
}

/// `mask` with pixel (u, v) set to `value`.
fn set_mask_pixel(mask: &Path, u: u32, v: u32, value: u8) {
    let mut img = image::open(mask).unwrap().to_luma8();
    img.put_pixel(u, v, image::Luma([value]));
    img.save(mask).unwrap();
}

#[test]
fn a_keyframe_alignment_cannot_work_on_or_a_grasp_the_hand_cannot_make_is_refused_and_named() {
    let root = std::env::temp_dir().join(format!("osil-unrunnable-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let demo = root.join("press");
    let (truth, _) = demonstrate(Task::PressButton, &Task::PressButton.scene(), &demo, 3).unwrap();
    let mock = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/mock.toml");
    let plan = |out: &Path| {
        finish(
            sidecar()
                .args(["plan", "--planner", "ground-truth", "--config"])
                .arg(&mock)
                .arg(&demo)
                .arg("--out")
                .arg(out),
        )
    };
    let check = |dir: &Path| {
        finish(
            sidecar()
                .args(["plan", "--config"])
                .arg(&mock)
                .arg("--check")
                .arg(dir),
        )
    };
    let good = root.join("good.plan");
    let (code, err) = plan(&good);
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(check(&good).0, Some(0));

    // A demonstration whose keyframe shows the button cut off by the image border is refused
    // when it is planned, and nothing is written.
    let keyframe = *truth.subtasks[0].keyframe_candidates.last().unwrap();
    let truth_mask = demo.join(format!("truth_masks/{keyframe}.mask.png"));
    let original = std::fs::read(&truth_mask).unwrap();
    set_mask_pixel(&truth_mask, 0, 240, 255);
    let cut = root.join("cut.plan");
    let (code, err) = plan(&cut);
    assert_eq!(code, Some(2), "{err}");
    for expected in [
        "plan refused: subtask 0 (press button)",
        "the target reaches the image border",
    ] {
        assert!(err.contains(expected), "`{expected}` in: {err}");
    }
    assert!(
        !cut.join("plan.json").exists(),
        "a refused plan is not written"
    );
    std::fs::write(&truth_mask, original).unwrap();

    // A hand-edited plan: a keyframe mask cut off, then one of four pixels.
    let mask = good.join("keyframes/0.mask.png");
    let original = std::fs::read(&mask).unwrap();
    set_mask_pixel(&mask, 639, 100, 255);
    let (code, err) = check(&good);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("subtask 0 (press button)") && err.contains("reaches the image border"),
        "{err}"
    );
    image::GrayImage::from_fn(640, 480, |u, v| {
        image::Luma([if (320..322).contains(&u) && (240..242).contains(&v) {
            255
        } else {
            0
        }])
    })
    .save(&mask)
    .unwrap();
    let (code, err) = check(&good);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("too few valid points"), "{err}");
    std::fs::write(&mask, original).unwrap();

    // A grasp recorded wider than the rig's hand opens.
    let plan_json = good.join("plan.json");
    let mut edited = Plan::load(&plan_json).unwrap();
    edited.subtasks[0].replay[1].gripper_width_m = 0.1;
    edited.save(&plan_json).unwrap();
    let (code, err) = check(&good);
    assert_eq!(code, Some(1), "{err}");
    assert!(
        err.contains("subtasks[0].replay[1].gripper_width_m")
            && err.contains("beyond the hand's opening of 0.08 m"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&root);
}
