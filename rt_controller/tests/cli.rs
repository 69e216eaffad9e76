//! The binary refuses bad configuration with a message naming the file and the field, and
//! exits non-zero without moving anything; its help explains each subcommand.

use std::path::PathBuf;
use std::process::Command;

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rt_controller"))
}

/// The repository's root (the binary's working directory where it reads `config/`).
fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn mock_toml() -> String {
    std::fs::read_to_string(repo().join("config/mock.toml")).unwrap()
}

/// A finished run's (exit code, stdout, stderr); -1 when a signal ended it.
fn outcome(out: std::process::Output) -> (i32, String, String) {
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

/// Writes `text` as a config file and runs `goto` with it; returns (exit code, stdout, stderr).
fn goto_with(name: &str, text: &str) -> (i32, String, String) {
    let dir = std::env::temp_dir().join(format!("osil-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = bin()
        .arg("--config")
        .arg(&path)
        .args(["goto", "--relative", "0.01", "0", "0"])
        .output()
        .unwrap();
    outcome(out)
}

fn assert_refused(name: &str, text: &str, field: &str) {
    let (code, stdout, stderr) = goto_with(name, text);
    assert_eq!(code, 2, "stderr: {stderr}");
    assert!(stderr.contains(name), "the error names the file: {stderr}");
    assert!(
        stderr.contains(field),
        "the error names `{field}`: {stderr}"
    );
    assert!(!stdout.contains("cycles"), "nothing ran: {stdout}");
}

#[test]
fn a_missing_field_is_named() {
    let text = mock_toml().replace(
        "backend = \"mock\"          # mock | franka | fake-franka\n",
        "",
    );
    assert_refused("missing.toml", &text, "backend");
}

#[test]
fn a_limit_above_the_pandas_is_named() {
    let text = mock_toml().replace("velocity = 0.25", "velocity = 2.5");
    assert_refused("too-fast.toml", &text, "limits.translation.velocity");
}

#[test]
fn an_unknown_backend_is_named() {
    let text = mock_toml().replace("backend = \"mock\"", "backend = \"kuka\"");
    assert_refused("kuka.toml", &text, "arm.backend");
}

#[test]
fn a_missing_config_file_is_named() {
    let out = bin()
        .args(["--config", "/nonexistent/osil.toml", "hold"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/osil.toml"));
}

#[test]
fn help_explains_every_subcommand() {
    let out = bin().arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for sub in [
        "replay",
        "goto",
        "hold",
        "profile",
        "fake-franka",
        "check-config",
        "serve",
    ] {
        assert!(help.contains(sub), "--help lists {sub}:\n{help}");
    }
}

#[test]
fn serving_refuses_a_fast_paced_mock_and_a_bad_link_instance() {
    let dir = std::env::temp_dir().join(format!("osil-cli-serve-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let run = |name: &str, text: String| {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        let out = bin()
            .arg("--config")
            .arg(&path)
            .arg("serve")
            .output()
            .unwrap();
        (
            out.status.code(),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, stderr) = run(
        "fast.toml",
        mock_toml().replace("pacing = \"realtime\"", "pacing = \"fast\""),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("pacing"), "{stderr}");
    let (code, stderr) = run(
        "instance.toml",
        mock_toml().replace("instance = \"default\"", "instance = \"two words\""),
    );
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("instance.toml") && stderr.contains("link.instance"),
        "{stderr}"
    );
}

/// Runs `args` with `config/mock.toml`, sends `signal` after `after`, and returns (exit code,
/// stdout, stderr).
fn signalled(args: &[&str], signal: i32, after: std::time::Duration) -> (i32, String, String) {
    let repo = repo();
    let child = bin()
        .current_dir(&repo)
        .args(["--config", "config/mock.toml"])
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as libc::pid_t, signal) };
    let out = child.wait_with_output().unwrap();
    outcome(out)
}

#[test]
fn a_replay_stopped_by_sigterm_fails_saying_it_was_interrupted() {
    // The demo takes about 9 s at the mock's real-time pacing.
    let (code, out, err) = signalled(
        &["replay", "config/demo_pick_place"],
        libc::SIGTERM,
        std::time::Duration::from_millis(2500),
    );
    assert_eq!(code, 1, "stdout {out} stderr {err}");
    assert!(err.contains("interrupted"), "{err}");
}

#[test]
fn a_goto_stopped_by_ctrl_c_fails_but_a_hold_ended_by_it_is_done() {
    let half_second = std::time::Duration::from_millis(500);
    let (code, out, err) = signalled(
        &["goto", "--relative", "0.3", "0", "0"],
        libc::SIGINT,
        half_second,
    );
    assert_eq!(code, 1, "stdout {out} stderr {err}");
    assert!(err.contains("interrupted"), "{err}");
    let (code, out, err) = signalled(&["hold", "--seconds", "30"], libc::SIGINT, half_second);
    assert_eq!(code, 0, "stdout {out} stderr {err}");
}

#[test]
fn limits_too_small_to_plan_with_are_named() {
    let text = mock_toml().replace("velocity = 0.25", "velocity = 1e-6");
    assert_refused("crawl.toml", &text, "limits.translation.velocity");
    let text = mock_toml().replace("jerk = 250.0", "jerk = 1e-300");
    assert_refused("no-jerk.toml", &text, "limits.translation.jerk");
}

#[test]
fn a_profile_ring_beyond_memory_is_named() {
    let text = mock_toml().replace("ring_capacity = 65536", "ring_capacity = 1000000000000");
    assert_refused("ring.toml", &text, "profile.ring_capacity");
}

#[test]
fn check_config_into_a_closed_pipe_ends_quietly() {
    let repo = repo();
    let mut child = bin()
        .current_dir(&repo)
        .args(["--config", "config/mock.toml", "check-config"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the config is printed (`… | head -0`).
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(101), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_huge_trajectory_is_refused_before_it_is_read() {
    let dir = std::env::temp_dir().join(format!("osil-cli-huge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let csv = dir.join("trajectory.csv");
    // 5 GB, sparse: nothing on disk.
    std::fs::File::create(&csv)
        .unwrap()
        .set_len(5_000_000_000)
        .unwrap();
    let repo = repo();
    let out = bin()
        .current_dir(&repo)
        .args(["--config", "config/mock.toml", "replay"])
        .arg(&csv)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("trajectory.csv") && err.contains("5000000000 bytes"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
